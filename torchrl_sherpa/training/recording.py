"""Videos of a trained run: its actor and its heuristic, side by side from the same reset seeds."""

from __future__ import annotations

import logging
import numbers
import os
from pathlib import Path

import numpy as np

from torchrl_sherpa.counts import is_count
from torchrl_sherpa.envs import task_spec
from torchrl_sherpa.training.labels import config_label
from torchrl_sherpa.training.methods import get_method
from torchrl_sherpa.training.run_eval import load_actor
from torchrl_sherpa.training.rundir import RunDir
from torchrl_sherpa.training.trainer import task_heuristic
from torchrl_sherpa.video import caption, make_render_env, pad, render_episode, resize, write_video

__all__ = ["record_run"]

log = logging.getLogger(__name__)


def record_run(
    run_dir: str | os.PathLike,
    episodes: int = 4,
    out: str | os.PathLike | None = None,
    fmt: str = "mp4",
    heuristic: str = "side",
    fps: int = 25,
    width: int | None = 320,
    seed: int = 20_000,
) -> list[Path]:
    """Renders ``episodes`` deterministic episodes of a run's actor (and its heuristic) to video.

    Args:
        run_dir: a run directory (``config.yaml``, ``checkpoints/``); a ``method=heuristic`` run
            records the heuristic alone.
        episodes: episodes per video; episode ``i`` starts from reset seed ``seed + i`` for both.
        out: output directory (default ``<run_dir>/videos``).
        fmt: ``"mp4"`` or ``"gif"``.
        heuristic: ``"side"`` (actor | heuristic side by side), ``"separate"`` (two files),
            ``"none"`` (actor only).
        fps: frames per second (any number > 0, e.g. 29.97).
        width: width of each panel in pixels (``None``: the renderer's size).
        seed: reset seed of the first episode (eval envs of training use ``seed + 10_000``).

    Returns:
        The written files.

    Examples:
        >>> record_run("runs/FetchReach-v4/sherpa/superior/seed0", episodes=1, fmt="gif")  # doctest: +SKIP
        [PosixPath('runs/FetchReach-v4/sherpa/superior/seed0/videos/sherpa_seed0_5000frames_actor_vs_heuristic.gif')]
    """
    if heuristic not in ("side", "separate", "none"):
        raise ValueError(f"heuristic={heuristic!r}: use side, separate or none.")
    if fmt not in ("mp4", "gif"):
        raise ValueError(f"format={fmt!r}: use mp4 or gif.")
    if isinstance(fps, bool) or not isinstance(fps, numbers.Real) or not fps > 0:
        raise ValueError(f"fps={fps!r}: must be a number > 0.")
    for name, value, low in (("episodes", episodes, 1), ("width", width, 1), ("seed", seed, 0)):
        if name == "width" and value is None:
            continue
        if not is_count(value, low):
            raise ValueError(f"{name}={value!r}: must be an integer >= {low}" + (" (or null)." if name == "width" else "."))
    rundir = RunDir(run_dir)
    cfg = rundir.read_config()
    task, max_steps = cfg.env.task, task_spec(cfg.env.task).max_episode_steps
    out = Path(out) if out else rundir.videos_dir
    env = make_render_env(task, seed)
    try:
        pi_h = task_heuristic(cfg)
        learns = get_method(cfg.method).learns
        actor, frames_trained = load_actor(rundir.path, env, cfg.device) if learns else (None, 0)
        label = config_label(cfg)
        players = ([] if actor is None else [("actor", actor)]) + (
            [("heuristic", pi_h)] if heuristic != "none" or actor is None else [])
        clips: dict[str, list[np.ndarray]] = {name: [] for name, _ in players}
        for i in range(int(episodes)):
            for name, policy in players:
                f, ok = render_episode(env, policy, max_steps, seed=seed + i)
                clips[name].append(caption(resize(f, width), f"{name} ep{i} {'success' if ok else 'fail'}"))
                log.info("%s episode %d: %s (%d frames)", name, i, "success" if ok else "fail", len(f))
    finally:
        env.close()
    stem = f"{label}_seed{cfg.seed}_{frames_trained}frames"
    if heuristic == "side" and len(players) == 2:
        eps = []
        for a, h in zip(clips["actor"], clips["heuristic"]):
            n = max(len(a), len(h))
            eps.append(np.concatenate([pad(a, n), pad(h, n)], axis=2))
        return [write_video(np.concatenate(eps), out / f"{stem}_actor_vs_heuristic.{fmt}", fps)]
    return [write_video(np.concatenate(eps), out / f"{stem}_{name}.{fmt}", fps) for name, eps in clips.items()]
