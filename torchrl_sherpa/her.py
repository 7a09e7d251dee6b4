"""Hindsight Experience Replay for the SAC+HER, TD3+HER and RLingua baselines.

Built on :class:`torchrl.data.HERReplayBuffer` (TorchRL's relabelling at sample time). What we
add is what our goal envs need around it:

* **Which achieved goal relabels.** ``HERReplayBuffer`` copies ``achieved_goal_key`` of a
  transition ``j >= i`` of the same episode. We read ``("next", "achieved_goal")``, the goal
  reached *after* the action, as SB3 and OpenAI baselines do: a transition relabelled with the
  goal it reached itself then pays the success reward (with the root key it would not).
* **The flat policy input.** Our networks read ``"observation_goal"`` = observation ⊕
  desired goal; after relabelling it is rebuilt from the new goal (root and ``"next"``).
* **Which rows were relabelled.** ``"her_relabelled"`` (bool ``[B, 1]``) marks them, so RLingua's
  imitation term can skip heuristic actions whose goal was replaced.
* **Episodes kept contiguous.** HER finds episodes by their ``done`` flags in a 1-D storage;
  a batched collector interleaves envs. :class:`HERReplay` holds each env's unfinished episode
  and writes whole episodes only, in order.
* **Rewards recomputed by the env itself** (:func:`make_goal_reward_fn`): the task's own
  vectorised ``compute_reward(achieved_goal, desired_goal, info)``, plus the stored phase bonus
  when phase rewards are on (that bonus was paid for the original goal; HER keeps it as stored).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import HERReplayBuffer, LazyTensorStorage

from torchrl_sherpa.counts import is_count
from torchrl_sherpa.episodes import EpisodeStager
from torchrl_sherpa.envs import POLICY_OBS_KEY
from torchrl_sherpa.replay import TrainerReplay

__all__ = ["GoalHERReplayBuffer", "HERReplay", "make_goal_reward_fn"]

RELABELLED_KEY = "her_relabelled"


def make_goal_reward_fn(
    task: str,
    achieved_key=("next", "achieved_goal"),
    goal_key="desired_goal",
    phase_reward_key=("next", "phase_reward"),
) -> Callable[[TensorDictBase], torch.Tensor]:
    """The sparse reward of ``task`` for a batch of (achieved, desired) goals, as HER needs it.

    It calls the env's own vectorised ``compute_reward`` (gymnasium-robotics and panda-gym both
    accept batches), so a relabelled reward is exactly what the env would have paid. A stored
    ``("next", "phase_reward")`` is added back when present.

    Examples:
        >>> from tensordict import TensorDict
        >>> fn = make_goal_reward_fn("FetchReach-v4")
        >>> td = TensorDict({"desired_goal": torch.zeros(2, 3),
        ...                  ("next", "achieved_goal"): torch.tensor([[0., 0, 0], [1., 0, 0]])}, [2])
        >>> fn(td).squeeze(-1).tolist()
        [0.0, -1.0]
    """
    import gymnasium as gym

    from torchrl_sherpa.envs.make import _register_suites, task_spec

    spec = task_spec(task)
    _register_suites(spec.suite)
    env = gym.make(task).unwrapped  # only compute_reward is used; no reset needed
    compute = env.compute_reward

    def reward_fn(td: TensorDictBase) -> torch.Tensor:
        ag = td.get(achieved_key)
        g = td.get(goal_key)
        r = compute(ag.detach().cpu().numpy(), g.detach().cpu().numpy(), {})
        r = np.asarray(r, dtype=np.float32) + 0.0  # + 0.0: no negative zeros from -(d > eps)
        r = torch.as_tensor(r, device=ag.device).reshape(*ag.shape[:-1], 1)
        bonus = td.get(phase_reward_key, None)
        if bonus is not None:
            r = r + bonus.to(r.dtype).reshape(r.shape)
        return r

    reward_fn.env = env  # keeps the env alive with the function
    return reward_fn


class GoalHERReplayBuffer(HERReplayBuffer):
    """:class:`~torchrl.data.HERReplayBuffer` that also rebuilds the flat policy input.

    After TorchRL relabels ``desired_goal`` (root and ``"next"``), ``"observation_goal"`` is
    recomputed as ``observation ⊕ desired_goal`` and ``"her_relabelled"`` marks the relabelled
    rows. Defaults: ``strategy="future"``, ``her_ratio=0.8`` (k = 4 future goals per real one),
    goals from ``("next", "achieved_goal")``.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage
        >>> def rew(td):
        ...     d = (td["next", "achieved_goal"] - td["desired_goal"]).norm(dim=-1, keepdim=True)
        ...     return -(d > 0.05).float()
        >>> rb = GoalHERReplayBuffer(rew, storage=LazyTensorStorage(100))
        >>> td = TensorDict({"observation": torch.zeros(4, 2), "desired_goal": torch.ones(4, 3),
        ...     "achieved_goal": torch.zeros(4, 3), "observation_goal": torch.zeros(4, 5),
        ...     "next": TensorDict({"observation": torch.zeros(4, 2), "desired_goal": torch.ones(4, 3),
        ...         "achieved_goal": torch.zeros(4, 3), "observation_goal": torch.zeros(4, 5),
        ...         "reward": -torch.ones(4, 1), "done": torch.tensor([[False]] * 3 + [[True]])}, [4])}, [4])
        >>> _ = rb.extend(td)
        >>> batch = rb.sample(10)
        >>> bool((batch["observation_goal"][:, 2:] == batch["desired_goal"]).all())
        True
        >>> int(batch["her_relabelled"].sum())
        8
    """

    def __init__(
        self,
        reward_fn: Callable[[TensorDictBase], torch.Tensor],
        *,
        her_ratio: float = 0.8,
        strategy: str = "future",
        achieved_goal_key=("next", "achieved_goal"),
        observation_key="observation",
        policy_obs_key=POLICY_OBS_KEY,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            reward_fn, her_ratio=her_ratio, strategy=strategy, achieved_goal_key=achieved_goal_key, **kwargs
        )
        self.observation_key = observation_key
        self.policy_obs_key = policy_obs_key

    def _sample(self, batch_size: int):
        data, info = super()._sample(batch_size)
        n = data.shape[0]
        # HERReplayBuffer relabels the first int(n * her_ratio) rows when it found episodes
        n_her = int(n * self.her_ratio) if len(self._get_episode_ends(self._storage)) else 0
        relabelled = (torch.arange(n) < n_her).unsqueeze(-1)
        with data.unlock_():
            for prefix in ((), ("next",)):
                obs_key = prefix + (self.observation_key,)
                goal_key = prefix + (self.goal_key,)
                if data.get(obs_key, None) is None or data.get(prefix + (self.policy_obs_key,), None) is None:
                    continue
                flat = torch.cat([data.get(obs_key), data.get(goal_key)], -1)
                data.set(prefix + (self.policy_obs_key,), flat)
            data.set(RELABELLED_KEY, relabelled.to(data.device) if data.device is not None else relabelled)
        return data, info


class HERReplay(TrainerReplay):
    """One HER buffer in the Trainer, with the interface of :class:`~torchrl_sherpa.SourceSplitReplayBuffer`.

    :meth:`extend` takes a collector batch (``[T]`` or ``[num_envs, T]``), keeps each env's
    unfinished episode aside and writes finished episodes whole, so every episode is
    contiguous in the 1-D storage HER reads. (A checkpoint holds the written episodes; the
    unfinished ones, at most one episode per env, are dropped on resume, where the envs
    restart anyway.) :meth:`sample` draws ``batch_size`` relabelled transitions.

    Args:
        buffer: a :class:`GoalHERReplayBuffer`.
        batch_size: transitions per update.

    Keyword Args:
        learning_starts: stored transitions before the first update.
        done_key: the episode-end flag.

    Examples:
        >>> rb = HERReplay.make("FetchReach-v4", capacity=1000, batch_size=4)
        >>> from torchrl_sherpa.envs import make_env
        >>> env = make_env("FetchReach-v4", num_envs=2, seed=0)
        >>> _ = rb.extend(env.rollout(60, break_when_any_done=False))  # [2, 60]: one finished episode each
        >>> len(rb), rb.pending_frames
        (100, 20)
        >>> rb.sample()["observation_goal"].shape
        torch.Size([4, 13])
    """

    def __init__(
        self,
        buffer: GoalHERReplayBuffer,
        batch_size: int,
        *,
        learning_starts: int = 0,
        done_key=("next", "done"),
    ) -> None:
        if not is_count(batch_size):
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}.")
        self.buffer = buffer
        self.batch_size = batch_size
        self.learning_starts = int(learning_starts)
        self.done_key = done_key
        self._stager = EpisodeStager(done_key)

    @classmethod
    def make(
        cls,
        task: str,
        capacity: int,
        batch_size: int,
        *,
        her_ratio: float = 0.8,
        strategy: str = "future",
        learning_starts: int = 0,
        device: str | torch.device = "cpu",
        generator: torch.Generator | None = None,
    ) -> HERReplay:
        """A :class:`HERReplay` over a new buffer with the task's own reward function."""
        buffer = GoalHERReplayBuffer(
            make_goal_reward_fn(task),
            her_ratio=her_ratio,
            strategy=strategy,
            storage=LazyTensorStorage(int(capacity), device=device),
            generator=generator,
        )
        return cls(buffer, batch_size, learning_starts=learning_starts)

    def __len__(self) -> int:
        return len(self.buffer)

    @property
    def pending_frames(self) -> int:
        """Frames of unfinished episodes not yet written."""
        return self._stager.pending_frames

    @property
    def routed_frames(self) -> int:
        """Frames collected into this buffer so far (written or waiting)."""
        return self._stager.seen_frames

    @routed_frames.setter
    def routed_frames(self, value: int) -> None:
        self._stager.seen_frames = int(value)

    def buffers(self) -> dict[str, Any]:
        """The replay buffers a checkpoint dumps, by name."""
        return {"her": self.buffer}

    def extend(self, batch: TensorDictBase) -> TensorDictBase:
        """Writes the finished episodes of a collected batch; returns the batch unchanged."""
        for seq in self._stager.push(batch):
            self.buffer.extend(seq)
        return batch

    def sample(self, batch_size: int | None = None) -> TensorDictBase:
        """``batch_size`` transitions, ``her_ratio`` of them relabelled."""
        if len(self.buffer) == 0:
            raise RuntimeError("The HER buffer holds no finished episode yet: nothing to sample.")
        return self.buffer.sample(batch_size or self.batch_size)

    def sizes(self) -> dict[str, int]:
        return {"her": len(self.buffer)}

    def state_dict(self) -> dict[str, Any]:
        return {"buffer": self.buffer.state_dict(), "routed_frames": self.routed_frames}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.buffer.load_state_dict(state_dict["buffer"])
        self.routed_frames = int(state_dict["routed_frames"])
        self._stager.reset()


