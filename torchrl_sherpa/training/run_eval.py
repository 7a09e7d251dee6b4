"""Measuring over many seeded episodes: a trained run's actor (from a checkpoint) and a heuristic.

A run's own evaluations (``eval.episodes``, 20 by default) are noisy: one 20-episode rate has a
95% interval ~±20 points wide. :func:`evaluate_run` plays the actor of a checkpoint, alone and
deterministic, on as many seeded episodes as asked, and optionally the run's heuristic on the
same episodes (same env seed and number of envs, same evaluation path: a user heuristic is
checked on a probe env of its own), so the two compare episode for episode (``"paired"``, with
the exact McNemar p-value). :func:`evaluate_heuristic` is the heuristic alone (the
"Heuristic" row of the paper's tables).

Every run of a sweep that shares a task, heuristic and evaluation seed plays its heuristic on the
same episodes; ``heuristic_cache=<dir>`` keeps those outcomes once and reads them back (keyed by
the task, the heuristic's id, the seed, episodes, envs, γ, the package versions and the hash of
the code that decides the episodes: the heuristic's file, the heuristics and envs packages, the
evaluation and metrics modules and this one), which halves the cost of evaluating a sweep.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import inspect
import json
import math
import os
import warnings
from pathlib import Path

from torchrl.envs.utils import ExplorationType

from torchrl_sherpa.counts import is_count
from torchrl_sherpa import evaluation as evaluation_module
from torchrl_sherpa.checkpoint import CheckpointError, load_checkpoint
from torchrl_sherpa.envs import make_env, task_spec
from torchrl_sherpa.evaluation import check_gamma, evaluate, first_other_episode, milestone_checks
from torchrl_sherpa.heuristics import build_heuristic
from torchrl_sherpa.metrics import mcnemar_exact, paired_counts
from torchrl_sherpa.training.labels import config_label, heuristic_id
from torchrl_sherpa.training.methods import get_method, make_actor_and_losses
from torchrl_sherpa.training.config import resolve_device
from torchrl_sherpa.training.rundir import RunDir
from torchrl_sherpa.training.validation import check_device

__all__ = ["check_counts", "evaluate_heuristic", "evaluate_run", "heuristic_cache_key", "load_actor"]


def _learned_run(run_dir: str | os.PathLike):
    rundir = RunDir(run_dir)
    cfg = rundir.read_config()
    if not get_method(cfg.method).learns:
        raise ValueError(f"{rundir.path} is a method={cfg.method} run: it has no actor "
                         "(recipes/eval_heuristic.py measures the heuristic).")
    return rundir, cfg


def _checkpoint(rundir: RunDir, checkpoint: str | os.PathLike | None) -> Path:
    if checkpoint is not None:
        path = Path(checkpoint)
        if not (path / "state.pt").is_file():  # checked before any env is built
            have = [c.name for c in rundir.checkpoints()]
            listed = ", ".join(have[-5:]) if have else "none"
            raise FileNotFoundError(
                f"checkpoint={str(checkpoint)!r}: not a checkpoint directory (no state.pt there); give a "
                f"ckpt_* directory, such as {rundir.checkpoints_dir}/<ckpt>, or leave it out for the latest "
                f"(this run's newest: {listed}).")
        return path
    latest = rundir.latest_checkpoint()
    if latest is None:
        raise FileNotFoundError(f"{rundir.path} has no checkpoint (checkpoints/ckpt_*): nothing trained to load.")
    return latest


def _loss_state(state: dict) -> dict:
    return state["parts"]["loss"] if "parts" in state else state["loss"]


def load_actor(run_dir: str | os.PathLike, env, device: str = "cpu", checkpoint: str | os.PathLike | None = None):
    """The actor of a run with the weights (and input normaliser) of a checkpoint.

    Builds the method's actor and loss as training does
    (:func:`~torchrl_sherpa.training.methods.make_actor_and_losses`) and loads the checkpoint's
    loss state into them. ``checkpoint``: a ``ckpt_*`` directory; default: the run's latest.

    Returns:
        ``(actor, frames)``: the actor in eval mode and the env frames the checkpoint was taken at.

    Raises:
        FileNotFoundError: the run has no ``config.yaml`` or no checkpoint, or ``checkpoint`` is
            not a checkpoint directory.
        ValueError: the run's method learns nothing (no actor).
        CheckpointError: the checkpoint cannot be loaded (e.g. truncated).
    """
    rundir, cfg = _learned_run(run_dir)
    path = _checkpoint(rundir, checkpoint)
    actor, _, loss, _ = make_actor_and_losses(cfg, env, device)
    try:
        state = load_checkpoint(path)
    except CheckpointError as err:
        raise CheckpointError(f"{err} (to evaluate another checkpoint of this run: "
                              f"checkpoint={rundir.checkpoints_dir}/ckpt_<frames>)") from err
    _check_same_run(state, cfg, path)
    loss.load_state_dict(_loss_state(state))
    actor.eval()
    return actor, int(state["frames"])


def _check_same_run(state: dict, cfg, path: Path) -> None:
    """Refuse a checkpoint written by another run (another task, method or training seed): its
    result would be filed, and reported, as this run's. Checkpoints that predate these keys pass."""
    for key, want in (("task", cfg.env.task), ("method", cfg.method), ("seed", cfg.get("seed"))):
        have = state.get(key)
        if have is not None and want is not None and have != want:
            raise CheckpointError(f"checkpoint={str(path)!r} was written by a run with {key}={have!r}, but this "
                                  f"run has {key}={want!r}: give one of this run's checkpoints (or none, the "
                                  "latest), or evaluate the run that wrote it.")


