"""Options beyond the paper ("learn faster"): each computes what it says, is off by default, and
``method=sherpa`` stays the paper's reading."""

import math
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.objectives import REDQLoss, SACLoss
from torchrl.objectives.value import TD0Estimator

from mocks import ConstantPolicy, make_mock_env
from torchrl_sherpa.envs import make_env
from torchrl_sherpa.episodes import EpisodeStager
from torchrl_sherpa.heuristics import make_heuristic
from torchrl_sherpa.relay import ACTOR, HEURISTIC, RelayPolicy
from torchrl_sherpa.replay import SourceSplitReplayBuffer, make_source_buffers
from torchrl_sherpa.returns import (
    MC_RETURN_KEY, MCBoundTD0Estimator, SegmentReturns, add_mc_bound, add_target_clip, segment_returns,
)
from torchrl_sherpa.objectives import FusedSACLoss
from torchrl_sherpa.screening import first_reach
from torchrl_sherpa.sweep import method_label_yaml, parse_method_label
from torchrl_sherpa.training import train
from torchrl_sherpa.training.config import make_config, preset_names
from torchrl_sherpa.training.validation import validate_config
from torchrl_sherpa.training.hooks import GuardedOptimizationStepper
from torchrl_sherpa.training.labels import config_label, run_label, split_segments
from torchrl_sherpa.training.levers import measure_switch_horizon
from torchrl_sherpa.training.methods import make_actor_and_losses
from torchrl_sherpa.training.factories import make_qvalue

ROOT = Path(__file__).resolve().parents[1]
CONFIG_DIR = str(ROOT / "recipes" / "config")
TINY = [
    "env.task=FetchReach-v4", "collector.total_frames=200", "collector.learning_starts=100",
    "replay_buffer.batch_size=32", "replay_buffer.size=10000", "network.hidden=[32,32]",
    "network.obs_norm_episodes=1", "eval.every_frames=100", "eval.episodes=2", "eval.num_envs=2",
    "eval.heuristic_baseline=false", "checkpoint.every_frames=100", "progress_bar=false",
]


# -- the paper's SHERPA is untouched ---------------------------------------------------------------

def test_method_sherpa_defaults_are_the_papers_reading():
    cfg = make_config(["method=sherpa"])
    assert cfg.preset is None and config_label(cfg) == "sherpa"
    assert cfg.relay.num_segments == 2 and cfg.relay.switch_horizon is None  # t_s ~ U(1, l-1)
    assert cfg.value.mc_bound == "off" and cfg.optim.autocast == "off" and cfg.value.n_step == 1
    assert not cfg.value.target_clip
    assert cfg.her.split_relabel == "off"
    assert cfg.network.num_critics == 2 and not cfg.network.critic_layer_norm
    assert cfg.optim.target_update == "auto" and cfg.optim.hard_update_interval == 128  # hard/128 for sherpa
    assert cfg.replay_buffer.batch_size == 512 and cfg.optim.utd_ratio == 1.0 and not cfg.phase_reward
    env = make_env("FetchReach-v4")
    _, base, loss, _ = make_actor_and_losses(make_config(["network.hidden=[8]", "network.obs_norm=false"]), env)
    # compile.fused=auto: SACLoss's arithmetic on plain tensors (tests/test_compile.py: the same losses)
    assert type(base) is FusedSACLoss and isinstance(base, SACLoss) and loss is base and base.num_qvalue_nets == 2
    assert type(base.value_estimator) is TD0Estimator  # no bound on the target
    assert not any(isinstance(m, torch.nn.LayerNorm) for m in base.qvalue_network.modules())


# -- lever 4: the switch horizon -------------------------------------------------------------------

