"""Loss modules around TorchRL's: RLingua's imitation-regularised actor loss (optionally Q-filtered)."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import LossModule

from torchrl_sherpa.relay import HEURISTIC

__all__ = ["ImitationRegularizedLoss", "WrappingLoss"]


class WrappingLoss(LossModule):
    """A loss around a TorchRL loss held as the submodule named ``wrapped`` (a class attribute):
    attributes it lacks are the wrapped loss's (the optimiser and the target updater read its
    parameters), and a wrapped SAC/REDQ loss's lazily created target-entropy buffer is made
    before ``state_dict``/``load_state_dict``, as TorchRL's losses do for themselves (otherwise a
    trained loss's checkpoint holds a key that a freshly built wrapper lacks).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_qvalue, make_sac_actor, make_sac_loss
        >>> env = make_env("FetchReach-v4")
        >>> class Wrapped(WrappingLoss):
        ...     def __init__(self, loss):
        ...         super().__init__()
        ...         self.loss = loss
        >>> w = Wrapped(make_sac_loss(make_sac_actor(env, (32,)), make_qvalue(env, (32,))))
        >>> "loss._target_entropy" in w.state_dict(), w.target_entropy is w.loss.target_entropy
        (True, True)
    """

    wrapped = "loss"

    def __getattr__(self, name: str):
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(super().__getattr__(type(self).wrapped), name)

    def _materialise(self) -> None:
        inner = getattr(self, type(self).wrapped)
        if isinstance(getattr(type(inner), "target_entropy", None), property):
            inner.target_entropy

    def state_dict(self, *args, **kwargs):
        self._materialise()
        return super().state_dict(*args, **kwargs)

    def load_state_dict(self, state_dict, *args, **kwargs):
        self._materialise()
        return super().load_state_dict(state_dict, *args, **kwargs)


class ImitationRegularizedLoss(WrappingLoss):
    """Adds RLingua's imitation term to an actor-critic loss (SAC or TD3), without touching it.

    ``loss_imitation = weight · mean_{i ∈ H} ‖μ_θ(s_i) − a_i‖²`` over the rows ``H`` of the
    batch whose action came from the heuristic (``relay_source == HEURISTIC``) and whose goal
    was not replaced by HER (``"her_relabelled"`` false, when present: the heuristic chose
    ``a_i`` for the stored goal, not for a hindsight one). ``μ_θ`` is the actor's deterministic
    action (the tanh-Gaussian's mode for SAC, the deterministic actor for TD3); the squared
    error is summed over action dimensions. With no such row in the batch the term is zero
    and contributes no gradient. All other outputs are the wrapped loss's, unchanged.

    The weight is fixed (``rlingua.imitation_weight``): RLingua regularises TD3's actor loss
    towards the controller (Chen et al., RA-L 2024); its paper's coefficient is not public, so
    ours is a documented default, not theirs.

    With ``q_filter=True`` a heuristic row imitates only where the critics value its action at
    least as high as the actor's own, ``min_k Q_k(s, a_i) >= min_k Q_k(s, μ_θ(s))`` (the current
    critics, no gradient): the Q-filter of Nair et al. (ICRA 2018), so the actor is pulled to
    the heuristic where that looks better and left free where it already does better (the
    ``bc.*`` option of SHERPA, beyond the paper). ``imitation_fraction`` is then the share of
    the batch that passed the filter.

    Args:
        loss: the wrapped :class:`~torchrl.objectives.LossModule` (its ``actor_network`` is
            the module whose parameters the optimiser updates).
        actor: the actor module (same parameters as ``loss.actor_network``).
        weight: the imitation coefficient.
        q_filter: imitate only rows whose action the critics value at least as the actor's.
        decay_frames: frames over which the weight decays linearly to zero (0: constant).

    Keyword Args:
        source_key, relabelled_key, action_key: tensordict keys.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_qvalue, make_sac_actor, make_sac_loss
        >>> env = make_env("FetchReach-v4")
        >>> actor, q = make_sac_actor(env, (32,)), make_qvalue(env, (32,))
        >>> loss = ImitationRegularizedLoss(make_sac_loss(actor, q), actor, weight=1.0)
        >>> td = env.rollout(8)
        >>> td["relay_source"] = torch.ones(8, 1, dtype=torch.int64)
        >>> out = loss(td)
        >>> sorted(k for k in out.keys() if k.startswith("loss"))
        ['loss_actor', 'loss_alpha', 'loss_imitation', 'loss_qvalue']
    """

    def __init__(
        self,
        loss: LossModule,
        actor: TensorDictModuleBase,
        weight: float = 1.0,
        q_filter: bool = False,
        decay_frames: int = 0,
        *,
        source_key="relay_source",
        relabelled_key="her_relabelled",
        action_key="action",
    ) -> None:
        super().__init__()
        if not float(weight) >= 0.0:
            raise ValueError(f"imitation weight must be >= 0, got {weight!r}.")
        if int(decay_frames) < 0:
            raise ValueError(f"imitation decay_frames must be >= 0 (0: no decay), got {decay_frames!r}.")
        self.loss = loss
        # the actor is already a submodule of ``loss``; keep a plain reference, not a second copy
        self.__dict__["_actor"] = actor
        self.weight = float(weight)
        self.q_filter = bool(q_filter)
        self.decay_frames = int(decay_frames)
        self.register_buffer("_decay", torch.ones(()), persistent=False)
        self.source_key = source_key
        self.relabelled_key = relabelled_key
        self.action_key = action_key

    def set_frames(self, frames: int) -> None:
        """The weight's factor after ``frames`` collected frames (1 without decay)."""
        if self.decay_frames > 0:
            self._decay.fill_(max(0.0, 1.0 - float(frames) / self.decay_frames))

    @property
    def current_weight(self) -> torch.Tensor:
        """``weight`` times the decay factor (a 0-d tensor)."""
        return self.weight * self._decay

    def imitation_mask(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Rows that imitate: heuristic actions with their own goal. Bool ``[B]``."""
        source = tensordict.get(self.source_key, None)
        if source is None:
            raise KeyError(
                f"The batch has no {self.source_key!r}: RLingua needs each transition's source "
                "(collect with a StepwiseInjectionPolicy)."
            )
        mask = (source.reshape(source.shape[0], -1)[:, 0] == HEURISTIC)
        relabelled = tensordict.get(self.relabelled_key, None)
        if relabelled is not None:
            mask = mask & ~relabelled.reshape(relabelled.shape[0], -1)[:, 0].bool()
        return mask

    @torch.no_grad()
    def _min_q(self, tensordict: TensorDictBase, action: torch.Tensor) -> torch.Tensor:
        """``min_k Q_k(s, action)`` over the loss's current critics, ``[B]``."""
        loss = self.loss
        net, params = loss.qvalue_network, loss.qvalue_network_params
        td = tensordict.select(*net.in_keys, strict=False).copy()
        td.set(self.action_key, action)
        values = []
        for k in range(params.batch_size[0]):
            with params[k].to_module(net):
                values.append(net(td.copy()).get(loss.tensor_keys.state_action_value).reshape(-1))
        return torch.stack(values).min(0).values

    def imitation_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """The weighted term and the fraction of rows it used."""
        mask = self.imitation_mask(tensordict)
        if not bool(mask.any()):
            return torch.zeros((), device=mask.device), mask.float().mean()
        rows = tensordict[mask]
        target = rows.get(self.action_key).detach()
        td = rows.select(*self._actor.in_keys, strict=False)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            mu = self._actor(td).get(self.action_key)
        err = (mu - target).pow(2).sum(-1)
        if self.q_filter:  # imitate where the heuristic's action looks at least as good as the actor's
            keep = (self._min_q(rows, target) >= self._min_q(rows, mu.detach())).to(err.dtype)
            frac = keep.sum() / mask.numel()
            return self.current_weight * (err * keep).sum() / mask.sum(), frac
        return self.current_weight * err.mean(), mask.float().mean()

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self.loss(tensordict)
        term, frac = self.imitation_loss(tensordict)
        out = out.clone(False) if isinstance(out, TensorDict) else out
        out.set("loss_imitation", term)
        out.set("imitation_fraction", frac.detach())
        out.set("imitation_weight", self.current_weight.detach().clone())
        return out