def evaluate_heuristic(
    task: str, variant: str = "superior", episodes: int = 500, seed: int = 0, num_envs: int = 10,
    source: str | None = None, outcomes_gamma: float | None = None, heuristic=None,
) -> dict:
    """Success of a task's heuristic over ``episodes`` seeded episodes, with a 95% interval.

    ``episodes`` is rounded up to a multiple of ``num_envs`` (every env plays whole rounds).
    ``source`` loads user code (checked on a probe env, not on the evaluation env); ``heuristic``,
    one already built by :func:`~torchrl_sherpa.heuristics.build_heuristic` from the same
    ``task``, ``variant`` and ``source``, is played instead of building it again. With
    ``outcomes_gamma`` set, the result also holds ``"outcomes"``: how the episodes went
    (:func:`~torchrl_sherpa.evaluation.summarize_outcomes` at that γ, and per-episode lists).

    Examples:
        >>> r = evaluate_heuristic("FetchReach-v4", episodes=4, num_envs=2)
        >>> r["success"], r["variant"]
        (1.0, 'superior')
    """
    check_counts(episodes, num_envs)
    if heuristic is None:
        heuristic = build_heuristic(task, variant, source, seed=seed)
    env = make_env(task, num_envs=num_envs, seed=seed)
    try:
        n = math.ceil(episodes / num_envs) * num_envs
        played = evaluate(env, heuristic, n, task_spec(task).max_episode_steps, ExplorationType.RANDOM,
                          1.0 if outcomes_gamma is None else outcomes_gamma, milestones=milestone_checks(heuristic))
    finally:
        env.close()
    return {"task": task, "variant": heuristic_id(variant, source), "source": source, "seed": seed,
            "milestone_names": _names(heuristic), **played.to_dict(outcomes=outcomes_gamma is not None)}


def check_counts(episodes, num_envs) -> None:
    """A ``ValueError`` naming ``episodes`` or ``num_envs`` unless each is an integer >= 1: what
    :func:`evaluate_heuristic` and :func:`evaluate_run` check first.

    Examples:
        >>> check_counts(500, 10)
        >>> check_counts(0, 10)
        Traceback (most recent call last):
        ValueError: episodes=0: must be an integer >= 1.
    """
    for name, v in (("episodes", episodes), ("num_envs", num_envs)):
        if not is_count(v):
            raise ValueError(f"{name}={v!r}: must be an integer >= 1.")


def heuristic_cache_key(task: str, variant: str, source: str | None, seed: int, episodes: int, num_envs: int,
                        gamma: float) -> str:
    """The file name under which ``heuristic_cache`` keeps a heuristic's evaluation: what decides
    its episodes and outcomes, with the hash of the file that holds the heuristic's code and the
    versions of the packages that simulate the task (the built-in heuristics' files all count).

    Examples:
        >>> heuristic_cache_key("FetchReach-v4", "superior", None, 0, 500, 10, 0.95)[:47]
        'FetchReach-v4_superior_seed0_500ep_10envs_g0.95'
    """
    code = b"".join(f.read_bytes() for f in _keyed_files(task, variant, source, seed))
    versions = []
    for pkg in ("torchrl_sherpa", "torch", "torchrl", "tensordict", "gymnasium", "gymnasium-robotics", "mujoco",
                "panda-gym", "pybullet"):
        try:
            versions.append(f"{pkg}={importlib.metadata.version(pkg)}")
        except importlib.metadata.PackageNotFoundError:
            pass
    digest = hashlib.sha1(code + ";".join(versions).encode()).hexdigest()[:16]
    return f"{task}_{heuristic_id(variant, source)}_seed{seed}_{episodes}ep_{num_envs}envs_g{float(gamma)!r}_{digest}.json"


