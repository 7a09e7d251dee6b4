"""Environment factory: one call from a task name to a ready TorchRL env.

Every env returned by :func:`make_env` has the same layout, whatever the suite:

* ``"observation"``, ``"achieved_goal"``, ``"desired_goal"``: the goal-env entries, float32;
* ``"observation_goal"``: the flat policy input, ``observation ⊕ desired_goal``;
* ``"is_success"``: the env's own success flag (bool, shape ``[*B, 1]``), every step;
* ``"is_init"`` (:class:`~torchrl.envs.InitTracker`) and ``"step_count"``
  (:class:`~torchrl.envs.StepCounter`, which also truncates at the task's episode length);
* the env's sparse reward, unchanged;
* optionally (``continue_on_success=True``), episodes that go on after success.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import torch
from torchrl.data import Binary, Composite
from torchrl.envs import (
    CatTensors,
    DoubleToFloat,
    EnvBase,
    InitTracker,
    ParallelEnv,
    SerialEnv,
    StepCounter,
    TransformedEnv,
)
from torchrl.envs.gym_like import BaseInfoDictReader
from torchrl.envs.libs.gym import GymEnv, GymWrapper

from torchrl_sherpa.envs.transforms import ContinueOnSuccess

__all__ = ["TaskSpec", "TASKS", "IsSuccessReader", "make_env", "make_gym_env", "POLICY_OBS_KEY", "SeedChain", "task_spec"]

#: Key of the flat policy input (``observation ⊕ desired_goal``).
POLICY_OBS_KEY = "observation_goal"


@dataclass(frozen=True)
class TaskSpec:
    """Static facts about a built-in task.

    Args:
        name: the gymnasium id.
        suite: ``"fetch"`` or ``"panda"`` (which package provides it).
        max_episode_steps: episode length ``l`` used for truncation and for the relay.
        long_horizon: whether the paper counts it among the long-horizon tasks.

    Examples:
        >>> spec = TASKS["PandaStack-v3"]
        >>> spec.suite, spec.max_episode_steps, spec.long_horizon
        ('panda', 100, True)
    """

    name: str
    suite: str
    max_episode_steps: int
    long_horizon: bool = False


TASKS: dict[str, TaskSpec] = {
    t.name: t
    for t in (
        TaskSpec("FetchReach-v4", "fetch", 50),
        TaskSpec("FetchPush-v4", "fetch", 50),
        TaskSpec("FetchPickAndPlace-v4", "fetch", 50),
        TaskSpec("FetchSlide-v4", "fetch", 50),
        TaskSpec("PandaReach-v3", "panda", 50),
        TaskSpec("PandaPush-v3", "panda", 50),
        TaskSpec("PandaPickAndPlace-v3", "panda", 50),
        TaskSpec("PandaStack-v3", "panda", 100, long_horizon=True),
        # ours (torchrl_sherpa/envs/long_horizon.py, docs/tasks.md), on gymnasium-robotics' Fetch
        TaskSpec("FetchStack-v0", "fetch", 100, long_horizon=True),
        TaskSpec("FetchClean-v0", "fetch", 150, long_horizon=True),
        TaskSpec("FetchBoxPlace-v0", "fetch", 100, long_horizon=True),
    )
}


def task_spec(task: str) -> TaskSpec:
    """Returns the :class:`TaskSpec` of ``task``, or raises a ``ValueError`` naming the known tasks."""
    try:
        return TASKS[task]
    except KeyError:
        raise ValueError(
            f"Unknown task {task!r}. Known tasks: {', '.join(sorted(TASKS))}."
        ) from None


class IsSuccessReader(BaseInfoDictReader):
    """Reads ``info["is_success"]`` into a bool ``"is_success"`` entry of shape ``[1]``.

    TorchRL's ``default_info_dict_reader`` calls ``.dtype`` on the value, which fails on
    panda-gym's plain Python ``bool``; this reader casts any scalar or array first, and writes
    ``False`` when the key is missing (gymnasium-robotics gives no ``is_success`` on reset).

    Examples:
        >>> reader = IsSuccessReader()
        >>> from tensordict import TensorDict
        >>> reader({"is_success": True}, TensorDict())["is_success"]
        tensor([True])
    """

    def __init__(self) -> None:
        self._info_spec = Composite(is_success=Binary(n=1, shape=(1,), dtype=torch.bool))

    def __call__(self, info_dict: dict[str, Any], tensordict):
        val = info_dict.get("is_success", False) if isinstance(info_dict, dict) else False
        arr = np.asarray(val, dtype=np.float64).reshape(-1)[:1]
        if arr.size == 0:
            arr = np.zeros(1)
        tensordict.set("is_success", torch.as_tensor(arr > 0.5).reshape(1))
        return tensordict

    @property
    def info_spec(self):
        return self._info_spec


def _register_suites(suite: str) -> None:
    import gymnasium as gym

    if suite == "fetch":
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
        from torchrl_sherpa.envs.registration import register_long_horizon_envs

        register_long_horizon_envs()
    elif suite == "panda":
        import panda_gym  # noqa: F401  (registers Panda*-v3 on import)


class SeedChain(gym.Wrapper):
    """A gymnasium wrapper that keeps an env reproducible after its one seeded reset.

    panda-gym 3.0.7 re-seeds its task RNG on *every* reset (``seeding.np_random(seed)``), so
    a reset without a seed — every reset after the first — draws goals and object positions
    from fresh OS entropy, and ``make_env("PandaPush-v3", seed=0)`` gave other episodes in
    every process. This wrapper remembers a generator seeded by the last seeded reset and
    hands each unseeded reset the next seed from it: the same seed gives the same episode
    sequence, different seeds different ones. Before any seeded reset it changes nothing.

    Examples:
        >>> import panda_gym  # doctest: +ELLIPSIS
        ...
        >>> env = SeedChain(gym.make("PandaReach-v3"))
        >>> a = [env.reset(seed=0)[0]["desired_goal"]] + [env.reset()[0]["desired_goal"] for _ in range(2)]
        >>> b = [env.reset(seed=0)[0]["desired_goal"]] + [env.reset()[0]["desired_goal"] for _ in range(2)]
        >>> all((x == y).all() for x, y in zip(a, b))
        True
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._seed_rng: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._seed_rng = np.random.default_rng(int(seed))
        elif self._seed_rng is not None:
            seed = int(self._seed_rng.integers(2**31 - 1))
        return self.env.reset(seed=seed, options=options)