def test_switch_horizon_draws_every_switch_point_below_h():
    relay = RelayPolicy(ConstantPolicy(1.0), ConstantPolicy(-1.0), 2, max_episode_steps=50, switch_horizon=10,
                        generator=torch.Generator().manual_seed(0))
    env = make_mock_env(batch_size=(64,))
    env.append_transform(relay.make_tensordict_primer())
    td = env.rollout(50, relay, break_when_any_done=False)
    switches = td["relay_switches"][:, 0, 0]
    assert int(switches.min()) >= 1 and int(switches.max()) <= 9 and len(set(switches.tolist())) > 5
    src = td["relay_source"][..., 0]
    assert bool((src[:, 10:] == src[:, 10:11]).all())  # every episode has handed over by step 10
    one = RelayPolicy(ConstantPolicy(1.0), ConstantPolicy(-1.0), 1, max_episode_steps=50, switch_horizon=10)
    env1 = make_mock_env(batch_size=(8,))
    env1.append_transform(one.make_tensordict_primer())
    s1 = env1.rollout(50, one, break_when_any_done=False)["relay_source"][..., 0]
    assert bool((s1 == s1[:, :1]).all())  # one segment: no switch at h


@pytest.mark.parametrize("h", [1, 51, True, 2.5])
def test_switch_horizon_out_of_range_is_refused(h):
    with pytest.raises(ValueError, match="switch_horizon"):
        RelayPolicy(ConstantPolicy(1.0), ConstantPolicy(-1.0), 2, max_episode_steps=50, switch_horizon=h)


def test_the_switch_horizon_travels_with_the_relays_state_dict():
    relay = RelayPolicy(ConstantPolicy(1.0), ConstantPolicy(-1.0), 2, max_episode_steps=50, switch_horizon=10)
    fresh = RelayPolicy(ConstantPolicy(1.0), ConstantPolicy(-1.0), 2, max_episode_steps=50, switch_horizon=30)
    fresh.load_state_dict(relay.state_dict())
    assert fresh.switch_horizon == 10
    paper = RelayPolicy(ConstantPolicy(1.0), ConstantPolicy(-1.0), 2, max_episode_steps=50)
    fresh.load_state_dict(paper.state_dict())
    assert fresh.switch_horizon is None  # the paper's U(1, l-1)


def test_a_resumed_auto_horizon_run_keeps_the_horizon_it_trained_with(tmp_path, monkeypatch):
    """Session 37's bug: a resume measured the horizon again, on a training env in another state
    (46 at the start, 40 at the resume of a PandaStack run), and went on with the new value."""
    import torchrl_sherpa.training.methods as methods
    from torchrl_sherpa.checkpoint import list_checkpoints
    from torchrl_sherpa.training import build_run, restore_run

    cfg = make_config([*TINY, "relay.switch_horizon=auto", "relay.horizon_episodes=2", "logger.backend=none"])
    summary = train(cfg, tmp_path)
    ckpt = list_checkpoints(tmp_path / "checkpoints")[0]
    run = build_run(cfg, tmp_path / "again")
    h = run.extras["parts"].policy.switch_horizon
    assert isinstance(h, int) and 2 <= h < 50 and summary["switch_horizon"] == h  # the summary names it
    # the measurement is its own: the same at a resume, whose training env starts elsewhere
    resumed = build_run(cfg, tmp_path / "resumed", start_frames=100)
    assert resumed.extras["parts"].policy.switch_horizon == h
    # and were it to differ, the checkpoint's horizon wins
    monkeypatch.setattr(methods, "measure_switch_horizon", lambda *a, **k: h + 1)
    other = build_run(cfg, tmp_path / "other", start_frames=100)
    assert other.extras["parts"].policy.switch_horizon == h + 1
    restore_run(other, ckpt)
    assert other.extras["parts"].policy.switch_horizon == h


def test_auto_switch_horizon_is_the_heuristics_median_steps_to_success():
    env = make_env("FetchReach-v4", num_envs=2, seed=0)
    h = measure_switch_horizon(env, make_heuristic("FetchReach-v4"), 4, 50, 2)
    assert 2 <= h < 50  # the Reach heuristic succeeds within a few steps
    with pytest.raises(ValueError, match="succeeded in none"):
        measure_switch_horizon(env, _still(), 2, 50, 2)
    env.close()


