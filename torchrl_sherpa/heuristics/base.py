"""Base class of the rule-based heuristics π_H.

A heuristic is a :class:`~tensordict.nn.TensorDictModuleBase` that reads the goal-env entries
(``"observation"``, ``"desired_goal"``) and writes ``"action"`` (inside ``[-1, 1]``) and
``"heuristic_phase"`` (int64, index of the active milestone condition, ``-1`` when none holds).
Everything is batched tensor code: one call handles any leading batch shape.

Its condition set C_1..C_K (paper eq. 9) is :meth:`Heuristic.conditions`: K mutually exclusive
boolean predicates on the state, ordered by task progress. The same predicates choose the
heuristic's rule at each step and pay the phase reward (:class:`~torchrl_sherpa.rewards.PhaseReward`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, Composite

from torchrl_sherpa.heuristics.coords import phase_of

__all__ = ["Heuristic", "RuleHeuristic", "move_towards", "exclusive"]


def _has_inductor_option(section: str, name: str) -> bool:
    try:
        from torch._inductor import config
    except ImportError:  # pragma: no cover - torch without Inductor
        return False
    return hasattr(getattr(config, section, None), name)


def move_towards(
    pos: torch.Tensor, target: torch.Tensor, gain: float, max_speed: float = 1.0
) -> torch.Tensor:
    """Proportional position command ``clip(gain * (target - pos), -max_speed, max_speed)``.

    Examples:
        >>> move_towards(torch.zeros(1, 3), torch.ones(1, 3), gain=10.0, max_speed=0.5)
        tensor([[0.5000, 0.5000, 0.5000]])
    """
    return (gain * (target - pos)).clamp(-max_speed, max_speed)


def exclusive(conditions: list[torch.Tensor]) -> torch.Tensor:
    """Stacks raw predicates into mutually exclusive ones: the latest-stage true one wins.

    Args:
        conditions: K bool tensors of shape ``[*B]``, ordered from the first milestone to the last.

    Returns:
        A bool tensor ``[*B, K]`` with at most one ``True`` per row.

    Examples:
        >>> exclusive([torch.tensor([True, True]), torch.tensor([False, True])])
        tensor([[ True, False],
                [False,  True]])
    """
    raw = torch.stack(conditions, dim=-1)
    # a condition holds exclusively if it holds and no later one does
    later = raw.flip(-1).cumsum(-1).flip(-1) - raw.long()
    return raw & (later == 0)


class Heuristic(TensorDictModuleBase):
    """Base class: subclasses implement :meth:`conditions` and :meth:`act`.

    Keyword Args:
        observation_key: key of the robot/object observation vector.
        goal_key: key of the desired goal.
        action_key: where to write the action.
        phase_key: where to write the active phase index.

    Examples:
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> from tensordict import TensorDict
        >>> h = make_heuristic("FetchReach-v4")
        >>> td = TensorDict({"observation": torch.zeros(5, 10), "desired_goal": torch.ones(5, 3)}, [5])
        >>> h(td)["action"].shape
        torch.Size([5, 4])
    """

    #: names of the conditions C_1..C_K, in task order
    condition_names: tuple[str, ...] = ()
    #: action dimension of the task
    action_dim: int = 4

    def __init__(
        self,
        *,
        observation_key="observation",
        goal_key="desired_goal",
        action_key="action",
        phase_key="heuristic_phase",
    ) -> None:
        super().__init__()
        self.observation_key = observation_key
        self.goal_key = goal_key
        self.action_key = action_key
        self.phase_key = phase_key
        self.in_keys = [observation_key, goal_key]
        self.out_keys = [action_key, phase_key]
        self._compiled_core = None

    def compile_core(self, **compile_kwargs) -> Heuristic:
        """Fuses the tensor part of :meth:`forward` (conditions, rules, clamp) with
        :func:`torch.compile`; returns ``self``.

        The rules are dozens of small element-wise ops, so eager PyTorch spends most of a call
        in per-op overhead; one fused kernel is several times cheaper on large batches
        (``benchmarks/heuristic_cost.py``). The first call per input shape compiles (seconds;
        needs a C++ compiler on CPU). Outputs are unchanged. On CPU the kernel is one vectorized
        loop over the batch (the built-in rules are per coordinate, :mod:`~torchrl_sherpa.heuristics.coords`):
        unless ``mode`` is given, ``options`` gets ``cpp.enable_tiling_heuristics=False`` (where
        this torch has it), because Inductor's heuristic would otherwise keep a loop with 35 or
        more strided loads (every column read from the ``[B, D]`` observation is one) scalar.

        All heuristics share the code object of ``_core`` (and one ``_step`` per class), and
        Dynamo compiles one code object at most ``torch._dynamo.config.recompile_limit`` times
        (8) per process before it falls back to eager with its guard checks on top: compiling
        more than 8 heuristics in one process makes the later ones slower than eager. Call
        :func:`torch._dynamo.reset` between them (``benchmarks/heuristic_cost.py`` does).
        """
        if "mode" not in compile_kwargs and _has_inductor_option("cpp", "enable_tiling_heuristics"):
            # each coordinate is a strided column of the observation; Inductor's CPU heuristic
            # drops SIMD at 35 strided loads, though the vectorized loop is ~1.5-2x faster here
            options = dict(compile_kwargs.pop("options", None) or {})
            options.setdefault("cpp.enable_tiling_heuristics", False)
            compile_kwargs["options"] = options
        self._compiled_core = torch.compile(self._core, **compile_kwargs)
        return self

    def __getstate__(self):  # a compiled function does not pickle (ParallelEnv workers)
        state = super().__getstate__() if hasattr(super(), "__getstate__") else self.__dict__.copy()
        state = dict(state)
        state["_compiled_core"] = None
        return state

    def _core(self, obs: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        action, cond = self.act_and_conditions(obs, goal)
        return action.clamp(-1.0, 1.0), self.phase_index(cond)

    def act_and_conditions(self, observation: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The action and the condition set of one batch of states (what :meth:`forward` uses).

        Default: :meth:`conditions`, then :meth:`act`. Heuristics whose rules yield both at once
        (:class:`RuleHeuristic`) evaluate them once.
        """
        cond = self.conditions(observation, goal)
        return self.act(observation, goal, cond), cond

    @property
    def spec(self) -> Composite:
        """The spec of the outputs: the action in ``[-1, 1]^action_dim`` (the rules clamp it)
        and the phase index in ``[-1, K-1]`` (``-1``: no condition holds). A collector reads it
        instead of calling the heuristic to find its outputs."""
        return Composite({
            self.action_key: Bounded(-1.0, 1.0, shape=(self.action_dim,)),
            self.phase_key: Bounded(-1, max(self.num_conditions - 1, -1), shape=(1,), dtype=torch.int64),
        })

    @property
    def num_conditions(self) -> int:
        """K, the size of the condition set."""
        return len(self.condition_names)

    def conditions(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The K mutually exclusive milestone predicates C_k(s), as a bool tensor ``[*B, K]``."""
        raise NotImplementedError(f"{type(self).__name__} must implement conditions()")

    def act(
        self, observation: torch.Tensor, goal: torch.Tensor, conditions: torch.Tensor
    ) -> torch.Tensor:
        """The action ``[*B, action_dim]`` given the state and its condition values."""
        raise NotImplementedError(f"{type(self).__name__} must implement act()")

    @staticmethod
    def phase_index(conditions: torch.Tensor) -> torch.Tensor:
        """Index of the true condition per row (``-1`` when none holds), shape ``[*B, 1]``."""
        if conditions.shape[-1] == 0:  # an empty condition set: no phase ever holds
            return torch.full((*conditions.shape[:-1], 1), -1, dtype=torch.long, device=conditions.device)
        any_ = conditions.any(-1, keepdim=True)
        idx = conditions.long().argmax(-1, keepdim=True)
        return torch.where(any_, idx, torch.full_like(idx, -1))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get(self.observation_key)
        goal = tensordict.get(self.goal_key)
        core = getattr(self, "_compiled_core", None) or self._core
        action, phase = core(obs, goal)
        tensordict.set(self.action_key, action)
        tensordict.set(self.phase_key, phase)
        return tensordict


class RuleHeuristic(Heuristic):
    """A heuristic whose rules are written per coordinate and give the action and the conditions together.

    Subclasses implement ``_step(observation, goal) -> (action, conditions)``: the action as a list
    of ``action_dim`` tensors ``[*B]`` (one per action component) and the K mutually exclusive
    conditions as a list of bool tensors ``[*B]`` (:func:`~torchrl_sherpa.heuristics.coords.exclusive_parts`).
    Positions are handled with :mod:`torchrl_sherpa.heuristics.coords` (one ``[*B]`` tensor per
    coordinate), which a fused kernel (:meth:`compile_core`) runs as one vectorized loop over the
    batch. The rules are evaluated once per call; :meth:`conditions` and :meth:`act` stack them.

    Examples:
        >>> from torchrl_sherpa.heuristics import coords
        >>> class GoUp(RuleHeuristic):
        ...     condition_names = ("high",)
        ...     action_dim = 3
        ...     def _step(self, observation, goal):
        ...         z = observation[..., 2]
        ...         zero = torch.zeros_like(z)
        ...         return [zero, zero, torch.ones_like(z)], coords.exclusive_parts([z > 1.0])
        >>> from tensordict import TensorDict
        >>> GoUp()(TensorDict({"observation": torch.zeros(2, 3), "desired_goal": torch.zeros(2, 3)}, [2]))["action"]
        tensor([[0., 0., 1.],
                [0., 0., 1.]])
    """

    def _step(self, observation: torch.Tensor, goal: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        raise NotImplementedError(f"{type(self).__name__} must implement _step()")

    def _core(self, obs: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        action, conditions = self._step(obs, goal)
        return torch.stack(action, -1).clamp(-1.0, 1.0), phase_of(conditions)

    def act_and_conditions(self, observation, goal):
        action, conditions = self._step(observation, goal)
        return torch.stack(action, -1), torch.stack(conditions, -1)

    def conditions(self, observation, goal):
        return self.act_and_conditions(observation, goal)[1]

    def act(self, observation, goal, conditions=None):
        """The action; the rules derive the conditions themselves, so ``conditions`` is unused."""
        return self.act_and_conditions(observation, goal)[0]
