"""Demonstrations: collect (play the heuristic, keep the successes), save, load, refuse a mismatch."""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase  # noqa: F401  (TensorDict: the doctests)
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers import RandomSampler
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType

from torchrl_sherpa.counts import is_count
from torchrl_sherpa.evaluation import _rounds, episode_successes
from torchrl_sherpa.relay import ACTOR, HEURISTIC

__all__ = [
    "DEMO_FORMAT", "DemoError", "Demos", "collect_demos", "demo_buffer", "first_episode_mask", "load_demos",
    "load_manifest", "observation_layout", "save_demos",
]
#: the manifest's ``format`` field: bumped when the on-disk layout changes
DEMO_FORMAT = "torchrl_sherpa.demos/1"
_PACKAGES = ("torch", "torchrl", "tensordict", "gymnasium", "gymnasium-robotics", "mujoco", "panda-gym", "pybullet")
#: the root entries whose shapes make the observation layout a demo file must match
_LAYOUT_KEYS = ("observation", "achieved_goal", "desired_goal", "observation_goal", "action")


class DemoError(ValueError):
    """Demonstrations that cannot be collected or do not fit the run (the message says why)."""


@dataclass
class Demos:
    """Collected demonstrations: the successful episodes' rows (``data``, ``[rows]``), the
    other episodes' rows (``suboptimal``) and the manifest written beside them.

    Examples:
        >>> demos = Demos(TensorDict({"action": torch.zeros(6, 4)}, [6]), None, {"episodes": 2})
        >>> demos.episodes, demos.data.batch_size
        (2, torch.Size([6]))
    """

    data: TensorDictBase
    suboptimal: TensorDictBase | None
    manifest: dict[str, Any]

    @property
    def episodes(self) -> int:
        return int(self.manifest["episodes"])


def first_episode_mask(rollout: TensorDictBase) -> torch.Tensor:
    """``[N, T]`` bool: the rows of each env's first episode (up to and with its first ``done``).

    Examples:
        >>> td = TensorDict({"next": {"done": torch.tensor([[[False], [True], [False]]])}}, [1, 3])
        >>> first_episode_mask(td).tolist()
        [[True, True, False]]
    """
    done = rollout.get(("next", "done")).reshape(*rollout.shape, -1).any(-1).long()
    return (done.cumsum(-1) - done) == 0


def observation_layout(td: TensorDictBase) -> dict[str, list[int]]:
    """The per-row shapes of the entries a demo file must share with the env (:data:`_LAYOUT_KEYS`)."""
    nd = td.ndim
    return {k: list(td.get(k).shape[nd:]) for k in _LAYOUT_KEYS if k in td.keys()}


def _versions() -> dict[str, str]:
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            pass
    return out


def _episodes(rollout: TensorDictBase, first_id: int) -> tuple[list[TensorDictBase], torch.Tensor]:
    """Each env's first episode as its own ``[T_i]`` tensordict (ids from ``first_id``), and their successes."""
    mask = first_episode_mask(rollout)
    success = episode_successes(rollout)
    eps = []
    for i in range(rollout.shape[0]):
        ep = rollout[i][mask[i]].clone()
        t = ep.shape[0]
        ep.set("episode", torch.full((t, 1), first_id + i, dtype=torch.int64))
        ep.set("step", torch.arange(t, dtype=torch.int64).unsqueeze(-1))
        eps.append(ep)
    return eps, success


