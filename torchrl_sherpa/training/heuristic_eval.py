"""Measuring a heuristic alone (the "Heuristic" row of the paper's tables)."""

from __future__ import annotations

import math

from torchrl.envs.utils import ExplorationType

from torchrl_sherpa.envs import make_env, task_spec
from torchrl_sherpa.heuristics import load_heuristic, make_heuristic, validate_heuristic
from torchrl_sherpa.training.evaluation import evaluate, summarize_outcomes

__all__ = ["evaluate_heuristic", "wilson_interval"]


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a binomial rate.

    Examples:
        >>> lo, hi = wilson_interval(50, 100)
        >>> round(lo, 3), round(hi, 3)
        (0.404, 0.596)
    """
    if n <= 0:
        raise ValueError("n must be positive.")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def evaluate_heuristic(
    task: str, variant: str = "superior", episodes: int = 500, seed: int = 0, num_envs: int = 10,
    source: str | None = None, outcomes_gamma: float | None = None,
) -> dict:
    """Success of the task's heuristic over ``episodes`` seeded episodes, with a 95% interval.

    With ``outcomes_gamma`` set, the result also holds ``"outcomes"``: how the episodes went
    (:func:`~torchrl_sherpa.training.evaluation.summarize_outcomes`, discounted returns at that
    γ, plus ``"per_episode"`` lists in play order).

    Examples:
        >>> r = evaluate_heuristic("FetchReach-v4", episodes=4, num_envs=2)
        >>> r["success"]
        1.0
    """
    spec = task_spec(task)
    env = make_env(task, num_envs=num_envs, seed=seed)
    try:
        if source:
            heuristic = load_heuristic(source)
            validate_heuristic(heuristic, env)
        else:
            heuristic = make_heuristic(task, variant)
        n = math.ceil(episodes / num_envs) * num_envs
        rate, outcomes = evaluate(env, heuristic, n, spec.max_episode_steps, ExplorationType.RANDOM, outcomes_gamma)
    finally:
        env.close()
    k = round(rate * n)
    result = {
        "task": task, "variant": "user" if source else variant, "source": source, "episodes": n,
        "seed": seed, "success": rate, "ci95": list(wilson_interval(k, n)),
    }
    if outcomes is not None:
        result["outcomes"] = outcomes_dict(outcomes, outcomes_gamma)
    return result


def outcomes_dict(outcomes, gamma: float) -> dict:
    """:func:`~torchrl_sherpa.training.evaluation.summarize_outcomes` with ``gamma`` and the per-episode lists."""
    return {"gamma": float(gamma), **summarize_outcomes(outcomes),
            "per_episode": {k: v.tolist() for k, v in outcomes.items()}}