def _still():
    from tensordict.nn import TensorDictModule

    class Zero(torch.nn.Module):
        def forward(self, obs):
            return torch.zeros(*obs.shape[:-1], 4)

    return TensorDictModule(Zero(), in_keys=["observation"], out_keys=["action"])


# -- lever 1: the Monte-Carlo bound ----------------------------------------------------------------

def test_segment_returns_by_hand():
    g = 0.5
    # two episodes in one row: [H, H, A | H(terminated)], floor -1 -> tail -2
    r = torch.tensor([-1.0, 0.0, -1.0, 0.0])
    done = torch.tensor([False, False, True, True])
    term = torch.tensor([False, False, False, True])
    src = torch.tensor([HEURISTIC, HEURISTIC, ACTOR, HEURISTIC])
    out = segment_returns(r, done, term, src, g, reward_floor=-1.0)
    # t1: 0 + g * tail (the segment ends at the switch) = -1; t0: -1 + g * -1 = -1.5
    # t2: -1 + g * tail = -2 (truncated episode end); t3: terminated: 0
    assert out.tolist() == [-1.5, -1.0, -2.0, 0.0]
    with pytest.raises(ValueError, match="gamma"):
        segment_returns(r, done, term, src, 1.0)


def test_the_bounded_buffer_stores_whole_episodes_with_their_segment_returns():
    fn = SegmentReturns(gamma=0.5, reward_floor=-1.0)
    rb = SourceSplitReplayBuffer(*make_source_buffers(100), batch_size=4, episode_fn=fn)

    def batch(src, done, reward):
        n = len(src)
        return TensorDict({"obs": torch.zeros(n, 1), "relay_source": torch.tensor(src).view(n, 1),
                           "next": {"reward": torch.tensor(reward).view(n, 1), "done": torch.tensor(done).view(n, 1),
                                    "terminated": torch.zeros(n, 1, dtype=torch.bool)}}, [n])

    rb.extend(batch([1, 1], [False, False], [-1.0, -1.0]))
    assert len(rb) == 0 and rb.pending_frames == 2  # the episode has not ended
    rb.extend(batch([1, 0, 0], [False, False, True], [0.0, -1.0, -1.0]))
    assert len(rb.heuristic_buffer) == 3 and len(rb.actor_buffer) == 2 and rb.pending_frames == 0
    g_h = rb.heuristic_buffer[:3][MC_RETURN_KEY].flatten().tolist()
    assert g_h == [-1.75, -1.5, -1.0]  # [-1, -1, 0] then the floor's tail -2 at the switch
    assert all(math.isinf(x) and x < 0 for x in rb.actor_buffer[:2][MC_RETURN_KEY].flatten().tolist())


def test_episode_stager_handles_batched_envs_and_masks():
    stager = EpisodeStager()
    done = torch.tensor([[False, True, False], [False, False, False]]).unsqueeze(-1)
    td = TensorDict({"x": torch.arange(6).view(2, 3), "next": {"done": done}}, [2, 3])
    out = stager.push(td)
    assert [s["x"].tolist() for s in out] == [[0, 1]] and stager.pending_frames == 4 and stager.seen_frames == 6