class StoredFutureGoals:
    """Hindsight relabelling at storage time, for the D_H/D_RL split (``her.split_relabel``).

    Called on each finished episode (an :class:`~torchrl_sherpa.episodes.EpisodeStager`'s
    output, one env's whole episodes in time order), it returns the episode plus ``k`` copies of
    each row whose source is in ``sources``, each with the goal replaced by an achieved goal of a
    uniformly drawn later step of the same episode (HER's "future"), the reward recomputed by
    ``reward_fn`` (phase rewards kept), the flat policy input rebuilt and ``"her_relabelled"`` set.
    Copies keep their row's ``relay_source``, so the split stays exact. ``k = 4`` is HER's
    ``her_ratio = 0.8``. Copies carry no Monte-Carlo bound (``-inf``, when the key exists).

    Examples:
        >>> from tensordict import TensorDict
        >>> def rew(td):
        ...     d = (td["next", "achieved_goal"] - td["desired_goal"]).norm(dim=-1, keepdim=True)
        ...     return -(d > 0.05).float()
        >>> ag = torch.tensor([[0.0], [1.0], [2.0]])
        >>> seq = TensorDict({"observation": torch.zeros(3, 1), "desired_goal": torch.full((3, 1), 9.0),
        ...     "observation_goal": torch.zeros(3, 2), "relay_source": torch.tensor([[0], [1], [0]]),
        ...     "next": {"observation": torch.zeros(3, 1), "desired_goal": torch.full((3, 1), 9.0),
        ...              "observation_goal": torch.zeros(3, 2), "achieved_goal": ag, "reward": -torch.ones(3, 1),
        ...              "done": torch.tensor([[False], [False], [True]])}}, [3])
        >>> out = StoredFutureGoals(rew, k=2, generator=torch.Generator().manual_seed(0))(seq)
        >>> out.shape, int(out["her_relabelled"].sum())  # 2 actor rows x 2 copies
        (torch.Size([7]), 4)
        >>> r = out["her_relabelled"].squeeze(-1)
        >>> bool((out["observation_goal"][r, 1:] == out["desired_goal"][r]).all())
        True
        >>> bool((out["desired_goal"][r] <= 2).all())  # goals achieved later in the episode
        True
    """

    def __init__(
        self,
        reward_fn: Callable[[TensorDictBase], torch.Tensor],
        k: int = 4,
        sources: tuple[int, ...] = (0,),
        *,
        generator: torch.Generator | None = None,
        achieved_key=("next", "achieved_goal"),
        goal_key="desired_goal",
        observation_key="observation",
        policy_obs_key=POLICY_OBS_KEY,
        source_key="relay_source",
        done_key=("next", "done"),
    ) -> None:
        if int(k) < 1:
            raise ValueError(f"k={k}: relabelled copies per transition must be >= 1.")
        self.reward_fn, self.k, self.sources = reward_fn, int(k), tuple(int(s) for s in sources)
        self.generator = generator
        self.achieved_key, self.goal_key, self.observation_key = achieved_key, goal_key, observation_key
        self.policy_obs_key, self.source_key, self.done_key = policy_obs_key, source_key, done_key

    def __call__(self, seq: TensorDictBase) -> TensorDictBase:
        n = seq.shape[0]
        source = seq.get(self.source_key).reshape(n)
        chosen = torch.zeros(n, dtype=torch.bool, device=source.device)
        for s in self.sources:
            chosen |= source == s
        rows = chosen.nonzero().squeeze(-1).repeat_interleave(self.k)
        seq = seq.clone(False)
        seq.set(RELABELLED_KEY, torch.zeros(n, 1, dtype=torch.bool, device=source.device))
        if rows.numel() == 0:
            return seq
        # the last step of each row's episode: the next done at or after it
        done = seq.get(self.done_key).reshape(n).bool()
        idx = torch.arange(n, device=source.device)
        ends = torch.where(done, idx, torch.full_like(idx, n - 1)).flip(0).cummin(0).values.flip(0)
        lo, hi = rows, ends[rows]
        u = torch.rand(rows.shape, generator=self.generator, device=source.device if self.generator is None
                       else self.generator.device)
        future = lo + (u * (hi - lo + 1).to(u.dtype)).long().clamp(max=(hi - lo))
        copies = seq[rows].clone()
        goal = seq.get(self.achieved_key)[future]
        for prefix in ((), ("next",)):
            copies.set(prefix + (self.goal_key,), goal.clone())
            obs = copies.get(prefix + (self.observation_key,), None)
            if obs is not None and copies.get(prefix + (self.policy_obs_key,), None) is not None:
                copies.set(prefix + (self.policy_obs_key,), torch.cat([obs, goal], -1))
        copies.set(("next", "reward"), self.reward_fn(copies).to(copies.get(("next", "reward")).dtype))
        copies.set(RELABELLED_KEY, torch.ones(rows.numel(), 1, dtype=torch.bool, device=source.device))
        if ("next", "mc_return") in copies.keys(True):
            copies.set(("next", "mc_return"), torch.full_like(copies.get(("next", "mc_return")), float("-inf")))
        return torch.cat([seq, copies], 0)
