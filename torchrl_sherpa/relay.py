"""Relay policies: who acts at each step, the learned actor or the heuristic.

* :class:`RelayPolicy` is SHERPA's segmented relay (paper eq. 4): each episode is cut into
  contiguous segments at random switch points and control alternates between the two policies.
* :class:`StepwiseInjectionPolicy` is the step-wise injection of HERPA and RLingua: at each step
  the heuristic acts with probability ``p`` (which may follow a schedule).

Both write ``"relay_source"`` (int64, ``0`` actor, ``1`` heuristic, shape ``[*B, 1]``) on every
step, so that a :class:`~torchrl_sherpa.replay.SourceSplitReplayBuffer` can route each transition
to D_RL or D_H (eq. 2-3). Under deterministic exploration (evaluation) only the actor acts.

**Randomness, pickling and workers.** With a ``generator`` the draws come from it (and its state
travels with the module's state dict, for checkpoints). With ``generator=None`` they come from the
process's global RNG, which TorchRL's multi-process collectors seed per worker
(``torch.manual_seed(seed_i)`` on ``set_seed``). Both policies pickle (spawn, ``copy.deepcopy``);
unpickled in *another* process (a collector worker) a relay drops its generator and draws from
that worker's seeded global RNG, so workers draw independent, reproducible segments instead of
replaying one schedule. The per-step draw compiles with ``torch.compile(fullgraph=True)``.

**Output spec.** Both declare ``spec``, a :class:`~torchrl.data.Composite` of every out key:
``"relay_source"`` (``Categorical(2)``), the relay's per-env state, and the actor's and the
heuristic's own specs. When all of them are known (the actors of
:mod:`torchrl_sherpa.training.factories` and the built-in heuristics declare theirs) a TorchRL
collector preallocates its buffers from the spec and does not call the policy once at
construction to find its outputs; an entry left ``None`` (a user actor without a full spec)
makes the collector fall back to that one call, as for any TorchRL policy.
"""

from __future__ import annotations

import logging
import os
from dataclasses import asdict, dataclass
from typing import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs.transforms import Compose, TensorDictPrimer
from torchrl.envs.utils import ExplorationType, exploration_type

__all__ = [
    "LinearDecay",
    "ACTOR",
    "HEURISTIC",
    "RelayPolicy",
    "StepwiseInjectionPolicy",
    "draw_switch_points",
    "HeuristicOutputError",
]

log = logging.getLogger(__name__)

#: Value of ``"relay_source"`` for a step taken by the learned actor.
ACTOR = 0
#: Value of ``"relay_source"`` for a step taken by the heuristic.
HEURISTIC = 1

_DETERMINISTIC = (ExplorationType.DETERMINISTIC, ExplorationType.MODE, ExplorationType.MEAN)


class HeuristicOutputError(RuntimeError):
    """Raised when a heuristic's output cannot be used as an action."""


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