def test_the_bound_raises_a_sac_target_to_the_segment_return():
    env = make_env("FetchReach-v4")
    cfg = make_config(["network.hidden=[8]", "network.obs_norm=false", "value.mc_bound=heuristic", "optim.gamma=0.9"])
    _, loss, _, _ = make_actor_and_losses(cfg, env)
    assert isinstance(loss.value_estimator, MCBoundTD0Estimator) and float(loss.value_estimator.gamma) == pytest.approx(0.9)
    td = env.rollout(4, break_when_any_done=False)
    torch.manual_seed(0)  # the target samples the next action: the same draw for both
    plain = loss._compute_target_v2(td.clone())
    td.set(MC_RETURN_KEY, torch.tensor([[5.0], [float("-inf")], [5.0], [float("-inf")]]))
    torch.manual_seed(0)
    bounded = loss._compute_target_v2(td.clone())
    assert torch.allclose(bounded[[0, 2]], torch.full((2,), 5.0)) and torch.allclose(bounded[[1, 3]], plain[[1, 3]])
    out = loss(td)
    assert torch.isfinite(out["loss_qvalue"])
    with pytest.raises(TypeError, match="TD\\(0\\)"):
        add_mc_bound(loss)  # already bounded: not a plain TD(0) estimator any more


def _targets_with_target_critic_at(loss, td, value: float) -> torch.Tensor:
    """The TD targets of ``td`` when the target critics' output bias is ``value`` (a critic far
    outside every return, as a diverged one is)."""
    params = loss.target_qvalue_network_params
    last_bias = [k for k in params.keys(True, True) if k[-1] == "bias"][-1]
    params.get(last_bias).data.fill_(value)
    torch.manual_seed(0)
    return loss._compute_target_v2(td.clone())


def test_target_clip_holds_a_diverged_critics_targets_in_the_return_range():
    env = make_env("FetchReach-v4")
    td = env.rollout(4, break_when_any_done=False)
    clipped_cfg = make_config(["network.hidden=[8]", "network.obs_norm=false", "value.target_clip=true", "optim.gamma=0.95"])
    validate_config(clipped_cfg)
    _, clipped, _, _ = make_actor_and_losses(clipped_cfg, env)
    _, plain, _, _ = make_actor_and_losses(make_config(["network.hidden=[8]", "network.obs_norm=false", "optim.gamma=0.95"]), env)
    assert clipped.value_estimator.clip == (-20.0, 0.0) and type(plain.value_estimator) is TD0Estimator
    for value, edge in ((1e4, 0.0), (-1e4, -20.0)):
        assert _targets_with_target_critic_at(plain, td, value).abs().min() > 1000  # unclipped: far outside
        y = _targets_with_target_critic_at(clipped, td, value)
        assert torch.equal(y, torch.full_like(y, edge))
    inside = _targets_with_target_critic_at(clipped, td, -5.0)  # within [-20, 0]: untouched by the clamp
    clipped.value_estimator.clip = None
    assert torch.equal(inside, _targets_with_target_critic_at(clipped, td, -5.0)) and (inside > -20).all() and (inside < 0).all()
    clipped.value_estimator.clip = (-20.0, 0.0)
    assert torch.isfinite(clipped(td)["loss_qvalue"])
    # with the MC bound too: both apply (the bound first), whichever lever a preset lists first
    both = make_config(["network.hidden=[8]", "network.obs_norm=false", "value.target_clip=true", "value.mc_bound=heuristic",
                        "phase_reward=true", "optim.gamma=0.9"])
    _, loss, _, _ = make_actor_and_losses(both, env)
    assert type(loss.value_estimator) is MCBoundTD0Estimator and loss.value_estimator.clip == (-10.0, 10.0)
    with pytest.raises(ValueError, match="low=0.0 must be below high=0.0"):
        add_target_clip(plain, 0.0, 0.0)


def test_split_relabel_copies_actor_rows_with_future_goals_and_task_rewards():
    from torchrl_sherpa.training.levers import split_episode_fn

    fn = split_episode_fn(make_config(["env.task=FetchReach-v4", "her.split_relabel=actor", "value.mc_bound=heuristic"]))
    env = make_env("FetchReach-v4", seed=0)
    seq = env.rollout(50, break_when_any_done=False)
    seq.set("relay_source", (torch.arange(50) >= 20).long().view(50, 1))  # actor 20 steps, then the heuristic
    out = fn(seq)
    real, copies = out[:50], out[50:]
    assert copies.shape[0] == 4 * 20 and bool(copies["her_relabelled"].all()) and not bool(real["her_relabelled"].any())
    assert bool((copies["relay_source"] == ACTOR).all())
    dist = (copies["next", "achieved_goal"] - copies["desired_goal"]).norm(dim=-1, keepdim=True)
    assert torch.equal(copies["next", "reward"], -(dist > 0.05).float())  # FetchReach's own reward
    assert bool(torch.isinf(copies["next", "mc_return"]).all())  # no bound on a relabelled copy
    assert torch.allclose(copies["observation_goal"][:, -3:], copies["desired_goal"])