# GymEnv's own keyword arguments; the rest go to gymnasium.make
_TORCHRL_GYM_KWARGS = ("from_pixels", "pixels_only", "frame_skip", "categorical_action_encoding", "batch_size")


def make_gym_env(task: str, device: str | torch.device = "cpu", **gym_kwargs) -> EnvBase:
    """Builds one untransformed TorchRL gym env for ``task`` with the success reader.

    A :class:`~torchrl.envs.GymEnv`; for Panda tasks a :class:`~torchrl.envs.GymWrapper` around
    :class:`SeedChain`, so a seeded env replays the same episodes.

    Examples:
        >>> env = make_gym_env("FetchReach-v4")
        >>> "is_success" in env.reset().keys()
        True
    """
    spec = task_spec(task)
    _register_suites(spec.suite)
    if spec.suite == "panda":
        wrapper_kwargs = {k: gym_kwargs.pop(k) for k in _TORCHRL_GYM_KWARGS if k in gym_kwargs}
        env = GymWrapper(SeedChain(gym.make(task, **gym_kwargs)), device=device, **wrapper_kwargs)
    else:
        env = GymEnv(task, device=device, **gym_kwargs)
    env.set_info_dict_reader(IsSuccessReader())
    return env


def _gym_env_factory(task: str, device: str, gym_kwargs: dict) -> EnvBase:
    return make_gym_env(task, device=device, **gym_kwargs)


def make_env(
    task: str,
    num_envs: int = 1,
    seed: int | None = None,
    device: str | torch.device = "cpu",
    parallel: bool = False,
    max_episode_steps: int | None = None,
    transforms: list | None = None,
    continue_on_success: bool = False,
    **gym_kwargs,
) -> TransformedEnv:
    """Builds a TorchRL env for a built-in task (see :data:`TASKS`).

    Args:
        task: a gymnasium id from :data:`TASKS`; anything else raises ``ValueError``.
        num_envs: how many copies to batch. ``1`` gives an unbatched env, more give a
            :class:`~torchrl.envs.SerialEnv` (or :class:`~torchrl.envs.ParallelEnv` when
            ``parallel=True``) with leading batch dimension ``num_envs``.
        seed: seeds the env(s); batched copies get consecutive seeds.
        device: device of the tensordicts the env returns.
        parallel: one process per env instead of stepping them serially.
        max_episode_steps: episode length; defaults to the task's own.
        transforms: extra transforms appended last (e.g. a
            :class:`~torchrl_sherpa.PhaseReward`).
        continue_on_success: episodes of tasks that end on success (panda-gym) go on to their
            step limit instead (:class:`~torchrl_sherpa.envs.ContinueOnSuccess`); a training
            option, evaluate without it. No effect on tasks that never end on success (Fetch).
        **gym_kwargs: forwarded to :class:`~torchrl.envs.GymEnv` (e.g. ``render_mode``).

    Examples:
        >>> env = make_env("FetchReach-v4", num_envs=2, seed=0)
        >>> td = env.reset()
        >>> td["observation_goal"].shape
        torch.Size([2, 13])
    """
    spec = task_spec(task)
    if not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}.")
    if not isinstance(continue_on_success, bool):
        raise TypeError(f"continue_on_success must be a bool, got {continue_on_success!r}.")
    max_steps = int(max_episode_steps or spec.max_episode_steps)
    factory: Callable[[], EnvBase] = functools.partial(
        _gym_env_factory, task, str(device), dict(gym_kwargs)
    )
    if num_envs == 1:
        base = factory()
    else:
        batched_cls = ParallelEnv if parallel else SerialEnv
        base = batched_cls(num_envs, factory, device=device)
    env = TransformedEnv(base)
    if continue_on_success:  # before StepCounter, which adds its truncation to "done"
        env.append_transform(ContinueOnSuccess())
    doubles = [
        k
        for k in ("observation", "achieved_goal", "desired_goal")
        if base.observation_spec[k].dtype == torch.float64
    ]
    if doubles:  # gymnasium-robotics gives float64, panda-gym float32
        env.append_transform(DoubleToFloat(in_keys=doubles))
    env.append_transform(
        CatTensors(["observation", "desired_goal"], out_key=POLICY_OBS_KEY, del_keys=False, sort=False)
    )
    env.append_transform(InitTracker())
    env.append_transform(StepCounter(max_steps=max_steps))
    for t in transforms or ():
        env.append_transform(t)
    if seed is not None:
        env.set_seed(int(seed))
    return env
