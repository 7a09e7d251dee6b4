"""BC, GAIL/AIRL and IQ-Learn: the losses that train an actor (and a critic) from the expert rows."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictParams
from torch import nn
from torch.nn import functional as F
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import BCLoss as _TorchRLBCLoss
from torchrl.objectives import GAILLoss, SACLoss

from torchrl_sherpa.imitation.common import SOURCE_KEY, _Delegating, _log_prob, _rsample, expert_mask, gradient_penalty

__all__ = ["AdversarialIRLLoss", "BCLoss", "IQLearnLoss"]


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
      ``f - log π(a|s)`` (the current actor's, detached; with ``logp_clip`` clamped to
      ``[-logp_clip, logp_clip]``: a tanh policy's density at an expert action on the bound, such
      as Fetch's gripper command held at -1, is unbounded); its loss is BCE (expert 1, policy 0)
      plus ``gp_lambda`` times a gradient penalty on ``f`` centred at ``gp_target`` (1:
      one-centred, WGAN-GP; 0: zero-centred, which keeps ``f`` flat); SAC's reward is ``f`` (the
      ``-log π`` part of the logit is SAC's own entropy term).

    The SAC terms see the whole batch, demonstration and online rows alike, each rewarded by
    the discriminator (detached).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.imitation import StateActionNet, StateNet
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
        gp_target: float = 1.0,
        logp_clip: float | None = None,
    ) -> None:
        super().__init__()
        if kind not in ("gail", "airl"):
            raise ValueError(f"kind={kind!r}: use gail or airl.")
        if gp_lambda < 0:
            raise ValueError(f"gp_lambda={gp_lambda!r}: use 0 (off) or more.")
        if gp_target < 0 or (kind == "gail" and gp_target != 1):
            raise ValueError(f"gp_target={gp_target!r}: use a value >= 0 for airl; gail's penalty is TorchRL's "
                             "GAILLoss's, one-centred (1).")
        if logp_clip is not None and not logp_clip > 0:
            raise ValueError(f"logp_clip={logp_clip!r}: use a value > 0, or None (no clamp).")
        self.logp_clip = None if logp_clip is None else float(logp_clip)
        self.rl = rl_loss
        self.__dict__["_actor"] = actor  # a submodule of rl already
        self.kind, self.gamma, self.gp_lambda, self.gp_target = kind, float(gamma), float(gp_lambda), float(gp_target)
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
                    if self.logp_clip is not None:
                        lp = lp.clamp(-self.logp_clip, self.logp_clip)
                both = torch.cat([ek, pk], 0)
                logits = self._airl_f(both) - lp
                labels = torch.cat([torch.ones(k, 1), torch.zeros(k, 1)]).to(logits)
                loss_d = F.binary_cross_entropy_with_logits(logits, labels)
                if self.gp_lambda:  # on f, in the normalised space of g (and h: the same normaliser)
                    def fn(ns, a, ns2):
                        return self.g.head(ns, a) + self.gamma * self.h.head(ns2) - self.h.head(ns)

                    def inputs(td):
                        return [self.g.norm(td.get(self.obs_key)), td.get("action"), self.g.norm(td.get(("next", self.obs_key)))]
                    loss_d = loss_d + self.gp_lambda * gradient_penalty(fn, inputs(ek), inputs(pk), self.gp_target)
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
