"""Heuristic demonstrations on disk: collect, save, load, and the replay the IL methods sample.

The imitation-learning baselines of the paper's Table I learn from "500 successful trajectories
per task collected via heuristics" (§IV-B-3). :func:`collect_demos` plays a heuristic on the
task (the one evaluation path, :mod:`torchrl_sherpa.evaluation`), keeps the episodes that
succeed until it has the number asked for, and :func:`save_demos` writes them as a TorchRL
replay buffer (memmap storage, TED layout: ``observation``, ``achieved_goal``,
``desired_goal``, ``observation_goal``, ``action``, ``("next", ...)`` with ``reward``,
``done``/``terminated``/``truncated``, plus ``episode`` and ``relay_source``) beside a JSON
manifest (task, heuristic, seed, the success rate met on the way, counts, observation layout,
package versions). :func:`load_demos` is the one call that reads them back and refuses a file
from another task or observation layout.

:func:`export_minari` and :func:`import_minari` move them to and from Minari, the Farama
dataset format (the ``minari`` extra), so demonstrations from elsewhere train here too.

The failed heuristic episodes (and, if asked, episodes of uniformly random actions) are kept
in a second buffer, ``suboptimal``: DemoDICE's union dataset is the demonstrations plus these.

:class:`DemoReplay` is the IL methods' replay: it samples half of each batch from the
demonstrations (rows tagged ``relay_source == HEURISTIC``, the expert rows every IL loss
reads) and half from the online buffer (online methods) or the suboptimal data (DemoDICE), or
the whole batch from the demonstrations (BC).

Examples:
    >>> import tempfile
    >>> from torchrl_sherpa.envs import make_env
    >>> from torchrl_sherpa.heuristics import make_heuristic
    >>> env = make_env("FetchReach-v4", num_envs=2, seed=0)
    >>> demos = collect_demos(env, make_heuristic("FetchReach-v4"), "FetchReach-v4", episodes=4, seed=0)
    >>> demos.episodes, demos.data.shape[0], demos.manifest["success_rate"]
    (4, 200, 1.0)
    >>> path = save_demos(demos, tempfile.mkdtemp())
    >>> rb = load_demos(path, task="FetchReach-v4")
    >>> len(rb), rb.sample(8)["relay_source"].unique().tolist()
    (200, [1])
"""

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

from torchrl_sherpa.evaluation import _rounds, episode_successes
from torchrl_sherpa.relay import ACTOR, HEURISTIC

