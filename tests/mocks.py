"""Tiny mock envs and modules shared by the unit tests."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, InitTracker, StepCounter, TransformedEnv

OBS_DIM = 4


class MockGoalEnv(EnvBase):
    """A natively batched goal env: a point in 3-D moves by ``0.05 * action``.

    ``terminate_at`` (one int per env, 0 = never) ends an env's episode early at that step, to
    test resets that are not synchronised across a batch. Success: point within 5 cm of the goal.
    ``end_on_success`` also ends an episode on its first successful step, as panda-gym does.
    """

    def __init__(self, batch_size=(), terminate_at=None, seed: int = 0, end_on_success: bool = False):
        super().__init__(batch_size=torch.Size(batch_size))
        self.end_on_success = end_on_success
        B = self.batch_size
        self.observation_spec = Composite(
            observation=Unbounded((*B, OBS_DIM)),
            achieved_goal=Unbounded((*B, 3)),
            desired_goal=Unbounded((*B, 3)),
            is_success=Binary(n=1, shape=(*B, 1), dtype=torch.bool),
            shape=B,
        )
        self.action_spec = Bounded(-1.0, 1.0, (*B, 3))
        self.reward_spec = Unbounded((*B, 1))
        self.done_spec = Composite(
            done=Binary(n=1, shape=(*B, 1), dtype=torch.bool),
            terminated=Binary(n=1, shape=(*B, 1), dtype=torch.bool),
            truncated=Binary(n=1, shape=(*B, 1), dtype=torch.bool),
            shape=B,
        )
        ta = torch.zeros(B, dtype=torch.long) if terminate_at is None else torch.as_tensor(terminate_at)
        self.terminate_at = ta.reshape(*B, 1)
        self.count = torch.zeros((*B, 1), dtype=torch.long)
        self.pos = torch.zeros((*B, 3))
        self.goal = torch.zeros((*B, 3))
        self.rng = torch.Generator().manual_seed(seed)

    def _obs(self):
        obs = torch.cat([self.pos, self.count.float()], -1)
        succ = (self.pos - self.goal).norm(dim=-1, keepdim=True) < 0.05
        return obs, succ

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs):
        B = self.batch_size
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(*B, 1)
        new_goal = torch.rand((*B, 3), generator=self.rng) * 0.2
        if mask is None:
            mask = torch.ones((*B, 1), dtype=torch.bool)
        self.goal = torch.where(mask, new_goal, self.goal)
        self.pos = torch.where(mask, torch.zeros_like(self.pos), self.pos)
        self.count = torch.where(mask, torch.zeros_like(self.count), self.count)
        obs, succ = self._obs()
        false = torch.zeros((*B, 1), dtype=torch.bool)
        return TensorDict(
            observation=obs, achieved_goal=self.pos.clone(), desired_goal=self.goal.clone(),
            is_success=succ, done=false, terminated=false.clone(), truncated=false.clone(), batch_size=B,
        )

    def _step(self, tensordict: TensorDictBase):
        B = self.batch_size
        self.pos = self.pos + 0.05 * tensordict.get("action").clamp(-1, 1)
        self.count = self.count + 1
        obs, succ = self._obs()
        term = (self.terminate_at > 0) & (self.count >= self.terminate_at)
        if self.end_on_success:
            term = term | succ
        return TensorDict(
            observation=obs, achieved_goal=self.pos.clone(), desired_goal=self.goal.clone(),
            is_success=succ, reward=succ.float() - 1.0, done=term.clone(), terminated=term,
            truncated=torch.zeros_like(term), batch_size=B,
        )

    def _set_seed(self, seed):
        self.rng.manual_seed(int(seed or 0))


def make_mock_env(batch_size=(), max_steps: int = 50, terminate_at=None) -> TransformedEnv:
    """The mock wrapped the way ``make_env`` wraps real envs (InitTracker + StepCounter)."""
    env = TransformedEnv(MockGoalEnv(batch_size, terminate_at))
    env.append_transform(InitTracker())
    env.append_transform(StepCounter(max_steps=max_steps))
    return env


class _Const(torch.nn.Module):
    def __init__(self, value: float, action_dim: int):
        super().__init__()
        self.value, self.action_dim = float(value), int(action_dim)

    def forward(self, obs):
        return torch.full((*obs.shape[:-1], self.action_dim), self.value)


class ConstantPolicy(TensorDictModule):
    """Writes a constant action (to tell who acted from the action alone); picklable, for workers."""

    def __init__(self, value: float, action_dim: int = 3):
        super().__init__(_Const(value, action_dim), in_keys=["observation"], out_keys=["action"])


class _ReachFirst(torch.nn.Module):
    def __init__(self, k: int):
        super().__init__()
        self.k = k

    def forward(self, pos, goal):
        moves = (torch.arange(pos.shape[0]) < self.k).unsqueeze(-1)
        return torch.where(moves, ((goal - pos) / 0.05).clamp(-1, 1), torch.zeros_like(pos))


def reach_first(k: int) -> TensorDictModule:
    """A policy for a ``[N]`` mock batch: envs ``0..k-1`` move to the goal at full speed, the rest stand still."""
    return TensorDictModule(_ReachFirst(k), in_keys=["achieved_goal", "desired_goal"], out_keys=["action"])


class BadHeuristic(TensorDictModuleBase):
    """A heuristic that misbehaves in a chosen way: ``"raise"``, ``"shape"`` or ``"nokey"``."""

    def __init__(self, mode: str):
        super().__init__()
        self.mode = mode
        self.in_keys = ["observation"]
        self.out_keys = ["action"]

    def forward(self, td):
        if self.mode == "raise":
            raise ZeroDivisionError("boom")
        if self.mode == "shape":
            td.set("action", torch.zeros(*td.batch_size, 7))
        return td
