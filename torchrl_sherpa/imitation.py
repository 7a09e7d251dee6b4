"""Imitation-learning losses of the paper's Table I baselines, as TorchRL :class:`LossModule` s.

Every loss reads one batch of rows in which the demonstration (expert) rows are those with
``relay_source == HEURISTIC`` (:class:`~torchrl_sherpa.demos.DemoReplay` tags them so) and
the others are online or union rows. ``r_env`` is never read: an IL method learns from the
demonstrations alone (plus, for the online ones, its own interaction).

==================== ============================================================== =========
loss                 objective (expert rows E, other rows P, γ the discount)        data
==================== ============================================================== =========
:class:`BCLoss`       ``E_E ||μ(s) - a||²`` (TorchRL's ``BCLoss``, the mode μ)       offline
:class:`AdversarialIRLLoss` ``gail``: D(s,a) by TorchRL's ``GAILLoss`` (BCE + GP),   online
                     SAC on ``r = -log(1 - D)``; ``airl``: logit ``f - log π``,
                     ``f = g(s,a) + γ h(s') - h(s)``, SAC on ``r = f``
:class:`IQLearnLoss`  inverse soft-Q, χ²: ``-E_E[Q - γV'] + E_{E∪P}[V - γV']``        online
                     ``+ E_{E∪P}[(Q - γV')²] / (4 α_χ²)``; SAC's actor on Q
:class:`ValueDICELoss` ``min_ν max_π log E_mix[e^{ν - γν'}] - (1-α)(1-γ)E_E[ν(s, π)]``  online
                     ``- α E_P[ν - γν']`` (replay-regularised, α = mixing)
:class:`DemoDICELoss` D(s,a) expert vs union, ``R = logit``; ν(s) by                 offline
                     ``(1-γ)E[ν(s_0)] + (1+α) log E_U[e^{(R + γν' - ν)/(1+α)}]``;
                     π by ``E_U[w log π(a|s)]``, ``w ∝ e^{(R + γν' - ν)/(1+α)}``
==================== ============================================================== =========

Their sources and choices (network sizes, coefficients) are in ``docs/methods.md``.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictParams
from torch import nn
from torch.func import functional_call
from torch.nn import functional as F
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP
from torchrl.objectives import BCLoss as _TorchRLBCLoss
from torchrl.objectives import GAILLoss, LossModule, SACLoss

from torchrl_sherpa.normalization import RunningNorm
from torchrl_sherpa.relay import HEURISTIC

__all__ = [
    "AdversarialIRLLoss", "BCLoss", "DemoDICELoss", "IQLearnLoss", "StateActionNet", "StateNet", "ValueDICELoss",
    "expert_mask", "gradient_penalty",
]

SOURCE_KEY = "relay_source"
_ACTION_EPS = 1e-4  # expert actions are clamped into (-1 + eps, 1 - eps) before a tanh log-prob


def expert_mask(td: TensorDictBase, source_key=SOURCE_KEY) -> torch.Tensor:
    """``[B]`` bool: the demonstration rows (``relay_source == HEURISTIC``).

    Examples:
        >>> expert_mask(TensorDict({"relay_source": torch.tensor([[1], [0]])}, [2])).tolist()
        [True, False]
    """
    return (td.get(source_key).reshape(td.shape[0], -1)[:, 0] == HEURISTIC)


class _SAHead(nn.Module):
    """``MLP(x ⊕ a)``: a state-action net after its input normaliser."""

    def __init__(self, mlp: nn.Module) -> None:
        super().__init__()
        self.mlp = mlp

    def forward(self, nobs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([nobs, action], -1))


class StateActionNet(nn.Module):
    """``f(s, a) = head(norm(s), a)``, ``head = MLP(· ⊕ a)`` → ``[..., 1]`` (a discriminator or ν(s, a)).

    The gradient penalties act on ``head``, in the normalised input space: an input entry
    that barely varies (its std at the normaliser's floor) would otherwise scale the input
    gradient, and the penalty with it, by up to 1/std.

    Examples:
        >>> net = StateActionNet(3, 2, (8,))
        >>> net(torch.zeros(5, 3), torch.zeros(5, 2)).shape
        torch.Size([5, 1])
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden: Sequence[int] = (256, 256), activation=nn.ReLU) -> None:
        super().__init__()
        self.norm = RunningNorm(obs_dim)
        self.head = _SAHead(MLP(in_features=obs_dim + action_dim, out_features=1, num_cells=list(hidden),
                                activation_class=activation))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head(self.norm(obs), action)

    def penalty(self, a: Sequence[torch.Tensor], b: Sequence[torch.Tensor]) -> torch.Tensor:
        """:func:`gradient_penalty` of ``head`` between the ``(obs, action)`` pairs ``a`` and ``b``."""
        return gradient_penalty(self.head, [self.norm(a[0]), a[1]], [self.norm(b[0]), b[1]])


