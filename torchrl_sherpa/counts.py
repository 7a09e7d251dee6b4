"""One test for the integer arguments every module checks (counts, sizes, seeds): an integer (Python
or numpy, never a bool) at or above a floor. Imports nothing of the package, so any module may use it."""

from __future__ import annotations

import numbers

__all__ = ["is_count"]


def is_count(value, low: int = 1) -> bool:
    """``value`` is an integer (``int`` or a numpy integer, not a ``bool``) and ``>= low``.

    Examples:
        >>> is_count(3), is_count(0), is_count(0, low=0), is_count(2.0), is_count(True)
        (True, False, True, False, False)
    """
    return not isinstance(value, bool) and isinstance(value, numbers.Integral) and value >= low