class _MixingPolicy(TensorDictModuleBase):
    """Runs an actor and a heuristic and keeps, per row, the action of the chosen source."""

    _owns_tensordict_primers = True

    def __init__(
        self,
        actor: TensorDictModuleBase,
        heuristic: TensorDictModuleBase,
        *,
        action_key="action",
        source_key="relay_source",
        is_init_key="is_init",
        generator: torch.Generator | None = None,
        state_keys: list = (),
    ) -> None:
        super().__init__()
        self.actor = actor
        self.heuristic = heuristic
        self.action_key = action_key
        self.source_key = source_key
        self.is_init_key = is_init_key
        self.generator = generator
        self._owner_pid = os.getpid()
        self._state_keys = list(state_keys)
        in_keys = []
        for k in [*actor.in_keys, *heuristic.in_keys, is_init_key, *self._state_keys]:
            if k not in in_keys and k not in actor.out_keys:
                in_keys.append(k)
        out_keys = []
        for k in [*actor.out_keys, *heuristic.out_keys, source_key, *self._state_keys]:
            if k not in out_keys:
                out_keys.append(k)
        self.in_keys = in_keys
        self.out_keys = out_keys
        # steps on which the heuristic acted with a non-finite action: counted on the device,
        # without a host sync per step; :meth:`check_finite` reads it (at a batch boundary). On
        # the actor's device, so that a collector on that device runs this module, not a copy
        device = next((p.device for p in actor.parameters()), torch.device("cpu"))
        self.register_buffer("nonfinite_steps", torch.zeros((), dtype=torch.int64, device=device), persistent=False)

    def check_finite(self) -> None:
        """Raises :class:`HeuristicOutputError` naming the heuristic if it acted with a NaN/inf
        action on any step since the last check (one host sync; the count is then reset)."""
        n = int(self.nonfinite_steps)
        if n:
            self.nonfinite_steps.zero_()
            raise HeuristicOutputError(
                f"The heuristic {type(self.heuristic).__name__} acted with non-finite actions (NaN or inf) on "
                f"{n} step(s): fix its rule (validate_heuristic saw finite actions on its sample states, "
                "so the bad states came later)."
            )

    def seed(self, seed: int) -> None:
        """Seeds the generator that draws sources (and switch points); makes one if there is none."""
        if self.generator is None:
            self.generator = torch.Generator()
        self.generator.manual_seed(int(seed))

    # generator state travels with the module's state dict (checkpoints)
    def get_extra_state(self):
        return {} if self.generator is None else {"generator": self.generator.get_state()}

    def set_extra_state(self, state) -> None:
        if state and "generator" in state:
            if self.generator is None:
                self.generator = torch.Generator()
            self.generator.set_state(state["generator"])

    def __getstate__(self):
        # a torch.Generator cannot cross into a spawned process (TorchRL's worker start fails on
        # it); its state goes as bytes, and only a copy in this same process takes it back
        state = self.__dict__.copy()
        gen = state.pop("generator", None)
        state["_generator_bytes"] = None if gen is None else (str(gen.device), gen.get_state().numpy().tobytes())
        return state

    def __setstate__(self, state) -> None:
        state = dict(state)
        saved = state.pop("_generator_bytes", None)
        super().__setstate__(state)
        self.generator = None
        if saved is not None and state.get("_owner_pid") == os.getpid():
            self.generator = torch.Generator(device=saved[0])
            self.generator.set_state(torch.frombuffer(bytearray(saved[1]), dtype=torch.uint8))
        self._owner_pid = os.getpid()

    def _state_specs(self) -> Composite:
        """Specs of the per-env state entries (none for step-wise injection)."""
        return Composite()

    def _state_primer(self) -> TensorDictPrimer | None:
        specs = self._state_specs()
        return TensorDictPrimer(specs, expand_specs=True) if len(specs.keys()) else None

    @property
    def spec(self) -> Composite:
        """The spec of every out key (unbatched): the actor's and the heuristic's where they
        declare one (``None`` where they do not), ``relay_source`` and the relay's state."""
        spec = Composite({k: None for k in self.out_keys})
        for module in (self.heuristic, self.actor):  # the actor's entries win (the action)
            mspec = getattr(module, "spec", None)
            if isinstance(mspec, Composite):
                for key in module.out_keys:
                    if key in mspec.keys(True, True) and mspec[key] is not None:
                        spec[key] = mspec[key].clone()
        spec[self.source_key] = Categorical(2, shape=(1,), dtype=torch.int64)
        for key, s in self._state_specs().items(True, True):
            spec[key] = s.clone()
        return spec

    def make_tensordict_primer(self):
        """The primer(s) an env needs so this policy's per-env state survives steps and resets.

        Compose it onto the env (``env.append_transform(policy.make_tensordict_primer())``) or
        let a collector do it with ``auto_register_policy_transforms=True``.
        """
        primers = [p for p in (self._state_primer(),) if p is not None]
        h_primer = getattr(self.heuristic, "make_tensordict_primer", None)
        if h_primer is not None:
            hp = h_primer()
            if hp is not None:
                primers.append(hp)
        if not primers:
            return None
        return primers[0] if len(primers) == 1 else Compose(*primers)

    def _source(self, tensordict: TensorDictBase, batch_shape: torch.Size) -> torch.Tensor:
        raise NotImplementedError  # implemented by subclasses

    def _is_init(self, tensordict: TensorDictBase) -> torch.Tensor:
        is_init = tensordict.get(self.is_init_key, None)
        if is_init is None:
            raise KeyError(
                f"{type(self).__name__} needs the {self.is_init_key!r} entry to know when an "
                "episode starts: append torchrl.envs.InitTracker() to the env "
                "(torchrl_sherpa.envs.make_env does)."
            )
        return is_init.reshape(*tensordict.batch_size, 1).bool()

    def _heuristic_action(self, tensordict: TensorDictBase, expected: torch.Size) -> torch.Tensor:
        htd = tensordict.select(*self.heuristic.in_keys, strict=False).copy()
        try:
            htd = self.heuristic(htd)
        except Exception as err:  # re-raised with context: which module failed and where
            raise HeuristicOutputError(
                f"The heuristic {type(self.heuristic).__name__} raised {type(err).__name__}: {err}"
            ) from err
        action = htd.get(self.action_key, None)
        if action is None:
            raise HeuristicOutputError(
                f"The heuristic {type(self.heuristic).__name__} wrote no {self.action_key!r} entry."
            )
        if action.shape != expected:
            raise HeuristicOutputError(
                f"The heuristic {type(self.heuristic).__name__} returned an action of shape "
                f"{tuple(action.shape)}, expected {tuple(expected)} (batch {tuple(tensordict.batch_size)})."
            )
        extra = htd.exclude(self.action_key, *self.heuristic.in_keys)
        if not extra.is_empty():
            tensordict.update(extra)
        return action

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch_shape = tensordict.batch_size
        if exploration_type() in _DETERMINISTIC:
            tensordict = self.actor(tensordict)
            source = torch.full(
                (*batch_shape, 1), ACTOR, dtype=torch.int64, device=tensordict.device
            )
            tensordict.set(self.source_key, source)
            return tensordict
        source = self._source(tensordict, batch_shape)
        use_h = (source == HEURISTIC).to(tensordict.device) if tensordict.device else source == HEURISTIC
        tensordict = self.actor(tensordict)
        actor_action = tensordict.get(self.action_key)
        # the heuristic runs on every step (it is cheap), so its extra outputs (phase, state)
        # are present on every row and every step, as a collector's preallocated buffer needs
        h_action = self._heuristic_action(tensordict, actor_action.shape)
        acted_bad = use_h.reshape(batch_shape) & ~torch.isfinite(h_action).reshape(*batch_shape, -1).all(-1)
        self.nonfinite_steps += acted_bad.sum().to(self.nonfinite_steps.device)
        action = torch.where(use_h, h_action.to(actor_action), actor_action)
        tensordict.set(self.action_key, action)
        tensordict.set(self.source_key, source)
        return tensordict