def test_n_step_targets_stop_at_the_segment_end_and_discount_by_gamma_to_the_k():
    from torchrl_sherpa.returns import NStepSegments

    seq = TensorDict({"relay_source": torch.tensor([1, 1, 1, 0, 0, 0]).view(6, 1),
                      "next": {"reward": torch.tensor([-1.0, -1.0, -1.0, 0.0, -1.0, -1.0]).view(6, 1),
                               "obs": torch.arange(6.0).view(6, 1), "mc_return": torch.arange(6.0).view(6, 1),
                               "done": torch.tensor([False] * 5 + [True]).view(6, 1)}}, [6])
    out = NStepSegments(n=3, gamma=0.5)(seq)
    assert out["steps_to_next_obs"].flatten().tolist() == [3, 2, 1, 3, 2, 1]  # cut at the switch after step 2
    assert out["next", "obs"].flatten().tolist() == [2.0, 2.0, 2.0, 5.0, 5.0, 5.0]
    assert out["next", "reward"].flatten().tolist() == [-1.75, -1.5, -1.0, -0.75, -1.5, -1.0]
    assert out["next", "mc_return"].flatten().tolist() == list(range(6))  # each row keeps its own bound
    only_h = NStepSegments(n=3, gamma=0.5, sources=(HEURISTIC,))(seq)
    assert only_h["steps_to_next_obs"].flatten().tolist() == [3, 2, 1, 1, 1, 1]
    env = make_env("FetchReach-v4")
    _, loss, _, _ = make_actor_and_losses(make_config(["network.hidden=[8]", "network.obs_norm=false",
                                                       "optim.gamma=0.5"]), env)
    td = env.rollout(4, break_when_any_done=False)
    targets = {}
    for k in (1, 2):
        td.set("steps_to_next_obs", torch.full((4, 1), k))
        torch.manual_seed(0)
        targets[k] = loss._compute_target_v2(td.clone()) - td["next", "reward"].flatten()
    assert torch.allclose(targets[2], 0.5 * targets[1], atol=1e-6)  # TD(0) bootstraps with gamma^k


# -- lever 2: LayerNorm critics and REDQ's ensemble ------------------------------------------------

def test_critic_layer_norm_and_the_redq_ensemble():
    env = make_env("FetchReach-v4")
    q = make_qvalue(env, (16, 8), layer_norm=True)
    assert [m.normalized_shape for m in q.modules() if isinstance(m, torch.nn.LayerNorm)] == [(16,), (8,)]
    cfg = make_config(["network.hidden=[16]", "network.obs_norm=false", "network.num_critics=5",
                       "network.critic_layer_norm=true", "value.mc_bound=heuristic"])
    _, loss, _, _ = make_actor_and_losses(cfg, env)
    assert isinstance(loss, REDQLoss) and loss.num_qvalue_nets == 5 and loss.sub_sample_len == 2
    assert isinstance(loss.value_estimator, MCBoundTD0Estimator)
    assert loss.tensor_keys.sample_log_prob not in loss.in_keys  # REDQ samples what it needs
    td = env.rollout(8, break_when_any_done=False)
    out = loss(td)
    total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
    total.backward()
    assert torch.isfinite(total)


