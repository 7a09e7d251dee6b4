"""Baselines on the one trainer: HER (SAC, TD3), RLingua, and their mechanisms."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage
from test_training import TINY, cfg_with

from torchrl_sherpa.envs import make_env
from torchrl_sherpa.her import GoalHERReplayBuffer, HERReplay, make_goal_reward_fn
from torchrl_sherpa.objectives import ImitationRegularizedLoss
from torchrl_sherpa.injection import StepwiseInjectionPolicy
from torchrl_sherpa.relay import ACTOR, HEURISTIC
from torchrl_sherpa.training import build_run, train, validate_config
from torchrl_sherpa.training.factories import make_qvalue, make_sac_actor, make_sac_loss, make_td3_actor
from torchrl_sherpa.training.methods import LinearDecay
from torchrl_sherpa.training import METHODS, GuardedOptimizationStepper


@pytest.fixture(scope="module")
def reach_episodes():
    """Four FetchReach episodes (random actions) from two batched envs: ``[2, 100]``."""
    env = make_env("FetchReach-v4", num_envs=2, seed=0)
    td = env.rollout(100, break_when_any_done=False)
    env.close()
    return td


def test_every_method_is_known_and_label_free_of_collisions():
    assert set(METHODS) == {"sherpa", "herpa", "rlingua", "sac_her", "td3_her", "heuristic",
                            "bc", "gail", "airl", "iq_learn", "valuedice", "demodice"}
    assert {m.category for m in METHODS.values()} == {"IL", "RL", "RL+Heu", "Heuristic"}


@pytest.mark.parametrize("method", ["sac_her", "td3_her", "rlingua"])
def test_her_methods_run_real_updates_and_write_a_summary(tmp_path, method):
    summary = train(cfg_with(*TINY, f"method={method}"), tmp_path)
    assert summary["method"] == method and summary["label"] == method
    assert summary["updates"] == 200 - 100 + 10  # one per frame once 100 are stored
    assert summary["buffer_sizes"] == {"her": 200}  # 4 finished 50-step episodes
    assert summary["eval_curve"]["frames"] == [0, 100, 200]


def test_her_relabels_80_percent_with_future_next_goals_and_env_rewards(reach_episodes):
    reward_fn = make_goal_reward_fn("FetchReach-v4")
    rb = HERReplay(
        GoalHERReplayBuffer(reward_fn, storage=LazyTensorStorage(1000)),
        batch_size=2000,
    )
    rb.extend(reach_episodes)
    assert len(rb) == 200 and rb.pending_frames == 0
    stored = rb.buffer[:]
    batch = rb.sample()
    relabelled = batch["her_relabelled"].squeeze(-1)
    assert relabelled.float().mean().item() == pytest.approx(0.8)
    idx = batch["index"] if "index" in batch.keys() else None
    # every relabelled goal is the next achieved goal of a transition at or after it, same episode
    next_ag = stored["next", "achieved_goal"]
    rows = torch.nonzero(relabelled).squeeze(-1)
    for r in rows[:200].tolist():
        src = int(idx[r]) if idx is not None else None
        g = batch["desired_goal"][r]
        matches = torch.nonzero((next_ag == g).all(-1)).squeeze(-1)
        assert matches.numel() > 0
        if src is not None:
            ep_start, ep_end = (src // 50) * 50, (src // 50) * 50 + 49
            assert any(src <= int(m) <= ep_end and int(m) >= ep_start for m in matches)
    # rewards recomputed by the env's own compute_reward, for relabelled and original rows alike
    env = reward_fn.env
    expected = env.compute_reward(
        batch["next", "achieved_goal"].numpy(), batch["desired_goal"].numpy(), {}
    ).astype(np.float32)
    np.testing.assert_array_equal(batch["next", "reward"].squeeze(-1).numpy(), expected + 0.0)
    # relabelling pays: relabelled transitions succeed far more often than the stored ones
    relabelled_success = (batch["next", "reward"][relabelled] == 0).float().mean().item()
    stored_success = (stored["next", "reward"] == 0).float().mean().item()
    assert relabelled_success > stored_success + 0.1, (relabelled_success, stored_success)
    # the flat policy input follows the new goal (root and next)
    for prefix in ((), ("next",)):
        flat = batch[prefix + ("observation_goal",)]
        torch.testing.assert_close(flat[:, -3:], batch["desired_goal"])
        torch.testing.assert_close(flat[:, :-3], batch[prefix + ("observation",)])


def test_her_buffer_keeps_each_env_episode_contiguous(reach_episodes):
    rb = HERReplay.make("FetchReach-v4", capacity=1000, batch_size=8)
    rb.extend(reach_episodes[:, :30])  # no episode finished yet: nothing written
    assert len(rb) == 0 and rb.pending_frames == 60
    rb.extend(reach_episodes[:, 30:])
    stored = rb.buffer[:]
    assert len(rb) == 200
    # storage order within one extend: env 0 (both its episodes finished), then env 1
    for k, (env_i, ep) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        torch.testing.assert_close(
            stored["observation"][50 * k: 50 * (k + 1)], reach_episodes[env_i, 50 * ep: 50 * (ep + 1)]["observation"]
        )
        assert bool(stored["next", "done"][50 * k + 49]) and not bool(stored["next", "done"][50 * k: 50 * k + 49].any())
    with pytest.raises(RuntimeError, match="no finished episode"):
        HERReplay.make("FetchReach-v4", 10, 4).sample()


def test_her_reward_keeps_the_stored_phase_bonus():
    fn = make_goal_reward_fn("FetchReach-v4")
    td = TensorDict(
        {"desired_goal": torch.zeros(2, 3), ("next", "achieved_goal"): torch.tensor([[0.0, 0, 0], [1.0, 0, 0]]),
         ("next", "phase_reward"): torch.tensor([[1.0], [2.0]])},
        [2],
    )
    assert fn(td).squeeze(-1).tolist() == [1.0, 1.0]


def test_herpa_injects_per_step_at_rate_p():
    from mocks import ConstantPolicy, make_mock_env

    env = make_mock_env(batch_size=(8,), max_steps=200)
    pol = StepwiseInjectionPolicy(ConstantPolicy(0.0), ConstantPolicy(1.0), prob=0.3, generator=torch.Generator().manual_seed(0))
    td = env.rollout(200, pol, break_when_any_done=False)
    src = td["relay_source"].squeeze(-1).float()
    assert src.mean().item() == pytest.approx(0.3, abs=3 * (0.3 * 0.7 / src.numel()) ** 0.5)
    # step-wise, not segmented: switches are as frequent as independent draws make them
    switches = (src[:, 1:] != src[:, :-1]).float().mean().item()
    assert switches == pytest.approx(2 * 0.3 * 0.7, abs=0.05)


def test_rlingua_schedule_decays_linearly_with_collected_frames(tmp_path):
    assert [LinearDecay(1.0, 0.0, 100)(f) for f in (0, 25, 100, 400)] == [1.0, 0.75, 0.0, 0.0]
    cfg = cfg_with(*TINY, "method=rlingua", "rlingua.decay_fraction=0.5")  # 1 -> 0 over 100 frames
    run = build_run(cfg, tmp_path)
    assert isinstance(run.policy, StepwiseInjectionPolicy)
    assert run.policy.current_prob() == 1.0
    run.trainer.train()
    assert run.policy.frames == 200 and run.policy.current_prob() == 0.0
    stored = run.replay.buffer[:]  # episode 0 collected at p in [1, 0.5], episodes 2-3 at p = 0
    assert stored["relay_source"][:50].float().mean() > 0.6
    assert int(stored["relay_source"][100:].sum()) == 0
    assert "frames" in run.policy.state_dict()["_extra_state"]


def test_an_extended_rlingua_run_keeps_the_schedule_it_trained_with(tmp_path):
    """The decay length is built from collector.total_frames, which a resume may raise: the
    checkpoint's schedule wins, so a run that finished at p = 0 does not start a new decay."""
    cfg = cfg_with(*TINY, "method=rlingua", "rlingua.decay_fraction=0.5")  # 1 -> 0 over 100 frames
    run = build_run(cfg, tmp_path)
    run.trainer.train()
    longer = build_run(cfg_with(*TINY, "method=rlingua", "rlingua.decay_fraction=0.5", "collector.total_frames=1000"),
                       tmp_path / "longer", start_frames=200)
    assert longer.policy.prob == LinearDecay(1.0, 0.0, 500)
    longer.policy.load_state_dict(run.policy.state_dict())
    assert longer.policy.prob == LinearDecay(1.0, 0.0, 100) and longer.policy.current_prob() == 0.0
    assert float(longer.policy.p) == 0.0  # the buffer a collector's worker reads follows the load
    herpa = StepwiseInjectionPolicy(run.policy.actor, run.policy.heuristic, prob=0.3)
    herpa.load_state_dict(StepwiseInjectionPolicy(run.policy.actor, run.policy.heuristic, prob=0.2).state_dict())
    assert herpa.prob == 0.2