class StateNet(nn.Module):
    """``h(s) = head(norm(s))``, ``head`` an MLP → ``[..., 1]`` (AIRL's shaping term, DemoDICE's ν(s)).

    Examples:
        >>> StateNet(3, (8,))(torch.zeros(5, 3)).shape
        torch.Size([5, 1])
    """

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (256, 256), activation=nn.ReLU) -> None:
        super().__init__()
        self.norm = RunningNorm(obs_dim)
        self.head = MLP(in_features=obs_dim, out_features=1, num_cells=list(hidden), activation_class=activation)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.norm(obs))

    def penalty(self, a: Sequence[torch.Tensor], b: Sequence[torch.Tensor]) -> torch.Tensor:
        """:func:`gradient_penalty` of ``head`` between the observations ``a[0]`` and ``b[0]``."""
        return gradient_penalty(self.head, [self.norm(a[0])], [self.norm(b[0])])


def gradient_penalty(fn, inputs_a: Sequence[torch.Tensor], inputs_b: Sequence[torch.Tensor],
                     target: float = 1.0) -> torch.Tensor:
    """``E[(||∇_x fn(x)|| - target)²]`` at random interpolates ``x`` of ``inputs_a`` and ``inputs_b``.

    ``target=1`` is WGAN-GP's one-centred penalty (Gulrajani et al., 2017), which TorchRL's
    ``GAILLoss`` and the ValueDICE and DemoDICE authors' code use; ``target=0`` the
    zero-centred one (Mescheder et al., 2018).

    Examples:
        >>> lin = nn.Linear(2, 1, bias=False); _ = lin.weight.data.copy_(torch.tensor([[3.0, 4.0]]))
        >>> round(gradient_penalty(lambda x: lin(x), [torch.zeros(4, 2)], [torch.ones(4, 2)]).item(), 3)
        16.0
    """
    n = inputs_a[0].shape[0]
    eps = torch.rand(n, 1, device=inputs_a[0].device)
    mixed = [(eps * a + (1 - eps) * b).detach().requires_grad_(True) for a, b in zip(inputs_a, inputs_b)]
    out = fn(*mixed)
    grads = torch.autograd.grad(out.sum(), mixed, create_graph=True)
    norm = torch.cat([g.reshape(n, -1) for g in grads], -1).norm(dim=-1)
    return (norm - target).pow(2).mean()


def _penalty(net: nn.Module, a: Sequence[torch.Tensor], b: Sequence[torch.Tensor]) -> torch.Tensor:
    """The net's own penalty (in its normalised space) where it has one, else on its raw inputs."""
    return net.penalty(a, b) if hasattr(net, "penalty") else gradient_penalty(net, a, b)


def _log_prob(actor, td: TensorDictBase, action: torch.Tensor) -> torch.Tensor:
    """``log π(a|s)`` of the actor's distribution at given actions (clamped inside the tanh's range)."""
    dist = actor.get_dist(td)
    low, high = dist.low if hasattr(dist, "low") else -1.0, dist.high if hasattr(dist, "high") else 1.0
    span = (high - low) * _ACTION_EPS
    a = torch.max(torch.min(action, high - span), low + span)
    lp = dist.log_prob(a)
    return lp if lp.ndim == 1 else lp.reshape(lp.shape[0], -1).sum(-1)