@pytest.mark.parametrize("overrides, match", [
    (["network.num_critics=5", "network.critic_subset=5"], "network.critic_subset"),
    (["method=td3_her", "network.num_critics=5"], "network.num_critics"),
    (["value.mc_bound=sometimes"], "value.mc_bound"),
    (["method=sac_her", "value.mc_bound=heuristic"], "value.mc_bound"),
    (["method=herpa", "relay.switch_horizon=20"], "relay.switch_horizon"),
    (["relay.switch_horizon=1"], "relay.switch_horizon"),
    (["optim.autocast=fp8"], "optim.autocast"),
    (["network.num_critics=1"], "network.num_critics"),
    (["her.split_relabel=yes"], "her.split_relabel"),
    (["method=sac_her", "her.split_relabel=actor"], "her.split_relabel"),
    (["her.split_relabel=actor", "her.strategy=final"], "her.split_relabel"),
    (["value.n_step=3", "method=sac_her"], "value.n_step"),
    (["value.n_step=3", "network.num_critics=3"], "value.n_step"),
    (["value.n_step_rows=some"], "value.n_step_rows"),
    (["value.n_step=0"], "value.n_step"),
    (["method=rlingua", "value.target_clip=true"], r"value\.target_clip clamps SAC's TD\(0\) target; rlingua trains TD3"),
    (["method=bc", "value.target_clip=true"], r"value\.target_clip clamps SAC's TD\(0\) target; bc has a loss of its own"),
    (["value.target_clip=true", "value.reward_ceiling=-2"], r"value\.reward_floor < value\.reward_ceiling"),
])
def test_bad_lever_values_are_refused_naming_the_field(overrides, match):
    with pytest.raises(ValueError, match=match):
        validate_config(make_config(["env.task=FetchReach-v4", *overrides]))


# -- lever 5: bf16 autocast ------------------------------------------------------------------------

def test_autocast_runs_the_loss_forward_in_bfloat16():
    seen = {}

    class Trainer:
        collected_frames = 0

        def __init__(self):
            self.w = torch.nn.Parameter(torch.ones(4, 4))
            self.optimizer = torch.optim.SGD([self.w], lr=0.1)

        def compute_loss(self, batch):
            y = batch["x"] @ self.w
            seen["dtype"] = y.dtype
            return TensorDict({"loss_q": y.float().pow(2).mean()}, [])

    trainer, batch = Trainer(), TensorDict({"x": torch.ones(2, 4)}, [2])
    GuardedOptimizationStepper(autocast=torch.bfloat16).step(trainer, batch)
    assert seen["dtype"] == torch.bfloat16 and trainer.w.dtype == torch.float32 and trainer.w.grad is None
    assert float(trainer.w.detach()[0, 0]) != 1.0  # the update was applied
    GuardedOptimizationStepper().step(trainer, batch)
    assert seen["dtype"] == torch.float32


# -- presets and labels ----------------------------------------------------------------------------

def test_labels_carry_the_preset():
    assert run_label("sherpa", True, 5, "fast") == "sherpa+pr-seg5@fast"
    assert parse_method_label("sherpa+pr@horizon") == {"method": "sherpa", "phase_reward": True, "num_segments": 2,
                                                       "preset": "horizon"}
    assert split_segments("sherpa-seg5@fast") == ("sherpa@fast", 5)
    assert "- /preset: fast" in method_label_yaml("sherpa@fast")
    assert config_label(make_config(["+preset=horizon"])) == "sherpa@horizon"
    with pytest.raises(ValueError, match="no such preset"):
        make_config(["+preset=warp"])


@pytest.mark.parametrize("name", preset_names())
def test_every_preset_composes_in_hydra_as_in_make_config_and_is_valid(name):
    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        cfg = compose("sherpa_sac", overrides=[f"+preset={name}", "env.task=PandaPush-v3"], return_hydra_config=True)
    run_dir = OmegaConf.to_container(cfg.hydra.run, resolve=True)["dir"]
    composed = OmegaConf.to_container(cfg)
    del composed["hydra"]
    assert composed == OmegaConf.to_container(make_config([f"+preset={name}", "env.task=PandaPush-v3"]))
    assert cfg.preset == name and run_dir == f"runs/PandaPush-v3/sherpa@{name}/superior/seed0"
    validate_config(cfg)
    assert cfg.method == "sherpa"  # a preset changes options, never the method