def _imitation_setup(actor_factory=make_sac_actor):
    env = make_env("FetchReach-v4", seed=0)
    torch.manual_seed(0)
    actor = actor_factory(env, (32,))
    loss = ImitationRegularizedLoss(make_sac_loss(make_sac_actor(env, (32,)), make_qvalue(env, (32,))), actor, 2.0)
    td = env.rollout(8)
    env.close()
    td["relay_source"] = torch.tensor([HEURISTIC] * 4 + [ACTOR] * 4).unsqueeze(-1)
    td["her_relabelled"] = torch.tensor([False, False, False, True] + [False] * 4).unsqueeze(-1)
    return actor, loss, td


def _grads(actor, loss, td):
    actor.zero_grad(set_to_none=True)
    term, frac = loss.imitation_loss(td)
    if term.requires_grad:
        term.backward()
    return term.detach(), frac, [None if p.grad is None else p.grad.clone() for p in actor.parameters()]


@pytest.mark.parametrize("actor_factory", [make_sac_actor, make_td3_actor])
def test_rlingua_imitation_gradient_comes_only_from_heuristic_rows(actor_factory):
    actor, loss, td = _imitation_setup(actor_factory)
    term, frac, grads = _grads(actor, loss, td)
    assert frac.item() == pytest.approx(3 / 8)  # heuristic and not relabelled
    assert term.item() > 0 and all(g is not None and torch.isfinite(g).all() for g in grads)
    # changing the actions of actor rows or of the relabelled heuristic row changes nothing
    td2 = td.clone()
    td2["action"][3:] = torch.rand(5, 4) * 2 - 1
    term2, _, grads2 = _grads(actor, loss, td2)
    assert term2 == term and all(torch.equal(a, b) for a, b in zip(grads, grads2))
    # changing a heuristic row's action changes the term
    td3 = td.clone()
    td3["action"][0] = -td3["action"][0]
    assert _grads(actor, loss, td3)[0] != term
    # no heuristic rows: zero and no gradient
    td4 = td.clone()
    td4["relay_source"][:] = ACTOR
    term4, frac4, grads4 = _grads(actor, loss, td4)
    assert term4.item() == 0.0 and frac4.item() == 0.0 and all(g is None for g in grads4)
    # the term is the weighted squared distance to the actor's deterministic action
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        mu = actor(td[:3].select(*actor.in_keys).clone())["action"]
    assert term.item() == pytest.approx(2.0 * (mu - td["action"][:3]).pow(2).sum(-1).mean().item(), rel=1e-5)