def _keyed_files(task: str, variant: str, source: str | None, seed: int) -> list[Path]:
    """The files whose code :func:`heuristic_cache_key` hashes: the heuristic's own file (a
    user's, or a built-in one), every file of the built-in heuristics package and of the envs
    package (the tasks, their episode lengths and success readers, the simulators this project
    builds), the evaluation module's (what an episode's outcomes hold; its own file, not the file
    of the decorator that wraps :func:`~torchrl_sherpa.evaluation.evaluate`), this module's and
    the metrics' (the cached interval)."""
    from torchrl_sherpa import envs as envs_package
    from torchrl_sherpa import metrics as metrics_module

    files = [Path(inspect.getfile(type(build_heuristic(task, variant, source, seed=seed))))]
    files += sorted(Path(inspect.getfile(build_heuristic)).parent.glob("*.py"))
    files += sorted(Path(inspect.getfile(envs_package)).parent.rglob("*.py"))
    files += [Path(inspect.getfile(m)) for m in (evaluation_module, metrics_module)] + [Path(__file__)]
    return files


def _names(heuristic) -> list[str]:
    checks = milestone_checks(heuristic)
    return [] if checks is None else list(checks.condition_names)


def _milestones_of(cfg, seed: int):
    """The run's heuristic, to check its milestones on the actor's episodes (where they stall), or
    ``None``: it has no condition set, or a user heuristic's file no longer loads (the actor is
    still evaluated; a warning says why its milestones are not)."""
    try:
        return milestone_checks(build_heuristic(cfg.env.task, cfg.heuristic.variant, cfg.heuristic.get("source"), seed=seed))
    except (OSError, ImportError, ValueError) as err:  # HeuristicValidationError is a ValueError
        warnings.warn(f"the run's heuristic does not load ({err}); its milestones are not checked.", stacklevel=2)
        return None


def _cached_heuristic(cache: str | os.PathLike | None, task: str, cfg, n: int, seed: int, num_envs: int,
                      gamma: float) -> dict:
    source = cfg.heuristic.get("source")
    if cache is None:
        return evaluate_heuristic(task, cfg.heuristic.variant, n, seed=seed, num_envs=num_envs, source=source,
                                  outcomes_gamma=gamma)
    path = Path(cache) / heuristic_cache_key(task, cfg.heuristic.variant, source, seed, n, num_envs, gamma)
    if path.is_file():
        return {**json.loads(path.read_text()), "_cache_file": str(path)}
    h = evaluate_heuristic(task, cfg.heuristic.variant, n, seed=seed, num_envs=num_envs, source=source,
                           outcomes_gamma=gamma)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(h))
    os.replace(tmp, path)  # atomic: two evaluations may fill the same entry at once
    return h


