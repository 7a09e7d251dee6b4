"""The base of the relay policies: run the learned actor and the heuristic, keep one action per row.

:class:`MixingPolicy` holds what SHERPA's segmented relay (:class:`~torchrl_sherpa.relay.RelayPolicy`)
and the step-wise injection of HERPA and RLingua
(:class:`~torchrl_sherpa.injection.StepwiseInjectionPolicy`) share; a subclass only says who acts.

Every mixing policy writes ``"relay_source"`` (int64, :data:`ACTOR` ``0``, :data:`HEURISTIC`
``1``, shape ``[*B, 1]``) on every step, so that a
:class:`~torchrl_sherpa.replay.SourceSplitReplayBuffer` can route each transition to D_RL or D_H
(eq. 2-3). Under deterministic exploration (evaluation) only the actor acts.

**Randomness, pickling and workers.** With a ``generator`` the draws come from it (and its state
travels with the module's state dict, for checkpoints). With ``generator=None`` they come from the
process's global RNG, which TorchRL's multi-process collectors seed per worker
(``torch.manual_seed(seed_i)`` on ``set_seed``). The policies pickle (spawn, ``copy.deepcopy``);
unpickled in *another* process (a collector worker) one drops its generator and draws from
that worker's seeded global RNG, so workers draw independent, reproducible segments instead of
replaying one schedule. The per-step draw compiles with ``torch.compile(fullgraph=True)``.

**Output spec.** Each declares ``spec``, a :class:`~torchrl.data.Composite` of every out key:
``"relay_source"`` (``Categorical(2)``), the policy's per-env state, and the actor's and the
heuristic's own specs. When all of them are known (the actors of
:mod:`torchrl_sherpa.training.factories` and the built-in heuristics declare theirs) a TorchRL
collector preallocates its buffers from the spec and does not call the policy once at
construction to find its outputs; an entry left ``None`` (a user actor without a full spec)
makes the collector fall back to that one call, as for any TorchRL policy.
"""

from __future__ import annotations

import os

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Categorical, Composite
from torchrl.envs.transforms import Compose, TensorDictPrimer
from torchrl.envs.utils import ExplorationType, exploration_type

__all__ = ["ACTOR", "HEURISTIC", "HeuristicOutputError", "MixingPolicy"]

#: Value of ``"relay_source"`` for a step taken by the learned actor.
ACTOR = 0
#: Value of ``"relay_source"`` for a step taken by the heuristic.
HEURISTIC = 1

_DETERMINISTIC = (ExplorationType.DETERMINISTIC, ExplorationType.MODE, ExplorationType.MEAN)


class HeuristicOutputError(RuntimeError):
    """Raised when a heuristic's output cannot be used as an action."""


class MixingPolicy(TensorDictModuleBase):
    """Runs an actor and a heuristic and keeps, per row, the action of the chosen source.

    The base of :class:`~torchrl_sherpa.relay.RelayPolicy` and
    :class:`~torchrl_sherpa.injection.StepwiseInjectionPolicy`: a subclass says who acts by
    implementing ``_source(tensordict, batch_shape)``, an int64 ``[*B, 1]`` tensor of
    :data:`ACTOR` / :data:`HEURISTIC`; this class runs both policies, keeps the chosen action,
    writes ``"relay_source"``, counts non-finite heuristic actions (:meth:`check_finite`),
    carries the generator through state dicts and pickling, and declares the output ``spec``.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> class HeuristicOnly(MixingPolicy):
        ...     def _source(self, tensordict, batch_shape):
        ...         self._is_init(tensordict)
        ...         return torch.full((*batch_shape, 1), HEURISTIC, dtype=torch.int64)
        >>> h = make_heuristic("FetchReach-v4")
        >>> td = make_env("FetchReach-v4", num_envs=2, seed=0).rollout(5, HeuristicOnly(h, h))
        >>> td["relay_source"].unique().tolist()
        [1]
    """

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
        raise NotImplementedError(f"{type(self).__name__} must implement _source(tensordict, batch_shape): "
                                  "an int64 [*B, 1] tensor of ACTOR / HEURISTIC")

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
