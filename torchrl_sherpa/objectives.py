"""Loss modules around TorchRL's: RLingua's imitation-regularised actor loss (optionally Q-filtered),
and SAC's loss computed on plain tensors (``compile.fused``)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP
from torchrl.modules.distributions.utils import rsample_and_log_prob
from torchrl.objectives import LossModule, SACLoss
from torchrl.objectives.utils import distance_loss

from torchrl_sherpa.normalization import NormalizedQNet, RunningNorm
from torchrl_sherpa.relay import HEURISTIC

__all__ = ["FusedSACLoss", "ImitationRegularizedLoss", "WrappingLoss", "stacked_forward"]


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


_ACTIVATION_TYPES = (nn.ReLU, nn.Tanh, nn.ELU, nn.SiLU, nn.Identity)
#: every module type :func:`stacked_forward` has a form for (TorchRL's MLP is an nn.Sequential)
_STACKED_TYPES = (nn.Sequential, nn.Linear, nn.LayerNorm, RunningNorm, NormalizedQNet) + _ACTIVATION_TYPES


def stacked_forward(module: nn.Module, params: TensorDictBase, *inputs: torch.Tensor) -> torch.Tensor:
    """``module`` evaluated at K stacked parameter sets at once: ``params`` holds ``module``'s
    parameters and buffers with a leading dimension K (as a TorchRL loss stacks its critics),
    each input is ``[B, d]`` (the same for every member) or ``[K, B, d]``, and the result is
    ``[K, B, out]``. A ``Linear`` is one batched matmul (``baddbmm``) for all K members, so an
    ensemble costs one op a layer, not K. It knows the layers the project's critics are made of
    (``Linear``, ``LayerNorm``, the activations, :class:`~torchrl_sherpa.normalization.RunningNorm`,
    :class:`~torchrl_sherpa.normalization.NormalizedQNet`, TorchRL's ``MLP``, ``nn.Sequential``) and
    raises ``TypeError`` naming any other.

    Examples:
        >>> from tensordict import TensorDict
        >>> net = nn.Sequential(nn.Linear(3, 4), nn.ReLU(), nn.Linear(4, 1))
        >>> params = TensorDict.from_module(net).expand(2).clone()
        >>> x = torch.randn(5, 3)
        >>> torch.allclose(stacked_forward(net, params, x)[1], net(x), atol=1e-6)
        True
    """
    if isinstance(module, TensorDictModuleBase) and hasattr(module, "module"):
        return stacked_forward(module.module, params.get("module"), *inputs)
    if isinstance(module, NormalizedQNet):
        obs, action = inputs
        x = stacked_forward(module.norm, params.get("norm"), obs)
        return stacked_forward(module.mlp, params.get("mlp"), torch.cat([x, action.expand(*x.shape[:-1], action.shape[-1])], -1))
    if len(inputs) > 1:
        if not isinstance(module, MLP):
            raise TypeError(f"stacked_forward: {type(module).__name__} takes one input, got {len(inputs)}.")
        k = max((t.shape[0] for t in inputs if t.dim() == 3), default=None)
        shape = (k, inputs[0].shape[-2]) if k is not None else inputs[0].shape[:-1]
        inputs = (torch.cat([t.expand(*shape, t.shape[-1]) for t in inputs], -1),)
    (x,) = inputs
    if isinstance(module, nn.Sequential):  # TorchRL's MLP is one
        for name, child in module.named_children():
            x = stacked_forward(child, params.get(name), x) if name in params.keys() else stacked_forward(child, None, x)
        return x
    if isinstance(module, nn.Linear):
        weight, bias = params.get("weight"), params.get("bias", None)
        if x.dim() == 2:
            x = x.expand(weight.shape[0], *x.shape)
        if bias is None:
            return torch.bmm(x, weight.transpose(-1, -2))
        return torch.baddbmm(bias.unsqueeze(-2), x, weight.transpose(-1, -2))
    if isinstance(module, nn.LayerNorm):
        y = F.layer_norm(x, module.normalized_shape, None, None, module.eps)
        if params is not None and "weight" in params.keys():
            y = y * params.get("weight").unsqueeze(-2)
        if params is not None and "bias" in params.keys():
            y = y + params.get("bias").unsqueeze(-2)
        return y
    if isinstance(module, RunningNorm):
        mean, var = params.get("mean").unsqueeze(-2), params.get("var").unsqueeze(-2)
        return ((x - mean) / torch.sqrt(var + module.eps)).clamp(-module.clip, module.clip)
    if isinstance(module, _ACTIVATION_TYPES) and params is None:
        return module(x)
    raise TypeError(f"stacked_forward: no stacked form for {type(module).__name__} (known: Linear, LayerNorm, "
                    "ReLU/Tanh/ELU/SiLU, RunningNorm, NormalizedQNet, MLP, nn.Sequential).")


class FusedSACLoss(SACLoss):
    """TorchRL's :class:`~torchrl.objectives.SACLoss` (v2: critics, learned α, no value
    network) with its forward computed on plain tensors (``compile.fused``, ``auto`` by default).

    Same parameters, state dict, value estimator and outputs as ``SACLoss``, and the same
    arithmetic in the same order (the next action is drawn before the actor's, as there): what
    it leaves out is the per-update TensorDict plumbing around it. The critic ensemble runs as
    one batched matmul per layer over all its members (:func:`stacked_forward`) instead of a
    ``vmap`` over TensorDict modules; the actor's network runs on the observation tensor
    (inside ``actor_network_params.to_module``, as ``SACLoss`` does). The TD target still goes through
    ``value_estimator.value_estimate``, so the TD(0), n-step (``steps_to_next_obs``) and
    Monte-Carlo-bound estimators (:func:`~torchrl_sherpa.returns.add_mc_bound`) apply as they do
    to ``SACLoss``. ``tests/test_compile.py`` checks that it gives ``SACLoss``'s losses and
    gradients on a fixed batch, with every critic option. It refuses, at construction, what it
    has no form for: SAC v1 (a value network), ``skip_done_states``, an actor other than a
    tanh-Gaussian ``ProbabilisticActor`` over one input, and critic layers
    :func:`stacked_forward` does not know.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_qvalue, make_sac_actor, make_sac_loss
        >>> env = make_env("FetchReach-v4")
        >>> loss = make_sac_loss(make_sac_actor(env, (32,)), make_qvalue(env, (32,)), fused=True)
        >>> out = loss(env.rollout(8))
        >>> sorted(k for k in out.keys() if k.startswith("loss"))
        ['loss_actor', 'loss_alpha', 'loss_qvalue']
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if self.reduction not in ("mean", "sum"):
            raise ValueError(f"FusedSACLoss reduces its losses (mean or sum), got reduction={self.reduction!r}.")
        if self._version != 2 or self.skip_done_states:
            raise ValueError("FusedSACLoss computes SAC v2 without skip_done_states: "
                             f"got a value network={self._version == 1}, skip_done_states={self.skip_done_states}.")
        seq = self.actor_network
        first, prob = seq.module[0], seq.module[-1]
        if len(seq.module) != 2 or len(first.in_keys) != 1 or list(prob.dist_keys) != ["loc", "scale"]:
            raise ValueError("FusedSACLoss needs a ProbabilisticActor of one module over one input key that writes "
                             f"loc and scale (got in_keys={list(first.in_keys)}, dist_keys={list(prob.dist_keys)}).")
        self._obs_key = first.in_keys[0]
        q_keys = list(self.qvalue_network.in_keys)
        if q_keys[-1] != self.tensor_keys.action:
            raise KeyError(f"FusedSACLoss: the critic's last in_key must be the action {self.tensor_keys.action!r}, "
                           f"got {q_keys}.")
        self._state_keys = q_keys[:-1]
        for m in self.qvalue_network.module.modules():  # every critic layer must have a stacked form
            if not isinstance(m, _STACKED_TYPES):
                raise TypeError(f"FusedSACLoss: no stacked form for the critic's {type(m).__name__} "
                                "(use compile.fused=false).")

    def _policy(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action and its log-probability, ``[B, A]`` and ``[B]``."""
        seq = self.actor_network
        prob = seq.module[-1]
        with self.actor_network_params.to_module(seq, preserve_module_state=False):
            loc, scale = seq.module[0].module(obs)
        dist = prob.distribution_class(loc=loc, scale=scale, **prob.distribution_kwargs)
        return rsample_and_log_prob(dist)

    def _critics(self, params: TensorDictBase, *inputs: torch.Tensor) -> torch.Tensor:
        return stacked_forward(self.qvalue_network, params, *inputs).squeeze(-1)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        weights = self._maybe_get_priority_weight(tensordict)
        alpha = self._alpha
        nxt = tensordict.get("next")
        with torch.no_grad():
            next_action, next_log_prob = self._policy(nxt.get(self._obs_key))
            q_next = self._critics(self.target_qvalue_network_params, *[nxt.get(k) for k in self._state_keys], next_action)
            next_value = (q_next - alpha * next_log_prob).min(0)[0].unsqueeze(-1)
            td = tensordict.clone(False)
            td.set(("next", self.value_estimator.tensor_keys.value), next_value)
            target = self.value_estimator.value_estimate(td).squeeze(-1)
        states = [tensordict.get(k) for k in self._state_keys]
        pred = self._critics(self.qvalue_network_params, *states, tensordict.get(keys.action))
        loss_q = distance_loss(pred, target.expand_as(pred), loss_function=self.loss_function).sum(0)
        action, log_prob = self._policy(tensordict.get(self._obs_key))
        min_q = self._critics(self._cached_detached_qvalue_params, *states, action).min(0)[0]
        loss_actor = alpha * log_prob - min_q
        loss_alpha = self._alpha_loss(log_prob.detach())
        tensordict.set(keys.priority, (pred - target).abs().detach().max(0)[0])
        return TensorDict({
            "loss_actor": self._reduce_loss(loss_actor, tensordict=tensordict, weights=weights),
            "loss_qvalue": self._reduce_loss(loss_q, tensordict=tensordict, weights=weights),
            "loss_alpha": self._reduce_loss(loss_alpha, tensordict=tensordict, weights=weights),
            "alpha": alpha,
            "entropy": -log_prob.detach().mean(),
        }, batch_size=[])