def test_q_filter_keeps_only_heuristic_rows_the_critics_value_at_least_as_the_actors_action():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    env = make_env("FetchReach-v4", seed=0)
    torch.manual_seed(0)
    actor = make_sac_actor(env, (32,))
    base = make_sac_loss(actor, make_qvalue(env, (32,)))
    td = env.rollout(8)
    env.close()
    td["relay_source"] = torch.tensor([HEURISTIC] * 6 + [ACTOR] * 2).unsqueeze(-1)
    # critics that grow with the first action component only: Q = 32 * (a_0 + 2), both alike
    p = base.qvalue_network_params
    act0 = p["module", "0", "weight"].shape[-1] - 4  # the critic's input is (obs ⊕ goal, action)
    with torch.no_grad():
        p["module", "0", "weight"].zero_()
        p["module", "0", "weight"][..., act0] = 1.0
        p["module", "0", "bias"].fill_(2.0)
        p["module", "2", "weight"].fill_(1.0)
        p["module", "2", "bias"].zero_()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        mu = actor(td.select(*actor.in_keys).clone())["action"]
    td["action"][:6, 0] = mu[:6, 0] + torch.tensor([0.1, -0.1, 0.2, -0.2, 0.3, -0.3])  # 3 better, 3 worse
    plain = ImitationRegularizedLoss(base, actor, weight=2.0)
    filtered = ImitationRegularizedLoss(base, actor, weight=2.0, q_filter=True)
    err = (mu[:6] - td["action"][:6]).pow(2).sum(-1)
    keep = torch.tensor([1.0, 0, 1, 0, 1, 0])
    term, frac = filtered.imitation_loss(td)
    assert frac.item() == pytest.approx(3 / 8)  # of the batch: the three heuristic rows that pass
    assert term.item() == pytest.approx(2.0 * (err * keep).sum().item() / 6, rel=1e-5)
    assert plain.imitation_loss(td)[0].item() == pytest.approx(2.0 * err.mean().item(), rel=1e-5)
    # the filter asks no gradient of the critics, and the actor's still flows through kept rows
    term.backward()
    assert all(g is None for g in (base.qvalue_network_params["module", "0", "weight"].grad,))
    assert any(q.grad is not None and q.grad.abs().sum() > 0 for q in actor.parameters())