def collect_demos(
    env: EnvBase,
    heuristic,
    task: str,
    episodes: int = 500,
    seed: int = 0,
    max_steps: int | None = None,
    max_tries: int | None = None,
    random_episodes: int = 0,
    heuristic_name: str = "superior",
) -> Demos:
    """Plays ``heuristic`` on ``env`` until ``episodes`` successful episodes are in hand.

    Args:
        env: the task's env (batched envs play one episode per env per round).
        heuristic: the policy to record (a heuristic module writing ``"action"``).
        task: the task id written into the manifest (and checked on load).
        episodes: successful episodes to keep.
        seed: the env's seed (written into the manifest; the env is seeded with it here).
        max_steps: episode length (default: the task's).
        max_tries: episodes to play at most (default ``10 * episodes``); the heuristic also
            stops early when its first ``min(100, max_tries)`` episodes hold no success.
        random_episodes: episodes of uniformly random actions to add to ``suboptimal``.
        heuristic_name: how the manifest names the heuristic (variant or user source).

    Raises:
        DemoError: when the heuristic does not reach ``episodes`` successes within the tries.
    """
    from torchrl_sherpa.envs import task_spec

    if not is_count(episodes):
        raise DemoError(f"episodes={episodes!r}: ask for at least one successful episode.")
    if random_episodes < 0:
        raise DemoError(f"random_episodes={random_episodes!r}: use 0 or more.")
    max_steps = int(max_steps or task_spec(task).max_episode_steps)
    max_tries = int(max_tries if max_tries is not None else 10 * episodes)
    if max_tries < episodes:
        raise DemoError(f"max_tries={max_tries} is below episodes={episodes}: it could never be met.")
    probe = min(100, max_tries)
    env.set_seed(int(seed))
    n_env = env.batch_size.numel() if env.batch_size else 1
    kept, failed, played, won, succeeded = [], [], 0, 0, 0
    while won < episodes and played < max_tries:
        for rollout in _rounds(env, heuristic, n_env, max_steps, ExplorationType.RANDOM):
            eps, success = _episodes(rollout, played)
            for ep, ok in zip(eps, success.tolist()):
                played += 1
                succeeded += int(ok)
                if ok and won < episodes:
                    kept.append(ep)
                    won += 1
                elif not ok:
                    failed.append(ep)
        if won == 0 and played >= probe:
            break
    if won < episodes:
        raise DemoError(
            f"The {heuristic_name} heuristic of {task} succeeded in {won} of {played} episodes "
            f"(max_tries={max_tries}): {episodes} successful episodes cannot be collected. Use a heuristic "
            "that succeeds (heuristic.variant / heuristic.source), fewer episodes, or more max_tries."
        )
    if random_episodes:
        failed.extend(_random_episodes(env, random_episodes, max_steps, played))
    data = torch.cat(kept, 0)
    data.set("relay_source", torch.full((data.shape[0], 1), HEURISTIC, dtype=torch.int64))
    subopt = None
    if failed:
        # the failed heuristic episodes carry the heuristic's own entries (its phase), random ones do not
        common = set.intersection(*(set(ep.keys(True, True)) for ep in failed))
        subopt = torch.cat([ep.select(*common) for ep in failed], 0)
        subopt.set("relay_source", torch.full((subopt.shape[0], 1), ACTOR, dtype=torch.int64))
    manifest = {
        "format": DEMO_FORMAT, "task": task, "heuristic": heuristic_name, "seed": int(seed),
        "episodes": won, "rows": int(data.shape[0]), "episodes_played": played,
        "success_rate": round(succeeded / played, 4) if played else None,  # every success, kept or not
        "suboptimal_rows": 0 if subopt is None else int(subopt.shape[0]),
        "random_episodes": int(random_episodes), "max_steps": max_steps,
        "layout": observation_layout(data),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "versions": _versions(),
    }
    return Demos(data, subopt, manifest)


class _Uniform:
    """Uniform random actions in ``env``'s action spec (a policy for :func:`_rounds`)."""

    def __init__(self, env: EnvBase) -> None:
        self.spec = env.action_spec

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        td.set("action", self.spec.rand())
        return td


def _random_episodes(env: EnvBase, n: int, max_steps: int, first_id: int) -> list[TensorDictBase]:
    out = []
    for rollout in _rounds(env, _Uniform(env), n, max_steps, ExplorationType.RANDOM):
        eps, _ = _episodes(rollout, first_id + len(out))
        out.extend(eps)
    return out[:n]


def _buffer(n: int) -> TensorDictReplayBuffer:
    """A uniform replay of capacity ``n`` in memory (``dumps`` writes it as memmap files)."""
    return TensorDictReplayBuffer(storage=LazyTensorStorage(n), sampler=RandomSampler(), batch_size=None)


