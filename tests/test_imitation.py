"""The IL losses on a tiny analytic case: the expert always plays a = +0.5, the other rows
a = -0.5, and the states are random. Each loss's gradient must move the actor toward +0.5, and
each discriminator must tell the two apart (torchrl_sherpa.imitation)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss

from torchrl_sherpa.imitation import (
    AdversarialIRLLoss, BCLoss, DemoDICELoss, IQLearnLoss, StateActionNet, StateNet, ValueDICELoss, expert_mask,
    gradient_penalty,
)
from torchrl_sherpa.relay import ACTOR, HEURISTIC
from torchrl_sherpa.training.factories import NoTargets, make_optimizer, make_target_updater
from torchrl_sherpa.training.imitation import _Sig

OBS, A_E, A_P = 2, 0.5, -0.5


def actor() -> ProbabilisticActor:
    net = nn.Sequential(MLP(in_features=OBS, out_features=2, num_cells=[32]), NormalParamExtractor())
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=["observation_goal"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], out_keys=["action"], spec=Bounded(-1.0, 1.0, (1,)),
        distribution_class=TanhNormal, distribution_kwargs={"low": torch.tensor([-1.0]), "high": torch.tensor([1.0])},
    )


def qvalue() -> ValueOperator:
    return ValueOperator(MLP(in_features=OBS + 1, out_features=1, num_cells=[32]), in_keys=["observation_goal", "action"])


def batch(n_expert: int = 64, n_other: int = 64, step0: bool = True) -> TensorDict:
    n = n_expert + n_other
    src = torch.cat([torch.full((n_expert, 1), HEURISTIC), torch.full((n_other, 1), ACTOR)])
    act = torch.cat([torch.full((n_expert, 1), A_E), torch.full((n_other, 1), A_P)])
    return TensorDict({
        "observation_goal": torch.randn(n, OBS), "action": act, "relay_source": src,
        "step": torch.zeros(n, 1, dtype=torch.int64) if step0 else torch.ones(n, 1, dtype=torch.int64),
        "next": {"observation_goal": torch.randn(n, OBS), "reward": torch.zeros(n, 1),
                 "done": torch.zeros(n, 1, dtype=torch.bool), "terminated": torch.zeros(n, 1, dtype=torch.bool)},
    }, [n])


def mode(pi) -> float:
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return float(pi(TensorDict({"observation_goal": torch.randn(256, OBS)}, [256]))["action"].mean())


def train(loss, steps: int, lr: float = 3e-3, keys=None, actor_lr=None) -> None:
    opt = make_optimizer(loss, lr=lr, extra_lr=lr, actor_lr=actor_lr)
    for _ in range(steps):
        out = loss(batch())
        total = sum(v for k, v in out.items() if k.startswith("loss") and (keys is None or k in keys))
        opt.zero_grad()
        total.backward()
        opt.step()


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def test_expert_mask_reads_the_heuristic_source():
    assert expert_mask(batch(3, 2)).tolist() == [True] * 3 + [False] * 2


def test_gradient_penalty_is_the_squared_input_gradient_norm():
    lin = nn.Linear(2, 1, bias=False)
    lin.weight.data.copy_(torch.tensor([[3.0, 4.0]]))
    assert gradient_penalty(lin, [torch.zeros(8, 2)], [torch.ones(8, 2)], target=0.0).item() == pytest.approx(25.0)
    assert gradient_penalty(lin, [torch.zeros(8, 2)], [torch.ones(8, 2)]).item() == pytest.approx(16.0)


def test_bc_moves_the_mode_to_the_expert_action_and_ignores_other_rows():
    pi = actor()
    loss = BCLoss(pi)
    before = mode(pi)
    train(loss, 200)
    assert abs(mode(pi) - A_E) < 0.05 < abs(before - A_E)


def _gail():
    pi, disc = actor(), StateActionNet(OBS, 1, (32,))
    module = TensorDictModule(_Sig(disc.head), in_keys=["disc_observation", "action"], out_keys=["d_logits"])
    sac = SACLoss(pi, qvalue(), num_qvalue_nets=2, delay_qvalue=True)
    sac.make_value_estimator(gamma=0.9)
    return pi, AdversarialIRLLoss(sac, pi, kind="gail", discriminator=module, disc_norm=disc.norm, gamma=0.9)


def test_gail_discriminator_separates_expert_from_policy_rows_and_rewards_the_expert():
    _, loss = _gail()
    before = loss(batch())
    assert 0.3 < float(before["d_expert"]) < 0.7 and 0.3 < float(before["d_policy"]) < 0.7
    train(loss, 150, keys={"loss_discriminator"})
    out = loss(batch())
    # TorchRL's penalty pulls D's input gradient to norm 1, which bounds how sharp D gets
    assert float(out["d_expert"]) > 0.7 and float(out["d_policy"]) < 0.3
    assert {"loss_actor", "loss_qvalue", "loss_alpha", "loss_discriminator"} <= set(out.keys())


def test_gail_sac_terms_see_the_discriminator_reward_not_the_env_reward():
    _, loss = _gail()
    seen = {}
    forward = loss.rl.forward

    def spy(td):
        seen["reward"] = td.get(("next", "reward")).clone()
        return forward(td)

    loss.rl.forward = spy
    td = batch()
    td.set(("next", "reward"), torch.full((128, 1), -123.0))
    loss(td)
    assert bool((seen["reward"] >= 0).all())  # -log(1 - D) >= 0, the env's -123 is gone


def test_gail_actor_moves_toward_the_expert():
    pi, loss = _gail()
    before = mode(pi)
    train(loss, 300)
    assert mode(pi) > before + 0.3


def test_airl_f_ranks_expert_rows_above_policy_rows():
    pi = actor()
    sac = SACLoss(pi, qvalue(), num_qvalue_nets=2, delay_qvalue=True)
    sac.make_value_estimator(gamma=0.9)
    loss = AdversarialIRLLoss(sac, pi, kind="airl", g=StateActionNet(OBS, 1, (32,)), h=StateNet(OBS, (32,)), gamma=0.9)
    train(loss, 150, keys={"loss_discriminator"})
    td = batch()
    with torch.no_grad():
        f = loss._airl_f(td).squeeze(-1)
    m = expert_mask(td)
    assert float(f[m].mean()) > float(f[~m].mean()) + 0.5  # the penalty holds |∇f| near 1: a gap of ~1
    out = loss(td)
    assert float(out["d_expert"]) > float(out["d_policy"]) + 0.1  # D = σ(f - log π): the same ranking


def _airl_grad_norm(gp_target: float) -> tuple[float, float]:
    """AIRL's discriminator trained alone at ``gp_target``: (mean |∇f| on the batch's rows, f's expert-policy gap)."""
    torch.manual_seed(0)
    pi = actor()
    sac = SACLoss(pi, qvalue(), num_qvalue_nets=2, delay_qvalue=True)
    sac.make_value_estimator(gamma=0.9)
    loss = AdversarialIRLLoss(sac, pi, kind="airl", g=StateActionNet(OBS, 1, (32,)), h=StateNet(OBS, (32,)),
                              gamma=0.9, gp_target=gp_target)
    train(loss, 150, keys={"loss_discriminator"})
    td = batch()
    s, a, s2 = (td.get("observation_goal").requires_grad_(True), td.get("action").requires_grad_(True),
                td.get(("next", "observation_goal")).requires_grad_(True))
    f = loss.g.head(s, a) + 0.9 * loss.h.head(s2) - loss.h.head(s)
    grads = torch.autograd.grad(f.sum(), [s, a, s2])
    m = expert_mask(td)
    gap = float((f[m].mean() - f[~m].mean()).detach())
    return float(torch.cat(grads, -1).norm(dim=-1).mean()), gap