def test_a_decaying_imitation_weight_falls_linearly_to_zero_with_the_frames_and_stays_out_of_the_state_dict():
    env = make_env("FetchReach-v4")
    actor = make_sac_actor(env, (32,))
    base = make_sac_loss(actor, make_qvalue(env, (32,)))
    td = env.rollout(8)
    env.close()
    td["relay_source"] = torch.tensor([HEURISTIC] * 5 + [ACTOR] * 3).unsqueeze(-1)
    constant = ImitationRegularizedLoss(base, actor, weight=2.0)
    decaying = ImitationRegularizedLoss(base, actor, weight=2.0, decay_frames=1000)
    full = constant.imitation_loss(td)[0]
    assert full.item() > 0
    for frames, factor in ((0, 1.0), (250, 0.75), (1000, 0.0), (5000, 0.0)):
        decaying.set_frames(frames)
        constant.set_frames(frames)  # no decay: ignored
        assert decaying.imitation_loss(td)[0].item() == pytest.approx(factor * full.item(), rel=1e-5, abs=1e-7)
        assert constant.imitation_loss(td)[0].item() == pytest.approx(full.item())
        assert decaying(td)["imitation_weight"].item() == pytest.approx(2.0 * factor)
    assert not any("_decay" in k for k in decaying.state_dict())  # it follows from the frames, also on resume
    with pytest.raises(ValueError, match="decay_frames must be >= 0"):
        ImitationRegularizedLoss(base, actor, decay_frames=-1)


def test_the_trainer_hands_the_frames_to_a_decaying_imitation_term(tmp_path):
    cfg = cfg_with(*TINY, "+preset=layernorm_imitate")
    total = int(cfg.collector.total_frames)
    cfg.bc.decay_frames = 2 * total
    run = build_run(cfg, tmp_path / "run")
    loss = run.extras["parts"].loss
    assert isinstance(loss, ImitationRegularizedLoss) and loss.decay_frames == 2 * total and not loss.q_filter
    assert loss.current_weight.item() == 1.0
    run.trainer.train()
    # set before the last batch's updates, from the frames collected by then (all of them)
    assert run.trainer.collected_frames == total and loss.current_weight.item() == pytest.approx(0.5)
    with pytest.raises(ValueError, match=r"bc.decay_frames=10 decays the imitation term, but bc.weight=0.0"):
        validate_config(cfg_with(*TINY, "bc.decay_frames=10"))


def test_sherpa_with_q_filtered_imitation_trains_and_is_refused_where_it_has_no_meaning(tmp_path):
    summary = train(cfg_with(*TINY, "+preset=qbc"), tmp_path / "qbc")
    assert summary["label"] == "sherpa@qbc" and summary["updates"] > 0
    run = build_run(cfg_with(*TINY, "+preset=qbc"), tmp_path / "built")
    loss = run.extras["parts"].loss
    assert isinstance(loss, ImitationRegularizedLoss) and loss.q_filter and loss.weight == 1.0
    unfiltered = build_run(cfg_with(*TINY, "+preset=imitate"), tmp_path / "imitate").extras["parts"].loss
    assert isinstance(unfiltered, ImitationRegularizedLoss) and not unfiltered.q_filter and unfiltered.weight == 1.0
    for bad, match in ((["method=rlingua", "bc.weight=1"], "its own imitation term"),
                       (["method=sac_her", "bc.weight=1"], "no such split"),
                       (["bc.weight=1", "her.split_relabel=all"], "hindsight goals")):
        with pytest.raises(ValueError, match=match):
            validate_config(cfg_with(*TINY, *bad))