def test_fast_preset_is_the_screen_winner_and_leaves_everything_else_as_the_paper():
    """``+preset=fast`` is the critics' LayerNorm (the best row at 50k env steps in
    docs/results/fast/); every other key stays ``method=sherpa``'s."""
    from torchrl_sherpa.training.rundir import config_changes

    fast, paper = make_config(["+preset=fast"]), make_config([])
    changes = config_changes(paper, fast)
    assert {k: new for k, (_, new) in changes.items()} == {"preset": "fast", "network.critic_layer_norm": True}, changes


def test_her_layernorm_preset_is_exactly_the_her_and_layernorm_presets_together():
    from torchrl_sherpa.training.rundir import config_changes

    paper = make_config([])
    def changed(name):
        return {k: new for k, (_, new) in config_changes(paper, make_config([f"+preset={name}"])).items() if k != "preset"}
    both = changed("her_layernorm")
    assert both == {**changed("her"), **changed("layernorm")}
    assert both == {"her.split_relabel": "actor", "network.critic_layer_norm": True}


def test_imitate_preset_is_qbc_without_its_filter():
    """``+preset=imitate`` is ``qbc``'s imitation term on every heuristic row (no Q-filter)."""
    from torchrl_sherpa.training.rundir import config_changes

    paper = make_config([])
    def changed(name):
        return {k: new for k, (_, new) in config_changes(paper, make_config([f"+preset={name}"])).items() if k != "preset"}
    assert changed("imitate") == {"bc.weight": 1.0, "bc.q_filter": False}
    assert changed("qbc") == {"bc.weight": 1.0}  # the filter is bc's default
    assert changed("layernorm_imitate") == {**changed("layernorm"), **changed("imitate"), "bc.decay_frames": 25000}
    assert changed("layernorm_imitate_short") == {**changed("layernorm_imitate"), "bc.decay_frames": 10000}


def test_the_cheaper_update_presets_change_one_field_each():
    """``half_batch`` is ``cheap`` without bf16; ``half_utd`` halves the updates per env step."""
    from torchrl_sherpa.training.rundir import config_changes

    paper = make_config([])
    def changed(name):
        return {k: new for k, (_, new) in config_changes(paper, make_config([f"+preset={name}"])).items() if k != "preset"}
    assert changed("half_batch") == {"replay_buffer.batch_size": 256}
    assert changed("cheap") == {**changed("half_batch"), "optim.autocast": "bf16"}
    assert changed("half_utd") == {"optim.utd_ratio": 0.5}
    assert changed("layernorm_half_utd") == {**changed("layernorm"), **changed("half_utd")}
    assert changed("horizon_half_utd") == {**changed("horizon"), **changed("half_utd")}
    assert changed("imitate_half_utd") == {**changed("imitate"), **changed("half_utd")}
    assert changed("running_norm") == {"network.obs_norm_running": True}


def test_soft_target_preset_is_half_utd_with_the_baselines_target_update():
    """``soft_target_half_utd`` ablates §V's hard copy every 128 steps: Polyak τ = 0.05 each step."""
    from torchrl_sherpa.training.rundir import config_changes

    paper = make_config([])
    assert paper.optim.target_update == "auto" and paper.optim.hard_update_interval == 128
    changed = {k: new for k, (_, new) in config_changes(paper, make_config(["+preset=soft_target_half_utd"])).items()
               if k != "preset"}
    assert changed == {"optim.target_update": "soft", "optim.utd_ratio": 0.5}
    assert paper.optim.tau == 0.05  # the soft step the HER baselines use


# -- end to end ------------------------------------------------------------------------------------