def _check_same_episodes(actor_starts: list[float], heuristic_starts: list[float], task: str,
                         cache_file: str | None = None) -> None:
    """Raise unless the actor and the heuristic started every episode at the same goal distance:
    a paired test (McNemar) on episodes that are not the same would read as one and mean nothing.
    ``cache_file``: where the heuristic's outcomes were read from, named in the error."""
    cached = (f" The heuristic's outcomes came from the cache file {cache_file}: delete it (it may predate a "
              "change to the task) and evaluate again." if cache_file else "")
    if len(actor_starts) != len(heuristic_starts):
        raise RuntimeError(f"{task}: the actor played {len(actor_starts)} episodes and the heuristic "
                           f"{len(heuristic_starts)}; they cannot be paired.{cached}")
    i = first_other_episode(actor_starts, heuristic_starts)
    if i is not None:
        raise RuntimeError(f"{task}: episode {i} is not the same for the actor and the heuristic (start goal "
                           f"distance {actor_starts[i]:.6g} vs {heuristic_starts[i]:.6g}), so their outcomes cannot "
                           "be paired; the evaluation env must reset each env once a round whatever the policy does."
                           + cached)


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
    heuristic_cache: str | os.PathLike | None = None,
) -> dict:
    """Success of a run's actor (deterministic, alone) over ``episodes`` seeded episodes, with a 95% interval.

    Args:
        run_dir: the run directory (``config.yaml``, ``checkpoints/``).
        episodes: rounded up to a multiple of ``num_envs``.
        seed, num_envs: the evaluation envs (``make_env(task, num_envs, seed)``).
        checkpoint: a ``ckpt_*`` directory; default: the latest.
        heuristic: also play the run's heuristic (its variant or user source) on the same
            episodes; ``"paired"`` then counts the episodes both, only the actor, only the
            heuristic and neither solved, with the exact McNemar p-value (``"mcnemar_p"``) and
            ``"same_episodes": True`` (each episode started alike for both; otherwise it raises).
        outcomes: also say how the episodes went (``"outcomes"``:
            :func:`~torchrl_sherpa.evaluation.summarize_outcomes`, with per-episode lists).
        gamma: the discount of the outcomes' returns; default: the run's ``optim.gamma``.
        heuristic_cache: a directory where the heuristic's outcomes on these episodes are kept
            and read back by the next run of the same task, heuristic and seed
            (:func:`heuristic_cache_key`); default: none, the heuristic plays every time.

    Returns:
        A dict: ``task``, ``method``, ``run``, ``checkpoint``, ``frames``, ``episodes``, ``seed``,
        ``success``, ``ci95``, ``milestone_names`` (empty when the run's heuristic has no condition
        set) and ``milestones_reached`` (the share of the actor's episodes in which each of the run
        heuristic's milestone conditions held: where the episodes that fail stall; absent with no
        names); with ``heuristic``, ``"heuristic"`` (:func:`evaluate_heuristic`'s dict, with its own
        ``milestones_reached``) and ``"paired"``; with ``outcomes``, ``"outcomes"``.

    Examples:
        >>> r = evaluate_run("runs/FetchReach-v4/sherpa/superior/seed0", episodes=20)  # doctest: +SKIP
        >>> r["success"], r["ci95"]  # doctest: +SKIP
        (1.0, [0.839, 1.0])
    """
    check_counts(episodes, num_envs)
    if not is_count(seed, low=0):
        raise ValueError(f"seed={seed!r}: the evaluation env's seed must be an integer >= 0.")
    check_device(device)
    device = str(resolve_device(device))
    rundir, cfg = _learned_run(run_dir)
    task = cfg.env.task
    path = _checkpoint(rundir, checkpoint)
    if gamma is not None:
        check_gamma(gamma, " (or null: the run's optim.gamma)")
    gamma = float(cfg.optim.gamma) if gamma is None else float(gamma)
    n = math.ceil(episodes / num_envs) * num_envs
    milestones = _milestones_of(cfg, seed)
    env = make_env(task, num_envs=num_envs, seed=seed, device=device)
    try:
        actor, frames = load_actor(rundir.path, env, device=device, checkpoint=path)
        played = evaluate(env, actor, n, task_spec(task).max_episode_steps, ExplorationType.DETERMINISTIC, gamma,
                          milestones=None if milestones is None else milestones.to(device))
    finally:
        env.close()
    result = {"task": task, "method": cfg.method, "label": config_label(cfg), "run": str(rundir.path), "checkpoint": str(path),
              "frames": frames, "seed": seed, "num_envs": num_envs, "milestone_names": _names(milestones),
              **played.to_dict(outcomes=outcomes)}
    if heuristic:
        h = _cached_heuristic(heuristic_cache, task, cfg, n, seed, num_envs, gamma)
        _check_same_episodes(played.outcomes["goal_distance_start"].tolist(),
                             h["outcomes"]["per_episode"]["goal_distance_start"], task, h.pop("_cache_file", None))
        a_wins = played.outcomes["success"].tolist()
        h_wins = h["outcomes"]["per_episode"]["success"]
        if not outcomes:
            del h["outcomes"]
        result["heuristic"] = h
        paired = dict(zip(("both", "actor_only", "heuristic_only", "neither"), paired_counts(a_wins, h_wins)))
        paired["mcnemar_p"] = mcnemar_exact(paired["actor_only"], paired["heuristic_only"])
        paired["same_episodes"] = True  # checked above: the report trusts no older Panda pairs
        result["paired"] = paired
    return result