def test_airl_zero_centred_penalty_keeps_f_flatter_and_still_ranks_the_expert_first():
    one, gap_one = _airl_grad_norm(1.0)
    zero, gap_zero = _airl_grad_norm(0.0)
    assert zero < 0.5 * one  # the one-centred penalty holds |∇f| near 1; the zero-centred one pulls it down
    assert gap_zero > 0 and gap_one > 0.5
    with pytest.raises(ValueError, match="gp_target=0.0: .* one-centred"):
        _gail_at(0.0)


def _gail_at(gp_target: float):
    pi, disc = actor(), StateActionNet(OBS, 1, (8,))
    module = TensorDictModule(_Sig(disc.head), in_keys=["disc_observation", "action"], out_keys=["d_logits"])
    return AdversarialIRLLoss(SACLoss(pi, qvalue()), pi, kind="gail", discriminator=module, gp_target=gp_target)


def test_airl_logp_clip_clamps_the_policy_term_of_the_logit():
    from torchrl_sherpa.imitation.common import _log_prob

    pi = actor()
    sac = SACLoss(pi, qvalue(), num_qvalue_nets=2, delay_qvalue=True)
    sac.make_value_estimator(gamma=0.9)
    td = batch()
    td["action"][:64] = -1.0  # the expert holds its command on the bound (Fetch's gripper at -1)
    with torch.no_grad():
        raw = _log_prob(pi, td[:64], td["action"][:64])
    clip = 0.5 * float(raw.abs().min())  # binds on every expert row
    for c in (None, clip):
        g, h = StateActionNet(OBS, 1, (8,)), StateNet(OBS, (8,))
        for net in (g, h):  # f = 0: the logit is -log π alone
            last = [m for m in net.modules() if isinstance(m, nn.Linear)][-1]
            nn.init.zeros_(last.weight), nn.init.zeros_(last.bias)
        loss = AdversarialIRLLoss(sac, pi, kind="airl", g=g, h=h, gamma=0.9, gp_lambda=0.0, logp_clip=c)
        lp = raw if c is None else raw.clamp(-c, c)
        assert float(loss(td)["d_expert"]) == pytest.approx(float(torch.sigmoid(-lp).mean()), abs=1e-5)
    with pytest.raises(ValueError, match="logp_clip=0"):
        AdversarialIRLLoss(sac, pi, kind="airl", g=StateActionNet(OBS, 1, (8,)), h=StateNet(OBS, (8,)), logp_clip=0)


