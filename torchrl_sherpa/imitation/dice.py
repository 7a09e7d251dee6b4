"""ValueDICE and DemoDICE: distribution-matching losses with a value function ν."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictParams
from torch import nn
from torch.func import functional_call
from torch.nn import functional as F
from torchrl.objectives import LossModule

from torchrl_sherpa.imitation.common import SOURCE_KEY, _log_prob, _penalty, _rsample, expert_mask

__all__ = ["DemoDICELoss", "ValueDICELoss"]


class ValueDICELoss(LossModule):
    """ValueDICE (Kostrikov et al., 2020), with its replay regularisation: a min-max between ν
    and the actor on

    ``J = log[(1-α) E_E e^{Δ} + α E_P e^{Δ}] - (1-α)(1-γ) E_{s0~E}[ν(s0, π(s0))] - α E_P[Δ]``,
    ``Δ = ν(s, a) - γ(1 - d) ν(s', π(s'))``.

    ν minimises ``J`` (``loss_nu``, plus ``gp_lambda`` times a gradient penalty centred at
    ``gp_target``, 1: one-centred, on expert/replay interpolates); the actor maximises it (``loss_actor = -J`` with ν's
    parameters frozen). As in the authors' code, every expert state serves as an initial
    state ``s0``. Actions are reparameterised samples of the actor.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_sac_actor
        >>> from torchrl_sherpa.imitation import StateActionNet, StateNet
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
                 gp_lambda: float = 10.0, obs_key="observation_goal", source_key=SOURCE_KEY,
                 gp_target: float = 1.0) -> None:
        super().__init__()
        if not 0.0 <= alpha < 1.0:
            raise ValueError(f"alpha={alpha!r}: the replay mixing weight must be in [0, 1).")
        self.convert_to_functional(actor_network, "actor_network", create_target_params=False)
        self.nu = nu
        self.gamma, self.alpha, self.gp_lambda, self.gp_target = float(gamma), float(alpha), float(gp_lambda), float(gp_target)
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
                self.nu, [e.get(self.obs_key)[:k], e.get("action")[:k]], [p.get(self.obs_key)[:k], p.get("action")[:k]],
                self.gp_target)
        return TensorDict({"loss_nu": loss_nu, "loss_actor": -j_pi, "valuedice_j": j_nu.detach()}, [])


class DemoDICELoss(LossModule):
    """DemoDICE (Kim et al., 2022), offline: demonstrations E and a union dataset U (demos plus
    suboptimal data) in each batch.

    * discriminator ``c(s, a)`` (logit) by BCE, expert 1 vs union 0, plus ``gp_lambda`` times a
      gradient penalty centred at ``gp_target`` (1: one-centred; ν has the same penalty); ``R(s, a) = c`` (the log density ratio ``log d_E/d_U``);
    * ``ν(s)``: ``(1-γ) E_U[ν(s_0)] + (1+α) log E_U[e^{A/(1+α)}]``, ``A = R + γ(1-d) ν(s') - ν(s)``
      (``s_0``: the union rows with ``step == 0``; all union rows when the batch has none);
    * actor: ``-E_U[w log π(a|s)]`` with ``w = softmax(A/(1+α)) · |U|`` (detached, mean 1).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_sac_actor
        >>> from torchrl_sherpa.imitation import StateActionNet, StateNet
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
                 source_key=SOURCE_KEY, gp_target: float = 1.0) -> None:
        super().__init__()
        if not alpha >= 0:
            raise ValueError(f"alpha={alpha!r}: DemoDICE's KL weight must be >= 0 (the authors: 0.05).")
        self.convert_to_functional(actor_network, "actor_network", create_target_params=False)
        self.disc, self.nu = discriminator, nu
        self.gamma, self.alpha, self.gp_lambda, self.gp_target = float(gamma), float(alpha), float(gp_lambda), float(gp_target)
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
            loss_d = loss_d + self.gp_lambda * _penalty(self.disc, [se[:k], ae[:k]], [su[:k], au[:k]], self.gp_target)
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
            loss_nu = loss_nu + self.gp_lambda * _penalty(self.nu, [su[:k]], [se[:k]], self.gp_target)
        w = torch.softmax(adv.detach() / scale, 0) * adv.numel()
        with self.actor_network_params.to_module(self.actor_network):
            lp = _log_prob(self.actor_network, u, au)
        loss_actor = -(w * lp).mean()
        return TensorDict({"loss_discriminator": loss_d, "loss_nu": loss_nu, "loss_actor": loss_actor,
                           "weight_max": w.max()}, [])