def _rsample(actor, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """A reparameterised action of the actor at ``td`` and its log-probability ``[B]``."""
    with set_exploration_type(ExplorationType.RANDOM):
        dist = actor.get_dist(td)
        a = dist.rsample()
        lp = dist.log_prob(a)
    return a, (lp if lp.ndim == 1 else lp.reshape(lp.shape[0], -1).sum(-1))


class _Delegating(LossModule):
    """A loss wrapping an RL loss (``self.rl``): the optimiser and the target updater read the
    wrapped loss's actor, critic and α parameters through attribute delegation."""

    def __getattr__(self, name: str):
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(super().__getattr__("rl"), name)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def _materialise(self) -> None:
        # SAC registers its target entropy as a buffer on first use; its own state_dict and
        # load_state_dict do so first, and a wrapper's must too
        if isinstance(self.rl, SACLoss):
            self.rl.target_entropy

    def state_dict(self, *args, **kwargs):
        self._materialise()
        return super().state_dict(*args, **kwargs)

    def load_state_dict(self, state_dict, *args, **kwargs):
        self._materialise()
        return super().load_state_dict(state_dict, *args, **kwargs)


class BCLoss(_TorchRLBCLoss):
    """Behaviour cloning: TorchRL's :class:`~torchrl.objectives.BCLoss` (``l2``) on the actor's
    deterministic action (the tanh-Gaussian's mode), over the demonstration rows.

    Examples:
        >>> from tensordict.nn import TensorDictModule, TensorDictParams
        >>> actor = TensorDictModule(nn.Linear(2, 1), in_keys=["obs"], out_keys=["action"])
        >>> td = TensorDict({"obs": torch.ones(4, 2), "action": torch.zeros(4, 1),
        ...                  "relay_source": torch.ones(4, 1, dtype=torch.int64)}, [4])
        >>> BCLoss(actor)(td)["loss_bc"].shape
        torch.Size([])
    """

    actor_network: TensorDictModule
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(self, actor_network, source_key=SOURCE_KEY) -> None:
        super().__init__(actor_network, loss_function="l2")
        self.source_key = source_key

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        td = tensordict[expert_mask(tensordict, self.source_key)]
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return super().forward(td.exclude(self.source_key))


class AdversarialIRLLoss(_Delegating):
    """GAIL or AIRL: a discriminator term, and SAC (``rl``) trained on its reward instead of ``r_env``.

    * ``kind="gail"``: ``discriminator`` is a :class:`~tensordict.nn.TensorDictModule` writing
      ``D(s, a) ∈ (0, 1)`` (the probability that a row is the expert's) at ``"d_logits"`` from
      ``disc_norm(s)`` (read at ``"disc_observation"``, so that the penalty acts in the
      normalised space; ``disc_norm`` defaults to the identity) and ``"action"``; its
      loss is TorchRL's :class:`~torchrl.objectives.GAILLoss` (BCE, and with ``gp_lambda > 0``
      its gradient penalty) on the expert rows against as many policy rows; SAC's reward is
      ``-log(1 - D)``.
    * ``kind="airl"``: ``g`` (a :class:`StateActionNet`) and ``h`` (a :class:`StateNet`) make
      ``f(s, a, s') = g(s, a) + γ(1 - d) h(s') - h(s)``; the discriminator's logit is
      ``f - log π(a|s)`` (the current actor's, detached); its loss is BCE (expert 1, policy 0)
      plus ``gp_lambda`` times a one-centred gradient penalty; SAC's reward is ``f`` (the
      ``-log π`` part of the logit is SAC's own entropy term).

    The SAC terms see the whole batch, demonstration and online rows alike, each rewarded by
    the discriminator (detached).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_qvalue, make_sac_actor, make_sac_loss
        >>> env = make_env("FetchReach-v4")
        >>> actor, q = make_sac_actor(env, (32,)), make_qvalue(env, (32,))
        >>> obs_dim = env.observation_spec_unbatched["observation_goal"].shape[-1]
        >>> loss = AdversarialIRLLoss(make_sac_loss(actor, q), actor, kind="airl",
        ...                           g=StateActionNet(obs_dim, 4, (16,)), h=StateNet(obs_dim, (16,)))
        >>> td = env.rollout(8)
        >>> td["relay_source"] = torch.tensor([1, 0] * 4).unsqueeze(-1)
        >>> sorted(k for k in loss(td).keys() if k.startswith("loss"))
        ['loss_actor', 'loss_alpha', 'loss_discriminator', 'loss_qvalue']
    """

    def __init__(
        self,
        rl_loss: SACLoss,
        actor,
        kind: str = "gail",
        discriminator: TensorDictModule | None = None,
        disc_norm: nn.Module | None = None,
        g: nn.Module | None = None,
        h: nn.Module | None = None,
        gamma: float = 0.95,
        gp_lambda: float = 10.0,
        obs_key="observation_goal",
        source_key=SOURCE_KEY,
    ) -> None:
        super().__init__()
        if kind not in ("gail", "airl"):
            raise ValueError(f"kind={kind!r}: use gail or airl.")
        if gp_lambda < 0:
            raise ValueError(f"gp_lambda={gp_lambda!r}: use 0 (off) or more.")
        self.rl = rl_loss
        self.__dict__["_actor"] = actor  # a submodule of rl already
        self.kind, self.gamma, self.gp_lambda = kind, float(gamma), float(gp_lambda)
        self.obs_key, self.source_key = obs_key, source_key
        if kind == "gail":
            if discriminator is None:
                raise ValueError("kind='gail' needs a discriminator (a TensorDictModule writing 'd_logits').")
            self.gail = GAILLoss(discriminator, use_grad_penalty=gp_lambda > 0, gp_lambda=gp_lambda)
            self.gail.set_keys(expert_observation="disc_observation", collector_observation="policy_obs",
                               collector_action="policy_action")
            self.disc_norm = disc_norm if disc_norm is not None else nn.Identity()
        else:
            if g is None or h is None:
                raise ValueError("kind='airl' needs g (a StateActionNet) and h (a StateNet).")
            if g.norm is not h.norm:
                h.norm = g.norm  # one normaliser: the penalty acts on f in one normalised space
            self.g, self.h = g, h

    @property
    def in_keys(self):
        return list(dict.fromkeys([*self.rl.in_keys, self.source_key]))

    def _airl_f(self, td: TensorDictBase) -> torch.Tensor:
        s, a, s2 = td.get(self.obs_key), td.get("action"), td.get(("next", self.obs_key))
        not_term = (~td.get(("next", "terminated"), torch.zeros_like(td.get(("next", "done"))))).float()
        return self.g(s, a) + self.gamma * not_term * self.h(s2) - self.h(s)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        m = expert_mask(tensordict, self.source_key)
        e, p = tensordict[m], tensordict[~m]
        k = min(e.shape[0], p.shape[0])
        out = {}
        if self.kind == "gail":
            disc = self.gail.discriminator_network
            norm = self.disc_norm
            if k:
                dtd = TensorDict({"disc_observation": norm(e.get(self.obs_key)[:k]), "action": e.get("action")[:k],
                                  "policy_obs": norm(p.get(self.obs_key)[:k]), "policy_action": p.get("action")[:k]}, [k])
                d = self.gail(dtd)
                out["loss_discriminator"] = d["loss"]
            with torch.no_grad(), self.gail.discriminator_network_params.to_module(disc):
                prob = disc(TensorDict({"disc_observation": norm(tensordict.get(self.obs_key)),
                                        "action": tensordict.get("action")}, tensordict.shape))["d_logits"]
                reward = -torch.log1p(-prob.clamp(max=1 - 1e-6))
                out["d_expert"] = prob[m].mean() if bool(m.any()) else prob.new_zeros(())
                out["d_policy"] = prob[~m].mean() if bool((~m).any()) else prob.new_zeros(())
        else:
            if k:
                ek, pk = e[:k], p[:k]
                with torch.no_grad():
                    lp = torch.cat([_log_prob(self._actor, ek, ek.get("action")),
                                    _log_prob(self._actor, pk, pk.get("action"))]).unsqueeze(-1)
                both = torch.cat([ek, pk], 0)
                logits = self._airl_f(both) - lp
                labels = torch.cat([torch.ones(k, 1), torch.zeros(k, 1)]).to(logits)
                loss_d = F.binary_cross_entropy_with_logits(logits, labels)
                if self.gp_lambda:  # on f, in the normalised space of g (and h: the same normaliser)
                    def fn(ns, a, ns2):
                        return self.g.head(ns, a) + self.gamma * self.h.head(ns2) - self.h.head(ns)

                    def inputs(td):
                        return [self.g.norm(td.get(self.obs_key)), td.get("action"), self.g.norm(td.get(("next", self.obs_key)))]
                    loss_d = loss_d + self.gp_lambda * gradient_penalty(fn, inputs(ek), inputs(pk))
                out["loss_discriminator"] = loss_d
                out["d_expert"] = torch.sigmoid(logits[:k]).mean().detach()
                out["d_policy"] = torch.sigmoid(logits[k:]).mean().detach()
            with torch.no_grad():
                reward = self._airl_f(tensordict)
        td = tensordict.clone(False)
        td.set(("next", "reward"), reward.detach().reshape(td.get(("next", "reward")).shape))
        rl = self.rl(td)
        for key, val in rl.items():
            out[key] = val
        out["il_reward"] = reward.mean().detach()
        return TensorDict(out, [])


class IQLearnLoss(SACLoss):
    """IQ-Learn (Garg et al., 2021), online, χ²-regularised: SAC whose critic loss is the inverse
    soft-Q objective (no reward), per critic ``i``:

    ``L_i = -E_E[Q_i(s,a) - y] + E_{E∪P}[V_i(s) - y] + E_{E∪P}[(Q_i(s,a) - y)²] / (4 α_χ²)``

    with ``y = γ(1 - d) V'(s')`` (SAC's target: the target critics' min at ``a' ~ π(s')`` minus
    ``α log π``, read with a zero reward), ``V_i(s) = Q_i(s, ã) - α log π(ã|s)`` at ``ã ~ π(s)``
    (the "value" form of the authors' code, for online data). The actor and α terms are SAC's.
    Construct it like :class:`~torchrl.objectives.SACLoss` (plus ``chi2_alpha``).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_qvalue, make_sac_actor
        >>> env = make_env("FetchReach-v4")
        >>> loss = IQLearnLoss(actor_network=make_sac_actor(env, (32,)), qvalue_network=make_qvalue(env, (32,)))
        >>> td = env.rollout(8); td["relay_source"] = torch.tensor([1, 0] * 4).unsqueeze(-1)
        >>> loss(td)["loss_qvalue"].shape
        torch.Size([])
    """

    def __init__(self, *args, chi2_alpha: float = 0.5, source_key=SOURCE_KEY, **kwargs) -> None:
        kwargs.setdefault("num_qvalue_nets", 2)
        kwargs.setdefault("delay_qvalue", True)
        super().__init__(*args, **kwargs)
        if not chi2_alpha > 0:
            raise ValueError(f"chi2_alpha={chi2_alpha!r}: use a value > 0 (the authors: 0.5).")
        self.chi2_alpha, self.source_key = float(chi2_alpha), source_key

    @property
    def in_keys(self):
        return list(dict.fromkeys([*super().in_keys, self.source_key]))

    @in_keys.setter
    def in_keys(self, values):
        self._in_keys = values

    def qvalue_v2_loss(self, tensordict: TensorDictBase):
        m = expert_mask(tensordict, self.source_key)
        td0 = tensordict.clone(False)
        td0.set(("next", "reward"), torch.zeros_like(tensordict.get(("next", "reward"))))
        y = self._compute_target_v2(td0)  # γ(1-d)V'(s'), no grad
        q = self._vmap_qnetworkN0(tensordict.select(*self.qvalue_network.in_keys, strict=False),
                                  self.qvalue_network_params).get(self.tensor_keys.state_action_value).squeeze(-1)
        with torch.no_grad(), self.actor_network_params.to_module(self.actor_network):
            a_pi, lp = _rsample(self.actor_network, tensordict)
        td_pi = tensordict.select(*self.qvalue_network.in_keys, strict=False)
        td_pi.set(self.tensor_keys.action, a_pi)
        v = self._vmap_qnetworkN0(td_pi, self.qvalue_network_params).get(
            self.tensor_keys.state_action_value).squeeze(-1) - self._alpha * lp
        diff = q - y
        expert_term = -diff[:, m].mean(-1) if bool(m.any()) else diff.new_zeros(diff.shape[0])
        loss = expert_term + (v - y).mean(-1) + diff.pow(2).mean(-1) / (4 * self.chi2_alpha)
        return loss.sum(0), {"td_error": diff.detach().abs().max(0)[0]}


class ValueDICELoss(LossModule):
    """ValueDICE (Kostrikov et al., 2020), with its replay regularisation: a min-max between ν
    and the actor on

    ``J = log[(1-α) E_E e^{Δ} + α E_P e^{Δ}] - (1-α)(1-γ) E_{s0~E}[ν(s0, π(s0))] - α E_P[Δ]``,
    ``Δ = ν(s, a) - γ(1 - d) ν(s', π(s'))``.

    ν minimises ``J`` (``loss_nu``, plus ``gp_lambda`` times a one-centred gradient penalty on
    expert/replay interpolates); the actor maximises it (``loss_actor = -J`` with ν's
    parameters frozen). As in the authors' code, every expert state serves as an initial
    state ``s0``. Actions are reparameterised samples of the actor.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_sac_actor
        >>> env = make_env("FetchReach-v4")
        >>> loss = ValueDICELoss(make_sac_actor(env, (32,)), StateActionNet(13, 4, (16,)))
        >>> td = env.rollout(8); td["relay_source"] = torch.tensor([1, 0] * 4).unsqueeze(-1)
        >>> sorted(k for k in loss(td).keys() if k.startswith("loss"))
        ['loss_actor', 'loss_nu']
    """

    actor_network: TensorDictModule
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(self, actor_network, nu: nn.Module, gamma: float = 0.95, alpha: float = 0.1,
                 gp_lambda: float = 10.0, obs_key="observation_goal", source_key=SOURCE_KEY) -> None:
        super().__init__()
        if not 0.0 <= alpha < 1.0:
            raise ValueError(f"alpha={alpha!r}: the replay mixing weight must be in [0, 1).")
        self.convert_to_functional(actor_network, "actor_network", create_target_params=False)
        self.nu = nu
        self.gamma, self.alpha, self.gp_lambda = float(gamma), float(alpha), float(gp_lambda)
        self.obs_key, self.source_key = obs_key, source_key

    @property
    def in_keys(self):
        return [self.obs_key, "action", ("next", self.obs_key), ("next", "done"), ("next", "terminated"), self.source_key]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def _j(self, e, p, a0, ae2, ap2, nu_params=None) -> torch.Tensor:
        def nu(s, a):
            return self.nu(s, a) if nu_params is None else functional_call(self.nu, nu_params, (s, a))

        def delta(td, a2):
            nt = (~td.get(("next", "terminated"), torch.zeros_like(td.get(("next", "done"))))).float()
            return (nu(td.get(self.obs_key), td.get("action")) - self.gamma * nt * nu(td.get(("next", self.obs_key)), a2)).squeeze(-1)

        de = delta(e, ae2)
        init = nu(e.get(self.obs_key), a0).mean()
        if p.shape[0] and self.alpha > 0:
            dp = delta(p, ap2)
            w = torch.cat([torch.full_like(de, (1 - self.alpha) / de.numel()), torch.full_like(dp, self.alpha / dp.numel())])
            nonlinear = torch.logsumexp(torch.cat([de, dp]) + w.log(), 0)
            linear = (1 - self.alpha) * (1 - self.gamma) * init + self.alpha * dp.mean()
        else:
            nonlinear = torch.logsumexp(de, 0) - math.log(de.numel())
            linear = (1 - self.gamma) * init
        return nonlinear - linear

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        m = expert_mask(tensordict, self.source_key)
        e, p = tensordict[m], tensordict[~m]
        if not e.shape[0]:
            raise ValueError("ValueDICELoss: the batch holds no expert rows (relay_source == HEURISTIC).")
        with self.actor_network_params.to_module(self.actor_network):
            a0, _ = _rsample(self.actor_network, e)
            ae2, _ = _rsample(self.actor_network, e.get("next"))
            ap2 = _rsample(self.actor_network, p.get("next"))[0] if p.shape[0] else None
        j_nu = self._j(e, p, a0.detach(), ae2.detach(), None if ap2 is None else ap2.detach())
        frozen = {k: v.detach() for k, v in self.nu.named_parameters()}
        frozen.update(dict(self.nu.named_buffers()))
        j_pi = self._j(e, p, a0, ae2, ap2, nu_params=frozen)
        loss_nu = j_nu
        if self.gp_lambda and p.shape[0]:
            k = min(e.shape[0], p.shape[0])
            loss_nu = loss_nu + self.gp_lambda * _penalty(
                self.nu, [e.get(self.obs_key)[:k], e.get("action")[:k]], [p.get(self.obs_key)[:k], p.get("action")[:k]])
        return TensorDict({"loss_nu": loss_nu, "loss_actor": -j_pi, "valuedice_j": j_nu.detach()}, [])


class DemoDICELoss(LossModule):
    """DemoDICE (Kim et al., 2022), offline: demonstrations E and a union dataset U (demos plus
    suboptimal data) in each batch.

    * discriminator ``c(s, a)`` (logit) by BCE, expert 1 vs union 0, plus ``gp_lambda`` times a
      one-centred gradient penalty; ``R(s, a) = c`` (the log density ratio ``log d_E/d_U``);
    * ``ν(s)``: ``(1-γ) E_U[ν(s_0)] + (1+α) log E_U[e^{A/(1+α)}]``, ``A = R + γ(1-d) ν(s') - ν(s)``
      (``s_0``: the union rows with ``step == 0``; all union rows when the batch has none);
    * actor: ``-E_U[w log π(a|s)]`` with ``w = softmax(A/(1+α)) · |U|`` (detached, mean 1).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_sac_actor
        >>> env = make_env("FetchReach-v4")
        >>> loss = DemoDICELoss(make_sac_actor(env, (32,)), StateActionNet(13, 4, (16,)), StateNet(13, (16,)))
        >>> td = env.rollout(8); td["relay_source"] = torch.tensor([1, 0] * 4).unsqueeze(-1)
        >>> sorted(k for k in loss(td).keys() if k.startswith("loss"))
        ['loss_actor', 'loss_discriminator', 'loss_nu']
    """

    actor_network: TensorDictModule
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(self, actor_network, discriminator: nn.Module, nu: nn.Module, gamma: float = 0.95,
                 alpha: float = 0.05, gp_lambda: float = 10.0, obs_key="observation_goal",
                 source_key=SOURCE_KEY) -> None:
        super().__init__()
        if not alpha >= 0:
            raise ValueError(f"alpha={alpha!r}: DemoDICE's KL weight must be >= 0 (the authors: 0.05).")
        self.convert_to_functional(actor_network, "actor_network", create_target_params=False)
        self.disc, self.nu = discriminator, nu
        self.gamma, self.alpha, self.gp_lambda = float(gamma), float(alpha), float(gp_lambda)
        self.obs_key, self.source_key = obs_key, source_key

    @property
    def in_keys(self):
        return [self.obs_key, "action", ("next", self.obs_key), ("next", "done"), ("next", "terminated"),
                "step", self.source_key]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        m = expert_mask(tensordict, self.source_key)
        e, u = tensordict[m], tensordict[~m]
        if not e.shape[0] or not u.shape[0]:
            raise ValueError("DemoDICELoss: a batch needs expert rows (relay_source == HEURISTIC) and union rows.")
        se, ae, su, au = e.get(self.obs_key), e.get("action"), u.get(self.obs_key), u.get("action")
        logits = torch.cat([self.disc(se, ae), self.disc(su, au)])
        labels = torch.cat([torch.ones(se.shape[0], 1), torch.zeros(su.shape[0], 1)]).to(logits)
        loss_d = F.binary_cross_entropy_with_logits(logits, labels)
        if self.gp_lambda:
            k = min(se.shape[0], su.shape[0])
            loss_d = loss_d + self.gp_lambda * _penalty(self.disc, [se[:k], ae[:k]], [su[:k], au[:k]])
        reward = logits[se.shape[0]:].detach().squeeze(-1)
        nt = (~u.get(("next", "terminated"), torch.zeros_like(u.get(("next", "done"))))).float().squeeze(-1)
        nu_s, nu_s2 = self.nu(su).squeeze(-1), self.nu(u.get(("next", self.obs_key))).squeeze(-1)
        adv = reward + self.gamma * nt * nu_s2 - nu_s
        step = u.get("step", None)
        first = (step.reshape(-1) == 0) if step is not None else torch.zeros_like(nu_s, dtype=torch.bool)
        init = nu_s[first].mean() if bool(first.any()) else nu_s.mean()
        scale = 1.0 + self.alpha
        loss_nu = (1 - self.gamma) * init + scale * (torch.logsumexp(adv / scale, 0) - math.log(adv.numel()))
        if self.gp_lambda:
            k = min(se.shape[0], su.shape[0])
            loss_nu = loss_nu + self.gp_lambda * _penalty(self.nu, [su[:k]], [se[:k]])
        w = torch.softmax(adv.detach() / scale, 0) * adv.numel()
        with self.actor_network_params.to_module(self.actor_network):
            lp = _log_prob(self.actor_network, u, au)
        loss_actor = -(w * lp).mean()
        return TensorDict({"loss_discriminator": loss_d, "loss_nu": loss_nu, "loss_actor": loss_actor,
                           "weight_max": w.max()}, [])