__all__ = [
    "DEMO_FORMAT", "DemoError", "DemoReplay", "Demos", "collect_demos", "demo_buffer", "export_minari", "import_minari", "first_episode_mask", "load_demos",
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
    other episodes' rows (``suboptimal``) and the manifest written beside them."""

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

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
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


def save_demos(demos: Demos, path: str | os.PathLike) -> Path:
    """Writes ``demos`` under ``path``: ``demos/`` and ``suboptimal/`` (TorchRL replay buffers
    written by ``ReplayBuffer.dumps``: one memmap file per entry) and ``manifest.json``; returns ``path``. An existing demo directory
    is refused (a demo set is written once)."""
    path = Path(path)
    if (path / "manifest.json").exists():
        raise DemoError(f"{path} already holds demonstrations (manifest.json): write to a new directory.")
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


class DemoReplay:
    """The replay of the IL methods: demonstrations (expert rows) beside a second source.

    ``second`` is ``"online"`` (GAIL, AIRL, IQ-Learn, ValueDICE: collected frames go to an
    online buffer, and each batch is ``batch_size // 2`` demo rows + ``batch_size // 2`` online
    rows), ``"union"`` (DemoDICE: half demo rows, half rows of the union of demonstrations and
    ``suboptimal`` data; collected frames are dropped) or ``None`` (BC: the whole batch from the
    demonstrations; collected frames are dropped). Demo rows carry ``relay_source ==
    HEURISTIC``, the others ``ACTOR``: the IL losses read the source as the expert mask.
    Online methods wait until the online buffer holds ``learning_starts`` frames; offline ones
    start at once. Same Trainer hooks as :class:`~torchrl_sherpa.SourceSplitReplayBuffer`.

    Examples:
        >>> demo = _buffer(10); _ = demo.extend(TensorDict({"x": torch.ones(10, 1),
        ...     "relay_source": torch.ones(10, 1, dtype=torch.int64)}, [10]))
        >>> rb = DemoReplay(demo, "online", batch_size=4, capacity=100)
        >>> _ = rb.extend(TensorDict({"x": torch.zeros(6, 1)}, [6]))
        >>> rb.sample()["relay_source"].flatten().tolist()
        [1, 1, 0, 0]
    """

    def __init__(
        self,
        demos: TensorDictReplayBuffer,
        second: str | None,
        batch_size: int,
        *,
        capacity: int = 1_000_000,
        suboptimal: TensorDictReplayBuffer | None = None,
        learning_starts: int = 0,
        keys: list | None = None,
        source_key: str = "relay_source",
    ) -> None:
        if second not in ("online", "union", None):
            raise ValueError(f"second={second!r}: use online, union or None.")
        if batch_size < 2 or batch_size % 2:
            raise ValueError(f"batch_size must be an even integer >= 2, got {batch_size!r}.")
        self.demos, self.second, self.batch_size = demos, second, int(batch_size)
        self.source_key, self.keys = source_key, None if keys is None else list(dict.fromkeys([*keys, source_key]))
        self.learning_starts = int(learning_starts) if second == "online" else 0
        if self.keys is not None:  # once here, not on every sample: the demo rows keep what the loss reads
            self.demos = demo_buffer(demos[:].select(*self.keys, strict=False))
        self.online = _buffer(capacity) if second == "online" else None
        self.union = None
        if second == "union":
            self.union = _buffer(len(demos) + (len(suboptimal) if suboptimal is not None else 0))
            # a copy: the demos' own rows keep their HEURISTIC tag
            self.union.extend(self._select(demos[:]).clone().set(source_key, self._tag(len(demos), ACTOR)))
            if suboptimal is not None and len(suboptimal):
                self.union.extend(self._select(suboptimal[:]))
        self.routed_frames = 0

    def _tag(self, n: int, source: int) -> torch.Tensor:
        return torch.full((n, 1), source, dtype=torch.int64)

    def _select(self, td: TensorDictBase) -> TensorDictBase:
        return td.select(*self.keys, strict=False) if self.keys is not None else td

    def __len__(self) -> int:
        return len(self.demos) + (len(self.online) if self.online is not None else 0)

    def extend(self, batch: TensorDictBase) -> TensorDictBase:
        """Stores a collected batch in the online buffer (online methods only); returns it."""
        mask = batch.get(("collector", "mask"), None)
        flat = (batch[mask] if mask is not None else batch).reshape(-1)
        if self.online is not None and flat.shape[0]:
            flat = self._select(flat).clone(False) if self.keys is not None else flat.clone(False)
            flat.set(self.source_key, self._tag(flat.shape[0], ACTOR).to(flat.device))
            self.online.extend(flat)
        self.routed_frames += flat.shape[0]
        return batch

    def sample(self, batch_size: int | None = None) -> TensorDictBase:
        """Demo rows first, then the second source's (see the class doc)."""
        b = self.batch_size if batch_size is None else int(batch_size)
        if self.second is None:
            return self._select(self.demos.sample(b))
        other = self.online if self.online is not None else self.union
        k = min(b // 2, len(other)) if len(other) else 0
        parts = [self._select(self.demos.sample(b - k))]
        if k:
            parts.append(self._select(other.sample(k)))
        return torch.cat(parts, 0) if len(parts) > 1 else parts[0]

    def _trainer_sample(self, batch) -> TensorDictBase:
        if self.online is not None and len(self.online) < max(self.learning_starts, 1):
            raise StopIteration  # the Trainer skips this batch's updates
        return self.sample()

    def register(self, trainer, name: str = "replay_buffer") -> None:
        """Hooks into a :class:`~torchrl.trainers.Trainer` like the other replays."""
        trainer.register_op("batch_process", self.extend)
        trainer.register_op("process_optim_batch", self._trainer_sample)
        trainer.register_module(name, self)

    def buffers(self) -> dict[str, TensorDictReplayBuffer]:
        """What a checkpoint dumps: the online buffer (the demos are on disk already)."""
        return {"online": self.online} if self.online is not None else {}

    def sizes(self) -> dict[str, int]:
        out = {"demos": len(self.demos)}
        if self.online is not None:
            out["online"] = len(self.online)
        if self.union is not None:
            out["union"] = len(self.union)
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"routed_frames": self.routed_frames, **({"online": self.online.state_dict()} if self.online else {})}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.routed_frames = int(state_dict["routed_frames"])
        if self.online is not None and "online" in state_dict:
            self.online.load_state_dict(state_dict["online"])



# -- Minari (the Farama dataset format): pip install -e ".[minari]" -------------------------------

_GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


def _minari():
    try:
        import minari
    except ImportError:
        raise ImportError("Minari export and import need the minari package: pip install -e \".[minari]\" "
                          "(or pip install 'minari[hdf5]').") from None
    return minari


def export_minari(path: str | os.PathLike, dataset_id: str, part: str = "demos"):
    """Writes the demonstrations under ``path`` as the local Minari dataset ``dataset_id``
    (one Minari episode per demo episode: goal-dict observations of ``T + 1`` steps, actions,
    rewards, terminations, truncations); returns the ``MinariDataset``. The manifest's task,
    heuristic and seed go into its description; Minari's ``MINARI_DATASETS_PATH`` says where."""
    import gymnasium as gym
    import numpy as np

    minari = _minari()
    from minari.data_collector.episode_buffer import EpisodeBuffer

    manifest = load_manifest(path)
    data = load_demos(path, part=part)[:]
    ids = data["episode"].reshape(-1)
    episodes = []
    for i, eid in enumerate(ids.unique(sorted=True).tolist()):
        ep = data[ids == eid]
        ep = ep[ep["step"].reshape(-1).argsort()]
        obs = {k: np.concatenate([ep[k].numpy(), ep["next", k][-1:].numpy()]) for k in _GOAL_KEYS}
        episodes.append(EpisodeBuffer(
            id=i, observations=obs, actions=ep["action"].numpy(),
            rewards=list(ep["next", "reward"].reshape(-1).numpy()),
            terminations=list(ep["next", "terminated"].reshape(-1).numpy()),
            truncations=list(ep["next", "truncated"].reshape(-1).numpy()),
        ))
    layout = manifest["layout"]
    obs_space = gym.spaces.Dict({k: gym.spaces.Box(-np.inf, np.inf, tuple(layout[k]), np.float32) for k in _GOAL_KEYS})
    act_space = gym.spaces.Box(-1.0, 1.0, tuple(layout["action"]), np.float32)
    return minari.create_dataset_from_buffers(
        dataset_id, episodes, action_space=act_space, observation_space=obs_space,
        algorithm_name=f"torchrl_sherpa heuristic ({manifest['heuristic']})",
        description=f"{manifest['task']}: {manifest['episodes']} successful episodes of the {manifest['heuristic']} "
                    f"heuristic (seed {manifest['seed']}), exported by torchrl_sherpa from {DEMO_FORMAT}.",
    )


def import_minari(dataset_id: str, task: str, out: str | os.PathLike, episodes: int | None = None) -> Path:
    """Reads the local Minari dataset ``dataset_id`` (goal-dict observations) into the demo
    directory ``out`` for ``task``, so that ``demos.path=<out>`` trains on it. Every episode
    counts as a demonstration (Minari records no success flag; ``is_success`` is read from the
    episode's infos where they have it, else left ``False``). ``episodes``: the first ones only."""
    minari = _minari()
    from torchrl_sherpa.envs import POLICY_OBS_KEY

    ds = minari.load_dataset(dataset_id)
    rows = []
    for n, ep in enumerate(ds.iterate_episodes()):
        if episodes is not None and n >= episodes:
            break
        obs = ep.observations
        if not isinstance(obs, dict) or any(k not in obs for k in _GOAL_KEYS):
            raise DemoError(f"Minari dataset {dataset_id!r}: its observations are not goal dicts with "
                            f"{', '.join(_GOAL_KEYS)}, which the goal tasks need.")
        t = len(ep.actions)
        cur = {k: torch.as_tensor(obs[k][:-1], dtype=torch.float32) for k in _GOAL_KEYS}
        nxt = {k: torch.as_tensor(obs[k][1:], dtype=torch.float32) for k in _GOAL_KEYS}
        term = torch.as_tensor(ep.terminations, dtype=torch.bool).reshape(t, 1)
        trunc = torch.as_tensor(ep.truncations, dtype=torch.bool).reshape(t, 1)
        info = getattr(ep, "infos", None) or {}
        succ = torch.as_tensor(info["is_success"][1:], dtype=torch.bool).reshape(t, 1) if "is_success" in info \
            else torch.zeros(t, 1, dtype=torch.bool)
        td = TensorDict({
            **cur, POLICY_OBS_KEY: torch.cat([cur["observation"], cur["desired_goal"]], -1),
            "action": torch.as_tensor(ep.actions, dtype=torch.float32),
            "episode": torch.full((t, 1), n, dtype=torch.int64), "step": torch.arange(t).unsqueeze(-1),
            "next": {**nxt, POLICY_OBS_KEY: torch.cat([nxt["observation"], nxt["desired_goal"]], -1),
                     "reward": torch.as_tensor(ep.rewards, dtype=torch.float32).reshape(t, 1),
                     "terminated": term, "truncated": trunc, "done": term | trunc, "is_success": succ},
        }, [t])
        rows.append(td)
    if not rows:
        raise DemoError(f"Minari dataset {dataset_id!r} holds no episodes.")
    data = torch.cat(rows, 0)
    data.set("relay_source", torch.full((data.shape[0], 1), HEURISTIC, dtype=torch.int64))
    manifest = {
        "format": DEMO_FORMAT, "task": task, "heuristic": f"minari:{dataset_id}", "seed": None,
        "episodes": len(rows), "rows": int(data.shape[0]), "episodes_played": len(rows), "success_rate": None,
        "suboptimal_rows": 0, "random_episodes": 0, "max_steps": max(r.shape[0] for r in rows),
        "layout": observation_layout(data),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "versions": _versions(),
    }
    return save_demos(Demos(data, None, manifest), out)
