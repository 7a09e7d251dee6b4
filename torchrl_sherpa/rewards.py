"""Phase rewards (paper eq. 9-11) as a TorchRL :class:`~torchrl.envs.Transform`."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs.transforms import Transform

__all__ = ["PhaseReward"]


class PhaseReward(Transform):
    """Adds ``r_phase = Σ_k C_k(s) (1 - d_k)`` to the env reward (paper eq. 9-11).

    ``C_1..C_K`` are the heuristic's mutually exclusive milestone conditions
    (:meth:`~torchrl_sherpa.heuristics.Heuristic.conditions`). ``d_k`` ("latched") starts at 0
    on every episode start, becomes 1 once ``C_k`` has held, and stays 1: each milestone pays
    +1 exactly once per episode, on the step it is first reached.

    **Which state is tested.** The reward ``r_t`` of the transition ``(s_t, a_t, s_{t+1})`` tests
    ``C_k(s_{t+1})``, the state the action led to. That is how goal envs compute their own
    sparse reward (from the *next* achieved goal), it credits the action that reached the
    milestone, and it never pays for the reset state itself. The paper's
    ``C_k(s_t) (1 - d_k)`` is the same latching with time indexed on the state reached.

    Writes ``("next", "phase_reward")`` (the bonus alone, for logging) and keeps the latch in
    ``"phase_latched"`` (bool ``[*B, K]``), part of the observation spec so it survives
    batched/parallel envs.

    Args:
        heuristic: a :class:`~torchrl_sherpa.heuristics.Heuristic` (its ``conditions``,
            ``observation_key``, ``goal_key`` and ``num_conditions`` are used).

    Keyword Args:
        reward_key, latched_key, phase_reward_key, is_init_key: tensordict keys.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> h = make_heuristic("FetchReach-v4")
        >>> env = make_env("FetchReach-v4", seed=0, transforms=[PhaseReward(h)])
        >>> td = env.rollout(50, h)
        >>> int(td["next", "phase_reward"].sum())  # "gripper at goal" pays once
        1
    """

    def __init__(
        self,
        heuristic,
        *,
        reward_key="reward",
        latched_key="phase_latched",
        phase_reward_key="phase_reward",
        is_init_key="is_init",
    ) -> None:
        super().__init__(
            in_keys=[heuristic.observation_key, heuristic.goal_key],
            out_keys=[latched_key, phase_reward_key],
        )
        self.heuristic = heuristic
        self.reward_key = reward_key
        self.latched_key = latched_key
        self.phase_reward_key = phase_reward_key
        self.is_init_key = is_init_key

    @property
    def num_conditions(self) -> int:
        return int(self.heuristic.num_conditions)

    def _conditions(self, td: TensorDictBase) -> torch.Tensor:
        return self.heuristic.conditions(td.get(self.heuristic.observation_key), td.get(self.heuristic.goal_key))

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        shape = tensordict_reset.batch_size
        zeros = torch.zeros((*shape, self.num_conditions), dtype=torch.bool, device=tensordict_reset.device)
        is_init = tensordict_reset.get(self.is_init_key, None)
        old = tensordict.get(self.latched_key, None) if tensordict is not None else None
        if is_init is not None and old is not None and old.shape == zeros.shape:
            latched = torch.where(is_init.reshape(*shape, 1).bool(), zeros, old)
        else:
            latched = zeros
        tensordict_reset.set(self.latched_key, latched)
        tensordict_reset.set(self.phase_reward_key, torch.zeros((*shape, 1), device=tensordict_reset.device))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        latched = tensordict.get(self.latched_key, None)
        cond = self._conditions(next_tensordict)
        if latched is None:
            latched = torch.zeros_like(cond)
        pay = cond & ~latched
        bonus = pay.sum(-1, keepdim=True).to(next_tensordict.get(self.reward_key).dtype)
        next_tensordict.set(self.reward_key, next_tensordict.get(self.reward_key) + bonus)
        next_tensordict.set(self.phase_reward_key, bonus)
        next_tensordict.set(self.latched_key, latched | cond)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Offline use on a stored trajectory batch ``[*B, T]`` (time last), in place.

        Reads ``("next", obs/goal)``, ``"is_init"`` (episode starts) and the *environment*
        reward at ``("next", reward_key)``; writes the augmented reward there, and
        ``("next", "phase_reward")``.
        """
        T = tensordict.shape[-1]
        nxt = tensordict.get("next")
        cond = self._conditions(nxt)  # [*B, T, K]
        init = tensordict.get(self.is_init_key, None)
        if init is None:
            init = torch.zeros((*tensordict.shape, 1), dtype=torch.bool, device=cond.device)
            init[..., 0, :] = True
        init = init.reshape(*tensordict.shape).bool()
        latched = torch.zeros_like(cond[..., 0, :])
        reward = nxt.get(self.reward_key)
        bonus = torch.zeros((*tensordict.shape, 1), dtype=reward.dtype, device=reward.device)
        for t in range(T):
            latched = torch.where(init[..., t : t + 1], torch.zeros_like(latched), latched)
            pay = cond[..., t, :] & ~latched
            bonus[..., t, :] = pay.sum(-1, keepdim=True)
            latched = latched | cond[..., t, :]
        nxt.set(self.reward_key, nxt.get(self.reward_key) + bonus)
        nxt.set(self.phase_reward_key, bonus)
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape = observation_spec.shape
        observation_spec[self.latched_key] = Binary(
            n=self.num_conditions, shape=(*shape, self.num_conditions), dtype=torch.bool,
            device=observation_spec.device,
        )
        observation_spec[self.phase_reward_key] = Unbounded(shape=(*shape, 1), device=observation_spec.device)
        return observation_spec