@pytest.mark.parametrize("overrides", [
    ["relay.switch_horizon=auto", "value.mc_bound=heuristic"],
    ["network.num_critics=3", "network.critic_layer_norm=true", "optim.autocast=bf16", "replay_buffer.batch_size=16"],
    ["her.split_relabel=actor", "value.mc_bound=all"],
    ["value.n_step=3", "value.mc_bound=heuristic"],
    ["value.target_clip=true", "phase_reward=true"],
])
def test_levers_run_end_to_end(tmp_path, overrides):
    summary = train(make_config([*TINY, *overrides]), tmp_path)
    assert summary["total_frames"] == 200 and summary["updates"] > 0
    if "her.split_relabel=actor" in overrides:  # D_RL holds 4 copies beside each real actor row
        sizes = summary["buffer_sizes"]
        assert sizes["d_rl"] >= 4 * (200 - sizes["d_h"] - 50) // 2
    assert summary["load_avg"] is None or summary["load_avg"] >= 0


def test_first_reach():
    assert first_reach({"frames": [0, 10, 20], "success": [0.0, 0.9, 1.0]}, 0.9) == 10



# -- a running input normaliser (network.obs_norm_running) ------------------------------------------

@pytest.mark.parametrize("method,extra", [("sherpa", []), ("td3_her", []), ("sherpa", ["collector.asynchronous=true"])])
def test_running_norm_merges_every_collected_row_into_the_actor_and_the_losss_critics(tmp_path, method, extra):
    from torchrl_sherpa.normalization import RunningNorm
    from torchrl_sherpa.training import build_run, make_config

    # asynchronous: the worker's batches are merged in the learner, whose actor the worker follows
    # (tests/test_collectors.py: the normaliser's buffers reach it with the weights)
    run = build_run(make_config([*TINY, f"method={method}", "+preset=running_norm", "logger.backend=none", *extra]),
                    tmp_path)
    norm = next(m for m in run.actor.modules() if isinstance(m, RunningNorm))
    base = run.extras["parts"].base_loss
    fitted = norm.mean.clone()
    assert int(norm.count) == run.extras["norm_frames"] > 0
    run.trainer.train()
    assert int(norm.count) == run.extras["norm_frames"] + 200  # every collected row, merged once
    assert not torch.allclose(norm.mean, fitted)
    # each stacked critic, the detached view SAC / TD3 cache of them, and the target critics (whose
    # buffers TorchRL's target updaters never copy; sherpa's hard update is not due within 100 updates)
    for name in ("qvalue_network_params", "_cached_detached_qvalue_params", "_cached_detach_qvalue_network_params",
                 "target_qvalue_network_params"):
        critic = getattr(base, name, None)
        if critic is not None:
            mean = critic.get(("module", "norm", "mean"))
            assert torch.equal(mean, norm.mean.expand_as(mean)), name
    if method == "td3_her":  # TD3's target actor too
        target = base.target_actor_network_params.get(("module", "0", "module", "0", "mean"))
        assert torch.equal(target, norm.mean), "target_actor_network_params"


def test_frozen_norm_is_the_default_and_running_norm_refuses_what_it_cannot_update(tmp_path):
    from torchrl_sherpa.normalization import RunningNorm
    from torchrl_sherpa.training import build_run, make_config
    from torchrl_sherpa.training.validation import validate_config

    run = build_run(make_config([*TINY, "logger.backend=none"]), tmp_path)
    norm = next(m for m in run.actor.modules() if isinstance(m, RunningNorm))
    run.trainer.train()
    assert int(norm.count) == run.extras["norm_frames"]  # fitted before training, frozen after
    for extra, says in ((["network.obs_norm=false"], "needs network.obs_norm=true"),
                        (["method=bc"], "fits its own normalisers")):
        with pytest.raises(ValueError, match=f"network.obs_norm_running=true .*{says}"):
            validate_config(make_config([*TINY, "network.obs_norm_running=true", *extra]))