class RelayPolicy(_MixingPolicy):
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
        if isinstance(num_segments, bool) or not isinstance(num_segments, int) or num_segments < 1:
            raise ValueError(f"num_segments must be an integer >= 1, got {num_segments!r}.")
        if max_episode_steps < 2 and num_segments > 1:
            raise ValueError("An episode needs at least 2 steps to be split into segments.")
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


class StepwiseInjectionPolicy(_MixingPolicy):
    """Step-wise heuristic injection (HERPA, RLingua): the heuristic acts with probability ``p``.

    Each step and each env independently draws a Bernoulli(``p``); ``p`` is a float or a
    callable of the number of frames seen so far (see :meth:`step`), for RLingua's decaying
    schedule. Under deterministic exploration only the actor acts.

    Args:
        actor: the learned policy.
        heuristic: the rule-based policy.
        prob: injection probability, a float in [0, 1] or ``Callable[[int], float]`` of frames.

    Keyword Args:
        generator: a :class:`torch.Generator` for the draws (``None``: the global RNG).

    Examples:
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> from torchrl_sherpa.envs import make_env
        >>> h = make_heuristic("FetchReach-v4")
        >>> pol = StepwiseInjectionPolicy(h, h, prob=0.5)
        >>> td = make_env("FetchReach-v4", num_envs=2, seed=0).rollout(10, pol)
        >>> set(td["relay_source"].unique().tolist()) <= {0, 1}
        True
    """

    def __init__(
        self,
        actor: TensorDictModuleBase,
        heuristic: TensorDictModuleBase,
        prob: float | Callable[[int], float] = 0.5,
        *,
        generator: torch.Generator | None = None,
        action_key="action",
        source_key="relay_source",
        is_init_key="is_init",
    ) -> None:
        if not callable(prob) and not (0.0 <= float(prob) <= 1.0):
            raise ValueError(f"prob must be within [0, 1], got {prob!r}.")
        self.prob = prob
        self.frames = 0
        super().__init__(
            actor,
            heuristic,
            action_key=action_key,
            source_key=source_key,
            is_init_key=is_init_key,
            generator=generator,
        )

    def current_prob(self) -> float:
        """The injection probability at the current frame count."""
        p = self.prob(self.frames) if callable(self.prob) else self.prob
        return float(min(max(p, 0.0), 1.0))

    def step(self, frames: int) -> None:
        """Advances the schedule by ``frames`` collected frames (call once per collected batch)."""
        self.frames += int(frames)

    # the schedule travels with the state dict too: a run extended past its budget
    # (``collector.total_frames``, from which RLingua's decay length is built) keeps the
    # schedule it trained with instead of starting a new decay
    def get_extra_state(self):
        prob = self.prob if not callable(self.prob) else asdict(self.prob) if isinstance(self.prob, LinearDecay) else None
        return {**super().get_extra_state(), "frames": self.frames, "prob": prob}

    def set_extra_state(self, state) -> None:
        super().set_extra_state(state)
        if state and "frames" in state:
            self.frames = int(state["frames"])
        saved = (state or {}).get("prob")
        if saved is None:  # an older checkpoint, or a schedule of the user's own (not saved)
            return
        prob = LinearDecay(**saved) if isinstance(saved, dict) else float(saved)
        if prob != self.prob:
            log.info("StepwiseInjectionPolicy: injection schedule %s from the state dict (was %s)", prob, self.prob)
        self.prob = prob

    def _source(self, tensordict: TensorDictBase, batch_shape: torch.Size) -> torch.Tensor:
        self._is_init(tensordict)  # same contract as the relay: an InitTracker'd env
        u = torch.rand((*batch_shape, 1), generator=self.generator)
        source = (u < self.current_prob()).to(torch.int64)
        device = tensordict.device
        return source.to(device) if device is not None else source


@dataclass
class LinearDecay:
    """``p(frames)``: linear from ``start`` to ``end`` over ``decay_frames`` frames, then ``end``.

    RLingua's injection schedule: the heuristic's share of the rollouts decays as the actor
    improves.

    Examples:
        >>> p = LinearDecay(1.0, 0.0, 100)
        >>> p(0), p(50), p(100), p(1000)
        (1.0, 0.5, 0.0, 0.0)
    """

    start: float
    end: float
    decay_frames: int

    def __call__(self, frames: int) -> float:
        if self.decay_frames <= 0:
            return float(self.end)
        t = min(max(frames / self.decay_frames, 0.0), 1.0)
        return float(self.start + (self.end - self.start) * t)