def test_iq_learn_q_ranks_the_expert_action_first_and_the_actor_follows():
    pi = actor()
    loss = IQLearnLoss(actor_network=pi, qvalue_network=qvalue(), alpha_init=0.01, fixed_alpha=True, chi2_alpha=0.5)
    loss.make_value_estimator(gamma=0.9)
    updater = make_target_updater(loss, "soft", tau=0.05)
    before = mode(pi)
    opt = make_optimizer(loss, lr=3e-3, actor_lr=3e-4)  # two timescales, as the authors' code
    for _ in range(300):
        out = loss(batch())
        opt.zero_grad()
        (out["loss_actor"] + out["loss_qvalue"]).backward()
        opt.step()
        updater.step()
    s = torch.randn(256, OBS)
    with torch.no_grad():
        q = loss.qvalue_network
        with loss.qvalue_network_params[0].to_module(q):
            q_e = q(TensorDict({"observation_goal": s, "action": torch.full((256, 1), A_E)}, [256]))["state_action_value"]
            q_p = q(TensorDict({"observation_goal": s, "action": torch.full((256, 1), A_P)}, [256]))["state_action_value"]
    assert float((q_e > q_p).float().mean()) > 0.9  # on nine states in ten, Q prefers the expert's action
    assert abs(mode(pi) - A_E) < 0.15 < abs(before - A_E)


def test_valuedice_actor_moves_toward_the_expert():
    pi = actor()
    loss = ValueDICELoss(pi, StateActionNet(OBS, 1, (32,)), gamma=0.9, alpha=0.1)
    before = mode(pi)
    train(loss, 300)
    assert mode(pi) > before + 0.3