def test_rlingua_loss_trains_the_optimised_actor(tmp_path):
    run = build_run(cfg_with(*TINY, "method=rlingua"), tmp_path)
    parts = run.extras["parts"]
    assert parts.delayed_terms == {"loss_actor": 2, "loss_imitation": 2}  # TD3's delayed actor
    before = [p.detach().clone() for p in run.actor.parameters()]
    run.trainer.train()
    assert any(not torch.equal(a, p) for a, p in zip(before, run.actor.parameters()))


class _FakeTrainer:
    def __init__(self, params):
        self.optimizer = torch.optim.SGD(params, lr=0.1)
        self.collected_frames = 0

    def compute_loss(self, batch):
        return batch


def test_delayed_terms_enter_the_gradient_every_kth_update():
    w_actor, w_critic = torch.nn.Parameter(torch.zeros(())), torch.nn.Parameter(torch.zeros(()))
    stepper = GuardedOptimizationStepper(delayed_terms={"loss_actor": 2})
    trainer = _FakeTrainer([w_actor, w_critic])
    moved = []
    for _ in range(4):
        before = w_actor.item()
        stepper.step(trainer, TensorDict(loss_actor=-w_actor, loss_qvalue=-w_critic))
        moved.append(w_actor.item() != before)
    assert moved == [True, False, True, False] and w_critic.item() == pytest.approx(0.4)
    with pytest.raises(ValueError, match=">= 1"):
        GuardedOptimizationStepper(delayed_terms={"loss_actor": 0})


@pytest.mark.parametrize(
    "override,match",
    [
        ("rlingua.base=ppo", "rlingua.base"),
        ("her.ratio=1.5", "her.ratio"),
        ("her.strategy=past", "her.strategy"),
        ("rlingua.decay_fraction=2", "decay_fraction"),
        ("optim.target_update=polyak", "target_update"),
    ],
)
def test_bad_baseline_config_is_refused(override, match):
    method = "sac_her" if override.startswith("her") else "rlingua"
    with pytest.raises(ValueError, match=match):
        validate_config(cfg_with(*TINY, f"method={method}", override))


def test_odd_batch_is_fine_for_her_methods_but_not_for_the_split_sampler():
    validate_config(cfg_with(*TINY, "method=sac_her", "replay_buffer.batch_size=33"))
    with pytest.raises(ValueError, match="even"):
        validate_config(cfg_with(*TINY, "method=herpa", "replay_buffer.batch_size=33"))


def test_target_update_auto_is_hard_for_sherpa_and_soft_for_her(tmp_path):
    from torchrl.objectives import HardUpdate, SoftUpdate

    assert isinstance(build_run(cfg_with(*TINY), tmp_path / "a").target_updater, HardUpdate)
    upd = build_run(cfg_with(*TINY, "method=sac_her"), tmp_path / "b").target_updater
    assert isinstance(upd, SoftUpdate)
    # the §V ablation (+preset=soft_target_half_utd): sherpa with the HER baselines' soft step
    upd = build_run(cfg_with(*TINY, "optim.target_update=soft"), tmp_path / "c").target_updater
    assert isinstance(upd, SoftUpdate) and upd.eps == pytest.approx(1 - 0.05)


def test_her_run_resumes_with_its_buffer(tmp_path):
    from torchrl_sherpa.training import CheckpointHook, restore_run

    cfg = cfg_with(*TINY, "method=td3_her")
    run = build_run(cfg, tmp_path)
    run.trainer.train()
    path = CheckpointHook(run, 100, 2).save()
    again = build_run(cfg, tmp_path, start_frames=200)
    restore_run(again, path)
    assert len(again.replay) == len(run.replay) == 200
    torch.testing.assert_close(again.replay.buffer[:]["observation"], run.replay.buffer[:]["observation"])
    assert again.stepper.updates == run.stepper.updates
