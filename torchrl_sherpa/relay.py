"""SHERPA's segmented relay (paper eq. 4): who acts at each step, the learned actor or the heuristic.

:class:`RelayPolicy` cuts each episode into contiguous segments at random switch points
(:func:`draw_switch_points`) and alternates control between the two policies. It is a
:class:`~torchrl_sherpa.mixing.MixingPolicy`: it writes ``"relay_source"`` (:data:`ACTOR` /
:data:`HEURISTIC`) on every step, pickles and survives collector workers, and declares its
output spec (see :mod:`torchrl_sherpa.mixing`). The step-wise injection of HERPA and RLingua
is :class:`~torchrl_sherpa.injection.StepwiseInjectionPolicy`.

:data:`ACTOR`, :data:`HEURISTIC` and :class:`HeuristicOutputError` are re-exported here from
:mod:`torchrl_sherpa.mixing`.
"""

from __future__ import annotations

import logging

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Composite, Unbounded

from torchrl_sherpa.counts import is_count
from torchrl_sherpa.mixing import ACTOR, HEURISTIC, HeuristicOutputError, MixingPolicy

__all__ = ["ACTOR", "HEURISTIC", "HeuristicOutputError", "RelayPolicy", "draw_switch_points"]

log = logging.getLogger(__name__)


