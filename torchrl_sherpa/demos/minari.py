"""Demonstrations to and from Minari, the Farama dataset format (the ``minari`` extra)."""

from __future__ import annotations

import datetime
import os
from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_sherpa.demos.data import (
    DEMO_FORMAT, DemoError, Demos, _versions, load_demos, load_manifest, observation_layout, save_demos,
)
from torchrl_sherpa.relay import HEURISTIC

__all__ = ["export_minari", "import_minari"]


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
