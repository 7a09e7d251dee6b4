"""Measuring a trained run: its actor (from a checkpoint) over many seeded episodes.

A run's own evaluations (``eval.episodes``, 20 by default) are noisy: one 20-episode rate has a
95% interval ~±20 points wide. :func:`evaluate_run` plays the actor of a checkpoint, alone and
deterministic, on as many seeded episodes as asked, and optionally the run's heuristic on the
same episodes (same env seed, same number of envs: :func:`~torchrl_sherpa.training.heuristic_eval.evaluate_heuristic`
plays them in the same order), so the two rates compare episode for episode.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from torchrl.envs.utils import ExplorationType

from torchrl_sherpa.envs import make_env, task_spec
from torchrl_sherpa.training.evaluation import evaluate
from torchrl_sherpa.training.heuristic_eval import evaluate_heuristic, outcomes_dict, wilson_interval

__all__ = ["load_actor", "evaluate_run"]


def _run_config(run_dir: Path):
    from omegaconf import OmegaConf

    if not (run_dir / "config.yaml").is_file():
        raise FileNotFoundError(f"{run_dir} is not a run directory (no config.yaml).")
    cfg = OmegaConf.load(run_dir / "config.yaml")
    if cfg.method == "heuristic":
        raise ValueError(f"{run_dir} is a method=heuristic run: it has no actor (recipes/eval_heuristic.py measures the heuristic).")
    return cfg


def _latest_checkpoint(run_dir: Path) -> Path:
    from torchrl_sherpa.checkpoint import list_checkpoints

    ckpts = list_checkpoints(run_dir / "checkpoints")
    if not ckpts:
        raise FileNotFoundError(f"{run_dir} has no checkpoint (checkpoints/ckpt_*): nothing trained to load.")
    return ckpts[-1]


def load_actor(run_dir: str | os.PathLike, env, device: str = "cpu", checkpoint: str | os.PathLike | None = None):
    """The actor of a run with the weights (and input normaliser) of a checkpoint.

    Builds the method's actor and loss as training does
    (:func:`~torchrl_sherpa.training.methods.make_actor_and_losses`: SAC, or TD3 for ``td3_her``
    and ``rlingua.base=td3``, RLingua's imitation wrapper included) and loads the checkpoint's
    loss state into them. ``checkpoint``: a ``ckpt_*`` directory; default: the run's latest.

    Returns:
        ``(actor, frames)``: the actor in eval mode and the env frames the checkpoint was taken at.

    Raises:
        FileNotFoundError: the run has no ``config.yaml`` or no checkpoint.
        ValueError: the run is ``method=heuristic`` (no actor).
    """
    from torchrl_sherpa.checkpoint import load_checkpoint
    from torchrl_sherpa.training.methods import make_actor_and_losses

    run_dir = Path(run_dir)
    cfg = _run_config(run_dir)
    checkpoint = _latest_checkpoint(run_dir) if checkpoint is None else checkpoint
    actor, _, loss, _ = make_actor_and_losses(cfg, env, device)
    state = load_checkpoint(checkpoint)
    loss.load_state_dict(state["loss"])
    actor.eval()
    return actor, int(state["frames"])


def evaluate_run(
    run_dir: str | os.PathLike,
    episodes: int = 500,
    seed: int = 0,
    num_envs: int = 10,
    checkpoint: str | os.PathLike | None = None,
    heuristic: bool = False,
    device: str = "cpu",
    outcomes: bool = False,
    gamma: float | None = None,
) -> dict:
    """Success of a run's actor (deterministic, alone) over ``episodes`` seeded episodes, with a 95% interval.

    Args:
        run_dir: the run directory (``config.yaml``, ``checkpoints/``).
        episodes: rounded up to a multiple of ``num_envs``.
        seed, num_envs: the evaluation envs (``make_env(task, num_envs, seed)``).
        checkpoint: a ``ckpt_*`` directory; default: the latest.
        heuristic: also play the run's heuristic (its variant or user source) on the same episodes.
        outcomes: also say how the episodes went (``"outcomes"``:
            :func:`~torchrl_sherpa.training.evaluation.summarize_outcomes`, with per-episode lists),
            for the heuristic too; with ``heuristic``, ``"paired"`` counts the episodes both, only
            the actor and only the heuristic solved.
        gamma: the discount of the outcomes' returns; default: the run's ``optim.gamma``.

    Returns:
        A dict: ``task``, ``method``, ``run``, ``checkpoint``, ``frames``, ``episodes``, ``seed``,
        ``success``, ``ci95`` (and ``heuristic``: :func:`evaluate_heuristic`'s dict; ``outcomes``,
        ``paired``).

    Examples:
        >>> r = evaluate_run("runs/FetchReach-v4/sherpa/superior/seed0", episodes=20)  # doctest: +SKIP
        >>> r["success"], r["ci95"]  # doctest: +SKIP
        (1.0, [0.839, 1.0])
    """
    if episodes < 1 or num_envs < 1:
        raise ValueError(f"episodes ({episodes}) and num_envs ({num_envs}) must be >= 1.")
    run_dir = Path(run_dir)
    cfg = _run_config(run_dir)
    task = cfg.env.task
    checkpoint = _latest_checkpoint(run_dir) if checkpoint is None else Path(checkpoint)
    env = make_env(task, num_envs=num_envs, seed=seed, device=device)
    try:
        actor, frames = load_actor(run_dir, env, device=device, checkpoint=checkpoint)
        n = math.ceil(episodes / num_envs) * num_envs
        if outcomes and gamma is None:
            gamma = float(cfg.optim.gamma)
        rate, played = evaluate(env, actor, n, task_spec(task).max_episode_steps, ExplorationType.DETERMINISTIC,
                                gamma if outcomes else None)
    finally:
        env.close()
    k = round(rate * n)
    result = {
        "task": task, "method": cfg.method, "run": str(run_dir), "checkpoint": str(checkpoint), "frames": frames,
        "episodes": n, "seed": seed, "success": rate, "ci95": list(wilson_interval(k, n)),
    }
    if outcomes:
        result["outcomes"] = outcomes_dict(played, gamma)
    if heuristic:
        result["heuristic"] = evaluate_heuristic(
            task, cfg.heuristic.variant, n, seed=seed, num_envs=num_envs, source=cfg.heuristic.get("source"),
            outcomes_gamma=gamma if outcomes else None,
        )
    if outcomes and heuristic:
        a = result["outcomes"]["per_episode"]["success"]
        h = result["heuristic"]["outcomes"]["per_episode"]["success"]
        result["paired"] = {
            "both": sum(x and y for x, y in zip(a, h)),
            "actor_only": sum(x and not y for x, y in zip(a, h)),
            "heuristic_only": sum(y and not x for x, y in zip(a, h)),
            "neither": sum(not x and not y for x, y in zip(a, h)),
        }
    return result
