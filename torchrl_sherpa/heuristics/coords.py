"""Per-coordinate geometry for batched heuristics: a point is a tuple of ``[*B]`` tensors.

The built-in heuristics keep every coordinate of a position in its own ``[*B]`` tensor
(``(x, y, z)``) instead of one ``[*B, 3]`` tensor. The arithmetic is the same, but a fused
kernel (:meth:`~torchrl_sherpa.heuristics.Heuristic.compile_core`) then loops once over the batch
with every operation on contiguous batch rows, which Inductor vectorizes; with ``[*B, 3]``
tensors it emits an inner loop of 3 per op and leaves it scalar (``benchmarks/heuristic_cost.py``
and ``docs/lab/2026-12-benchmarks-notebook.md``). Eager mode runs the same number of ops as with ``[*B, 3]`` tensors,
give or take one per coordinate.

Examples:
    >>> import torch
    >>> obs = torch.tensor([[0.0, 3.0, 4.0, 9.0]])
    >>> p = cols(obs, 0, 3)
    >>> norm(p)
    tensor([5.])
    >>> stack(clamp(scale(p, 0.25), -1.0, 1.0))
    tensor([[0.0000, 0.7500, 1.0000]])
"""

from __future__ import annotations

from typing import Union

import torch

__all__ = [
    "Point", "cols", "norm", "dot", "add", "sub", "scale", "div", "where", "clamp", "stack", "const",
    "exclusive_parts", "phase_of",
]

#: a point or vector: one ``[*B]`` tensor per coordinate
Point = tuple[torch.Tensor, ...]
Scalar = Union[float, torch.Tensor]


def cols(t: torch.Tensor, start: int, stop: int) -> Point:
    """Coordinates ``start:stop`` of the last dimension of ``t``, one ``[*B]`` tensor each."""
    return tuple(t[..., i] for i in range(start, stop))


def norm(p: Point) -> torch.Tensor:
    """Euclidean norm ``[*B]``."""
    s = p[0] * p[0]
    for x in p[1:]:
        s = s + x * x
    return s.sqrt()


def dot(a: Point, b: Point) -> torch.Tensor:
    """Inner product ``[*B]``."""
    s = a[0] * b[0]
    for x, y in zip(a[1:], b[1:]):
        s = s + x * y
    return s


def add(a: Point, b: Point | Scalar) -> Point:
    """``a + b`` (``b`` a point, or one value per row or overall)."""
    return tuple(x + y for x, y in zip(a, b)) if isinstance(b, tuple) else tuple(x + b for x in a)


def sub(a: Point, b: Point) -> Point:
    """``a - b``."""
    return tuple(x - y for x, y in zip(a, b))


def scale(a: Point, s: Scalar) -> Point:
    """``s * a`` (``s`` one value per row or overall)."""
    return tuple(x * s for x in a)


def div(a: Point, s: Scalar) -> Point:
    """``a / s`` (``s`` one value per row or overall)."""
    return tuple(x / s for x in a)


def where(cond: torch.Tensor, a: Point, b: Point) -> Point:
    """Per row: ``a`` where ``cond`` holds, else ``b``."""
    return tuple(torch.where(cond, x, y) for x, y in zip(a, b))


def clamp(a: Point, lo: Scalar, hi: Scalar) -> Point:
    """Each coordinate clamped to ``[lo, hi]``."""
    return tuple(x.clamp(lo, hi) for x in a)


def const(like: torch.Tensor, value: float) -> torch.Tensor:
    """A ``[*B]`` tensor of ``value`` shaped like ``like``."""
    return torch.full_like(like, value)


def stack(p: Point) -> torch.Tensor:
    """The point as one ``[*B, len(p)]`` tensor."""
    return torch.stack(p, -1)


def exclusive_parts(conditions: list[torch.Tensor]) -> list[torch.Tensor]:
    """:func:`~torchrl_sherpa.heuristics.exclusive` on a list: the latest-stage true one wins.

    Returns the K mutually exclusive ``[*B]`` predicates as a list (no stacking), so that a fused
    kernel keeps one loop over the batch.

    Examples:
        >>> [c.tolist() for c in exclusive_parts([torch.tensor([True, True]), torch.tensor([False, True])])]
        [[True, False], [False, True]]
    """
    out = [conditions[-1]]
    later = conditions[-1]
    for c in reversed(conditions[:-1]):
        out.append(c & ~later)
        later = later | c
    return out[::-1]


def phase_of(conditions: list[torch.Tensor]) -> torch.Tensor:
    """Index of the true one of mutually exclusive ``[*B]`` predicates, ``-1`` if none: ``[*B, 1]``.

    Examples:
        >>> phase_of([torch.tensor([True, False, False]), torch.tensor([False, True, False])]).flatten().tolist()
        [0, 1, -1]
    """
    idx = torch.full(conditions[0].shape, -1, dtype=torch.long, device=conditions[0].device)
    for k, c in enumerate(conditions):
        idx = torch.where(c, k, idx)
    return idx.unsqueeze(-1)
