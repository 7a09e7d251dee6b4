"""Paper metrics: Max, AUC (eq. 12) and Norm (Table I); interval and paired-test statistics."""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

__all__ = ["auc", "max_success", "mcnemar_exact", "norm_scores", "paired_counts", "wilson_interval"]


def auc(frames: Sequence[float], success: Sequence[float], t_max: float | None = None) -> float:
    """Area under the eval success curve over ``[0, T_max]``, normalised by ``T_max``, in % (eq. 12).

    The curve is piecewise linear between evaluation points (trapezoid rule); before the first
    point it holds the first value, after the last the last value. ``success`` is in [0, 1].

    Examples:
        >>> auc([0, 50, 100], [0.0, 1.0, 1.0])
        75.0
    """
    x = np.asarray(frames, dtype=np.float64)
    y = np.asarray(success, dtype=np.float64)
    if x.size == 0:
        raise ValueError("auc needs at least one evaluation point.")
    if x.shape != y.shape:
        raise ValueError(f"frames and success differ in length: {x.shape} vs {y.shape}.")
    order = np.argsort(x, kind="stable")
    x, y = x[order], y[order]
    t_max = float(x[-1] if t_max is None else t_max)
    if t_max <= 0:
        return float(100.0 * y[-1])
    grid_x = np.concatenate([[0.0], x[(x > 0) & (x < t_max)], [t_max]])
    grid_y = np.interp(grid_x, x, y)
    return float(100.0 * np.trapezoid(grid_y, grid_x) / t_max)


def max_success(curves: Sequence[Sequence[float]]) -> float:
    """Max: mean over seeds of each seed's peak eval success, in %.

    Examples:
        >>> max_success([[0.1, 0.8, 0.6], [0.4, 1.0]])
        90.0
    """
    if not curves:
        raise ValueError("max_success needs at least one seed's curve.")
    return float(100.0 * np.mean([max(c) for c in curves]))


def norm_scores(auc_table: Mapping[str, Mapping[str, float]]) -> dict[str, float]:
    """Norm: per task a method's AUC over the best AUC on that task, averaged over tasks.

    A task a method has no AUC for counts 0 for that method (the average is over every task of
    the table), and a task whose best AUC is 0 counts 0 for every method.

    Args:
        auc_table: ``{method: {task: auc}}``.

    Examples:
        >>> norm_scores({"a": {"t1": 50.0, "t2": 10.0}, "b": {"t1": 100.0, "t2": 5.0}})
        {'a': 0.75, 'b': 0.75}
    """
    tasks = sorted({t for row in auc_table.values() for t in row})
    best = {t: max(row.get(t, 0.0) for row in auc_table.values()) for t in tasks}
    out = {}
    for method, row in auc_table.items():
        ratios = [row.get(t, 0.0) / best[t] if best[t] > 0 else 0.0 for t in tasks]
        out[method] = float(np.mean(ratios))
    return out


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a binomial rate ``successes / n``.

    Examples:
        >>> lo, hi = wilson_interval(50, 100)
        >>> round(lo, 3), round(hi, 3)
        (0.404, 0.596)
    """
    if n <= 0:
        raise ValueError(f"wilson_interval: n={n} must be positive.")
    if not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: successes={successes} must be in [0, n={n}].")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value from the discordant pairs of a paired comparison.

    ``only_a``: episodes only policy A solved; ``only_b``: only B. Under the null both are
    equally likely, so ``min(only_a, only_b)`` is Binomial(``only_a + only_b``, 1/2); the
    p-value is twice its lower tail, capped at 1 (1.0 with no discordant pair).

    Examples:
        >>> round(mcnemar_exact(27, 19), 3), mcnemar_exact(0, 0), round(mcnemar_exact(600, 500), 5)
        (0.302, 1.0, 0.00282)
    """
    if only_a < 0 or only_b < 0:
        raise ValueError(f"mcnemar_exact: counts must be >= 0, got {only_a}, {only_b}.")
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    # in integers: a float 2.0**n overflows past 1,023 discordant pairs; int / int divides exactly
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2**n)


def paired_counts(wins_a: Sequence[bool], wins_b: Sequence[bool]) -> tuple[int, int, int, int]:
    """``(both, only_a, only_b, neither)``: the episodes of a paired comparison that both
    policies, only A, only B and neither solved (``wins_*``: per-episode success, same order).

    Examples:
        >>> paired_counts([True, True, False, False], [True, False, True, False])
        (1, 1, 1, 1)
    """
    if len(wins_a) != len(wins_b):
        raise ValueError(f"paired_counts: {len(wins_a)} and {len(wins_b)} episodes; a pair needs the same episodes.")
    pairs = [(bool(a), bool(b)) for a, b in zip(wins_a, wins_b)]
    both = sum(a and b for a, b in pairs)
    only_a = sum(a and not b for a, b in pairs)
    only_b = sum(b and not a for a, b in pairs)
    return both, only_a, only_b, len(pairs) - both - only_a - only_b