def demo_buffer(data: TensorDictBase) -> TensorDictReplayBuffer:
    """``data`` (``[rows]``) in a uniform replay buffer of its size.

    Examples:
        >>> len(demo_buffer(TensorDict({"x": torch.zeros(3, 1)}, [3])))
        3
    """
    rb = _buffer(data.shape[0])
    rb.extend(data)
    return rb


def check_demo_dir_free(path: str | os.PathLike) -> Path:
    """``path`` as a :class:`~pathlib.Path` when no demo set is written there yet; a
    :class:`DemoError` otherwise (a demo set is written once). What :func:`save_demos` checks,
    callable before the episodes are played.

    Example:
        >>> import tempfile
        >>> check_demo_dir_free(tempfile.mkdtemp()).is_dir()
        True
    """
    path = Path(path)
    if (path / "manifest.json").exists():
        raise DemoError(f"{path} already holds demonstrations (manifest.json): write to a new directory.")
    return path


def save_demos(demos: Demos, path: str | os.PathLike) -> Path:
    """Writes ``demos`` under ``path``: ``demos/`` and ``suboptimal/`` (TorchRL replay buffers
    written by ``ReplayBuffer.dumps``: one memmap file per entry) and ``manifest.json``; returns ``path``. An existing demo directory
    is refused (a demo set is written once)."""
    path = check_demo_dir_free(path)
    path.mkdir(parents=True, exist_ok=True)
    for name, data in (("demos", demos.data), ("suboptimal", demos.suboptimal)):
        if data is None:
            continue
        rb = _buffer(data.shape[0])
        rb.extend(data)
        rb.dumps(path / name)
    tmp = path / "manifest.json.tmp"
    tmp.write_text(json.dumps(demos.manifest, indent=2) + "\n")
    tmp.replace(path / "manifest.json")  # last: a directory with a manifest is complete
    return path


def load_manifest(path: str | os.PathLike) -> dict[str, Any]:
    """The manifest of the demo directory ``path`` (a :class:`DemoError` if it is none)."""
    f = Path(path) / "manifest.json"
    if not f.is_file():
        raise DemoError(f"{path} holds no demonstrations (no manifest.json): collect them with "
                        "python recipes/collect_demos.py env.task=<task> out=<dir>.")
    manifest = json.loads(f.read_text())
    if manifest.get("format") != DEMO_FORMAT:
        raise DemoError(f"{f}: format {manifest.get('format')!r}, this version reads {DEMO_FORMAT!r}.")
    return manifest


def load_demos(
    path: str | os.PathLike,
    task: str | None = None,
    layout: dict[str, list[int]] | None = None,
    part: str = "demos",
) -> TensorDictReplayBuffer:
    """The demonstrations under ``path`` as a :class:`~torchrl.data.TensorDictReplayBuffer`.

    Args:
        path: a directory written by :func:`save_demos` (or ``recipes/collect_demos.py``).
        task: when given, the manifest's task must be this one.
        layout: when given (:func:`observation_layout` of an env rollout), the file's
            observation, goal and action shapes must equal it.
        part: ``"demos"`` (the successful episodes) or ``"suboptimal"``.

    Raises:
        DemoError: naming what differs.
    """
    manifest = load_manifest(path)
    if task is not None and manifest["task"] != task:
        raise DemoError(f"{path} holds demonstrations of {manifest['task']}, not of {task}.")
    if layout is not None:
        theirs = manifest["layout"]
        diff = {k: (theirs.get(k), v) for k, v in layout.items() if k in _LAYOUT_KEYS and theirs.get(k) != v}
        if diff:
            raise DemoError(f"{path}: its observation layout differs from the env's "
                            f"({', '.join(f'{k}: file {a}, env {b}' for k, (a, b) in diff.items())}).")
    if part not in ("demos", "suboptimal"):
        raise DemoError(f"part={part!r}: use demos or suboptimal.")
    rows = manifest["rows"] if part == "demos" else manifest["suboptimal_rows"]
    if not rows:
        raise DemoError(f"{path} holds no {part} rows.")
    rb = _buffer(rows)
    rb.loads(Path(path) / part)
    return rb