def _demodice_mode(alpha: float) -> tuple[float, torch.Tensor]:
    """DemoDICE trained on a union half expert (a = +0.5), half not (a = -0.5): its actor's
    mode, and the discriminator's logits on the union (expert-like rows first)."""
    torch.manual_seed(0)
    pi = actor()
    loss = DemoDICELoss(pi, StateActionNet(OBS, 1, (32,)), StateNet(OBS, (32,)), gamma=0.9, alpha=alpha)
    opt = make_optimizer(loss, lr=3e-3, extra_lr=3e-3)

    def union_batch():
        td = batch(64, 64)
        td["action"][64:96] = A_E  # half the union is the expert's own data
        return td

    for _ in range(300):
        out = loss(union_batch())
        opt.zero_grad()
        (out["loss_actor"] + out["loss_nu"] + out["loss_discriminator"]).backward()
        opt.step()
    td = union_batch()
    with torch.no_grad():
        logits = loss.disc(td["observation_goal"][64:], td["action"][64:]).squeeze(-1)
    return mode(pi), logits


def test_demodice_weights_the_expert_like_union_rows_up_and_the_actor_follows():
    weighted, logits = _demodice_mode(alpha=0.05)
    assert float(logits[:32].mean()) > float(logits[32:].mean()) + 0.5
    # a huge KL weight flattens w to uniform: behaviour cloning of the union, whose mean action is 0
    uniform, _ = _demodice_mode(alpha=1e6)
    assert abs(uniform) < 0.1
    assert weighted > uniform + 0.1


def test_losses_refuse_batches_without_the_rows_they_need():
    pi = actor()
    with pytest.raises(ValueError, match="no expert rows"):
        ValueDICELoss(pi, StateActionNet(OBS, 1, (8,)))(batch(0, 8))
    with pytest.raises(ValueError, match="expert rows .* and union rows"):
        DemoDICELoss(pi, StateActionNet(OBS, 1, (8,)), StateNet(OBS, (8,)))(batch(8, 0))
    with pytest.raises(ValueError, match="kind='gail' needs a discriminator"):
        AdversarialIRLLoss(SACLoss(pi, qvalue()), pi, kind="gail")
    with pytest.raises(ValueError, match="kind='bogus'"):
        AdversarialIRLLoss(SACLoss(pi, qvalue()), pi, kind="bogus")
    with pytest.raises(ValueError, match="chi2_alpha=0"):
        IQLearnLoss(actor_network=pi, qvalue_network=qvalue(), chi2_alpha=0)


def test_the_optimizer_holds_the_discriminator_at_its_own_rate_and_no_target_methods_step_nothing():
    _, loss = _gail()
    opt = make_optimizer(loss, lr=1e-3, extra_lr=3e-4)
    disc = {id(p) for p in loss.gail.parameters()}
    groups = [g for g in opt.param_groups if any(id(p) in disc for p in g["params"])]
    assert len(groups) == 1 and groups[0]["lr"] == 3e-4 and {id(p) for p in groups[0]["params"]} == disc
    pi = actor()
    opt = make_optimizer(ValueDICELoss(pi, StateActionNet(OBS, 1, (8,))), lr=1e-5, extra_lr=1e-3)
    assert sorted(g["lr"] for g in opt.param_groups) == [1e-5, 1e-3]
    assert isinstance(make_target_updater(BCLoss(pi), "none"), NoTargets)


def test_penalties_act_in_the_normalised_space_so_a_constant_input_does_not_blow_them_up():
    net = StateActionNet(OBS, 1, (16,))
    data = torch.randn(512, OBS)
    data[:, 1] = 0.3  # an entry that never varies: its std is the normaliser's floor (0.01)
    net.norm.update(data)
    a, b = [data[:64], torch.full((64, 1), A_E)], [data[64:128] + 1e-3, torch.full((64, 1), A_P)]
    raw = gradient_penalty(net, a, b, target=0.0).item()
    normalised = net.penalty(a, b).item()
    assert raw > 100 * gradient_penalty(net.head, [net.norm(a[0]), a[1]], [net.norm(b[0]), b[1]], target=0.0).item()
    assert normalised < 10.0