def draw_switch_points(
    batch: int, num_segments: int, episode_length: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Draws ``num_segments - 1`` distinct sorted switch points uniformly from ``[1, l-1]``.

    For 2 segments this is the paper's ``t_s ~ U(1, l-1)``. For more segments the paper is
    silent; we draw a uniformly random subset of size ``n-1`` of ``{1, ..., l-1}`` (every
    segment then holds at least one step). For ``n = 1`` no switch happens: the result is one
    column filled with ``l`` (a step that is never reached).

    Returns:
        An int64 tensor of shape ``[batch, max(n-1, 1)]``.

    Examples:
        >>> g = torch.Generator().manual_seed(0)
        >>> sp = draw_switch_points(4, 3, 50, g)
        >>> sp.shape, bool((sp[:, 0] < sp[:, 1]).all()), int(sp.min()) >= 1
        (torch.Size([4, 2]), True, True)
    """
    if num_segments == 1:
        return torch.full((batch, 1), episode_length, dtype=torch.int64)
    keys = torch.rand(batch, episode_length - 1, generator=generator)
    points = keys.argsort(dim=-1)[:, : num_segments - 1] + 1
    return points.sort(dim=-1).values


class RelayPolicy(MixingPolicy):
    """SHERPA's segmented relay between a learned actor and a heuristic (paper eq. 4).

    At the start of every episode (``is_init``) and independently for each env of a batch, the
    policy draws which of the two acts first (probability 1/2 each) and ``num_segments - 1``
    distinct switch points uniformly from ``[1, l-1]`` (:func:`draw_switch_points`). At step
    ``t`` (read from the env's ``"step_count"``) the active policy is the first one if the number
    of switch points ``<= t`` is even, the other one otherwise; so ``a_t = a^A_t`` for
    ``t < t_s`` and ``a^B_t`` after, for two segments. ``num_segments = 1`` hands the whole
    episode to one policy drawn at random.

    The per-env draw lives in the tensordict (``"relay_switches"``, ``"relay_first"``) with a
    primer (:meth:`make_tensordict_primer`), so the policy is right in single, serial and
    parallel envs and inside any collector; an episode that ends early simply starts a new
    draw at its reset. Under deterministic exploration only the actor acts.

    Args:
        actor: the learned policy (writes ``action_key``); for SAC, the probabilistic actor.
        heuristic: the rule-based policy (writes ``action_key``; may keep its own state).
        num_segments: segments per episode (1, 2 (default), 3, 5, 10 in the paper).
        max_episode_steps: the episode length ``l``.

    Keyword Args:
        switch_horizon: draw the switch points from ``[1, h-1]`` with ``h = switch_horizon``
            instead of ``[1, l-1]`` (``None``, the paper). A departure from the paper for tasks
            whose episodes end at success long before ``l``: with ``h`` near the heuristic's
            steps to success, far more heuristic-first episodes hand over before they end
            (those where the heuristic succeeds before ``t_s`` still do not).
        generator: a :class:`torch.Generator` for the draws (seed it, or call :meth:`seed`);
            ``None``: the process's global RNG (seeded per worker by TorchRL's collectors).
        action_key, source_key, is_init_key, step_count_key: tensordict keys.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> from torchrl.envs.utils import RandomPolicy  # doctest: +SKIP
        >>> env = make_env("FetchReach-v4", num_envs=2, seed=0)
        >>> heuristic = make_heuristic("FetchReach-v4")
        >>> relay = RelayPolicy(heuristic, heuristic, num_segments=2, max_episode_steps=50)
        >>> env.append_transform(relay.make_tensordict_primer())  # doctest: +ELLIPSIS
        TransformedEnv(...)
        >>> td = env.rollout(50, relay)
        >>> td["relay_source"].shape
        torch.Size([2, 50, 1])
    """

    def __init__(
        self,
        actor: TensorDictModuleBase,
        heuristic: TensorDictModuleBase,
        num_segments: int = 2,
        max_episode_steps: int = 50,
        *,
        switch_horizon: int | None = None,
        generator: torch.Generator | None = None,
        action_key="action",
        source_key="relay_source",
        is_init_key="is_init",
        step_count_key="step_count",
        switches_key="relay_switches",
        first_key="relay_first",
    ) -> None:
        if not is_count(num_segments):
            raise ValueError(f"num_segments must be an integer >= 1, got {num_segments!r}.")
        if not is_count(max_episode_steps):
            raise ValueError(f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}.")
        if max_episode_steps < 2 and num_segments > 1:
            raise ValueError(f"max_episode_steps={max_episode_steps}: an episode needs at least 2 steps to be split "
                             f"into num_segments={num_segments} segments.")
        if num_segments > max_episode_steps:
            raise ValueError(
                f"num_segments={num_segments} cannot fit an episode of {max_episode_steps} steps: "
                f"the {num_segments - 1} switch points are distinct steps of [1, {max_episode_steps - 1}], "
                f"so num_segments must be <= {max_episode_steps}."
            )
        if switch_horizon is not None:
            if isinstance(switch_horizon, bool) or not isinstance(switch_horizon, int) or not (
                max(num_segments, 2) <= switch_horizon <= max_episode_steps
            ):
                raise ValueError(
                    f"switch_horizon={switch_horizon!r}: the {num_segments - 1} switch points are distinct steps "
                    f"of [1, h-1], so h must be an integer in [{max(num_segments, 2)}, {max_episode_steps}] "
                    "(the episode length), or None for the paper's [1, l-1]."
                )
        self.num_segments = int(num_segments)
        self.max_episode_steps = int(max_episode_steps)
        self.switch_horizon = None if switch_horizon is None else int(switch_horizon)
        self.step_count_key = step_count_key
        self.switches_key = switches_key
        self.first_key = first_key
        super().__init__(
            actor,
            heuristic,
            action_key=action_key,
            source_key=source_key,
            is_init_key=is_init_key,
            generator=generator,
            state_keys=[switches_key, first_key],
        )
        if step_count_key not in self.in_keys:
            self.in_keys = [*self.in_keys, step_count_key]

    # the switch horizon travels with the state dict: a resumed run keeps the horizon it trained
    # with (``relay.switch_horizon=auto`` measures it once, at the run's start)
    def get_extra_state(self):
        return {**super().get_extra_state(), "switch_horizon": self.switch_horizon}

    def set_extra_state(self, state) -> None:
        super().set_extra_state(state)
        if state and "switch_horizon" in state:
            h = None if state["switch_horizon"] is None else int(state["switch_horizon"])
            if h != self.switch_horizon:
                log.info("RelayPolicy: switch_horizon %s from the state dict (was %s)", h, self.switch_horizon)
            self.switch_horizon = h

    def _state_specs(self) -> Composite:
        n = max(self.num_segments - 1, 1)
        return Composite({
            self.switches_key: Unbounded(shape=(n,), dtype=torch.int64),
            self.first_key: Unbounded(shape=(1,), dtype=torch.int64),
        })

    def _source(self, tensordict: TensorDictBase, batch_shape: torch.Size) -> torch.Tensor:
        device = tensordict.device
        is_init = self._is_init(tensordict)
        switches = tensordict.get(self.switches_key, None)
        first = tensordict.get(self.first_key, None)
        if switches is None or first is None:
            if not bool(is_init.all()):
                raise KeyError(
                    f"RelayPolicy state {self.switches_key!r}/{self.first_key!r} is missing mid-episode: "
                    "append relay.make_tensordict_primer() to the env, or build the collector with "
                    "auto_register_policy_transforms=True."
                )
            switches = torch.zeros(*batch_shape, max(self.num_segments - 1, 1), dtype=torch.int64)
            first = torch.zeros(*batch_shape, 1, dtype=torch.int64)
        # eager: draw only on steps where some episode starts; compiled: always (no graph break)
        if torch.compiler.is_compiling() or bool(is_init.any()):
            numel = batch_shape.numel()
            horizon = self.max_episode_steps if self.switch_horizon is None or self.num_segments == 1 else self.switch_horizon
            new_sw = draw_switch_points(numel, self.num_segments, horizon, self.generator)
            new_first = torch.randint(0, 2, (numel, 1), generator=self.generator, dtype=torch.int64)
            new_sw = new_sw.reshape(*batch_shape, -1).to(switches.device)
            new_first = new_first.reshape(*batch_shape, 1).to(first.device)
            switches = torch.where(is_init.to(switches.device), new_sw, switches)
            first = torch.where(is_init.to(first.device), new_first, first)
            tensordict.set(self.switches_key, switches)
            tensordict.set(self.first_key, first)
        step = tensordict.get(self.step_count_key, None)
        if step is None:
            raise KeyError(
                f"RelayPolicy reads the step within the episode from {self.step_count_key!r}: "
                "append torchrl.envs.StepCounter() to the env (torchrl_sherpa.envs.make_env does)."
            )
        step = step.reshape(*batch_shape, 1).to(switches.device)
        passed = (switches <= step).sum(-1, keepdim=True)
        source = (first + passed) % 2
        return source.to(device) if device is not None else source
