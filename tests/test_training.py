"""Loss, target updates, NaN guard, config validation and short real runs of the recipe."""

import copy
import json
import re
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_sherpa.envs import make_env
from torchrl_sherpa.training import (
    ConfigError,
    NonFiniteLossError,
    make_qvalue,
    make_sac_actor,
    make_sac_loss,
    make_optimizer,
    make_target_updater,
    train,
    validate_config,
)

ROOT = Path(__file__).resolve().parents[1]
CONFIG_DIR = str(ROOT / "recipes" / "config")


def cfg_with(*overrides):
    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        return compose("sherpa_sac", overrides=list(overrides))


TINY = [
    "env.task=FetchReach-v4",
    "collector.total_frames=200",
    "collector.frames_per_batch=10",
    "collector.learning_starts=100",
    "replay_buffer.batch_size=32",
    "replay_buffer.size=10000",  # tiny runs: no 1,000,000-row storage to allocate
    "network.hidden=[32,32]",
    "network.obs_norm_episodes=1",
    "eval.every_frames=100",
    "eval.episodes=2",
    "eval.num_envs=2",
    "checkpoint.every_frames=100",
    "logger.backend=csv",
    "progress_bar=false",
]


@pytest.fixture(scope="module")
def reach_loss():
    env = make_env("FetchReach-v4")
    return make_sac_loss(make_sac_actor(env, (16,)), make_qvalue(env, (16,)))


def _target_equals_source(loss):
    src = loss.qvalue_network_params.flatten_keys()
    tgt = loss.target_qvalue_network_params.flatten_keys()
    return all(torch.equal(src[k], tgt[k]) for k in src.keys())


def test_hard_update_period_is_128_gradient_steps(reach_loss):
    loss = reach_loss
    upd = make_target_updater(loss, "hard", 128)
    upd.init_()
    copies = []
    for step in range(1, 3 * 128 + 1):
        with torch.no_grad():  # a "gradient step" that moves every critic parameter
            for p in loss.qvalue_network_params.values(True, True):
                p.add_(0.01)
        upd.step()
        if _target_equals_source(loss):
            copies.append(step)
    assert copies == [128, 256, 384]


def test_soft_update_moves_by_tau(reach_loss):
    loss = reach_loss
    upd = make_target_updater(loss, "soft", tau=0.1)
    upd.init_()
    key = next(iter(loss.qvalue_network_params.flatten_keys().keys()))
    with torch.no_grad():
        loss.qvalue_network_params.flatten_keys()[key].add_(1.0)
    before = loss.target_qvalue_network_params.flatten_keys()[key].clone()
    upd.step()
    after = loss.target_qvalue_network_params.flatten_keys()[key]
    assert torch.allclose(after - before, torch.full_like(before, 0.1), atol=1e-5)
    with pytest.raises(ValueError):
        make_target_updater(loss, "polyak")


def test_fused_adam_is_the_default_and_matches_the_plain_update():
    env = make_env("FetchReach-v4")
    torch.manual_seed(0)
    loss = make_sac_loss(make_sac_actor(env, (16,)), make_qvalue(env, (16,)))
    fused_loss, plain_loss = loss, copy.deepcopy(loss)
    fused, plain = make_optimizer(fused_loss), make_optimizer(plain_loss, fused=False)
    assert fused.defaults["fused"] and not plain.defaults["fused"]
    batch = env.rollout(20, break_when_any_done=False)
    start = {k: v.clone() for k, v in loss.state_dict().items()}
    for _ in range(3):
        for lo, opt in ((fused_loss, fused), (plain_loss, plain)):
            torch.manual_seed(1)  # the same actor samples in both
            out = lo(batch.clone())
            (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
            opt.step()
            opt.zero_grad(set_to_none=True)
    a = fused_loss.state_dict()
    b = plain_loss.state_dict()
    for k, v in a.items():
        assert torch.allclose(v, b[k], atol=1e-5), k
    assert not torch.equal(a["log_alpha"], start["log_alpha"])  # both stepped
    critic = [k for k in a if k.startswith("qvalue_network_params")]
    assert critic and all(not torch.equal(a[k], start[k]) for k in critic)


@pytest.mark.parametrize(
    "override,match",
    [
        ("env.task=FetchFly-v0", "Known tasks"),
        ("heuristic.variant=mediocre", "Variants"),
        ("relay.num_segments=0", "num_segments"),
        ("relay.num_segments=51", "num_segments"),
        ("replay_buffer.batch_size=511", "even"),
        ("env.num_envs=3", "multiple of env.num_envs"),
        ("optim.fused=maybe", "optim.fused"),
        ("optim.target_update=sometimes", "optim.target_update"),
        ("herpa.prob=1.5", "herpa.prob"),
        ("logger.backend=nonesuch", r"logger\.backend='nonesuch': use one of csv, tensorboard, wandb, none"),
        ("heuristic.source=mine.py", r"heuristic\.source must look like 'path/to/file\.py:ClassName'"),
        ("heuristic.source=/nonexistent/mine.py:Mine", r"heuristic\.source: no file /nonexistent/mine\.py"),
        ("heuristic.source=no_such_package.h:Mine", r"no module 'no_such_package' can be imported here"),
    ],
)
def test_bad_config_is_refused_without_a_run_dir(tmp_path, override, match):
    cfg = cfg_with(*TINY, override)
    with pytest.raises(ConfigError, match=match):  # a ValueError too
        validate_config(cfg)
    run_dir = tmp_path / "run"
    with pytest.raises(ConfigError, match=match):
        train(cfg, run_dir)
    assert not run_dir.exists()


@pytest.mark.parametrize("module", ["config", "validation"])
def test_config_module_examples_run(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(f"torchrl_sherpa.training.{module}"),
                             optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 2 and result.failed == 0, result


def test_recipe_cli_refuses_a_bad_value_in_one_line(tmp_path):
    out = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "sherpa_sac.py"), *TINY, "relay.num_segments=0",
         f"hydra.run.dir={tmp_path}"], capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr[-3000:]
    assert "sherpa_sac: relay.num_segments=0 is out of range: it must be >= 1." in out.stderr
    assert not (tmp_path / "checkpoints").exists() and not (tmp_path / "summary.json").exists()


@pytest.mark.parametrize(
    "override,match",
    [
        # the typed schema: Hydra itself refuses these while composing, naming the field
        ("relay.num_segments=two", r"relay\.num_segments"),
        ("env.continue_on_success=maybe", r"env\.continue_on_success"),
        ("optim.lrr=0.1", r"optim\.lrr"),
        ("collector.total_frames=1.5", r"collector\.total_frames"),
        # the method config group names the registered methods
        ("method=ppo", r"method/ppo.*Available options in 'method'.*herpa.*sherpa"),
    ],
)
def test_the_schema_refuses_wrong_types_and_unknown_keys_at_compose(override, match):
    from hydra.errors import HydraException

    with pytest.raises(HydraException) as err:
        cfg_with(*TINY, override)
    chain, e = [], err.value
    while e is not None:  # Hydra wraps OmegaConf's error, which holds the full key
        chain.append(str(e))
        e = e.__cause__
    assert re.search(match, " ".join(chain), re.S), chain


def test_make_config_is_the_hydra_composed_config():
    from omegaconf import OmegaConf

    from torchrl_sherpa.training import make_config, method_names

    for method in method_names():
        composed = cfg_with(f"method={method}", "env.task=PandaPush-v3")
        made = make_config([f"method={method}", "env.task=PandaPush-v3"])
        assert OmegaConf.to_container(made) == {k: v for k, v in OmegaConf.to_container(composed).items()}, method


def test_tiny_run_writes_summary_logs_and_checkpoint(tmp_path):
    cfg = cfg_with(*TINY, "seed=3")
    summary = train(cfg, tmp_path)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == summary
    for key in ("task", "method", "seed", "total_frames", "eval_curve", "max_success", "auc", "wall_time_s"):
        assert key in summary
    assert summary["total_frames"] == 200
    assert 0 < summary["cpu_time_s"]  # the training process's CPU seconds, beside the wall seconds
    assert summary["stopped_at_success"] is None  # eval.stop_at_success=null: every frame is run
    assert summary["updates"] > 0  # at least one real SAC update happened
    assert summary["updates"] == 200 - 100 + 10  # one per frame from the batch where 100 are stored
    assert summary["eval_curve"]["frames"][0] == 0 and summary["eval_curve"]["frames"][-1] == 200
    sizes = summary["buffer_sizes"]
    assert sizes["d_h"] + sizes["d_rl"] == 200 and sizes["d_h"] > 0 and sizes["d_rl"] > 0
    assert list((tmp_path / "checkpoints").glob("ckpt_*"))
    assert list(tmp_path.rglob("eval/success.csv"))
    # the heuristic's milestones, checked on the actor's evaluation episodes (FetchReach: one)
    assert [p.name for p in tmp_path.rglob("eval/milestone/*.csv")] == ["gripper_at_goal.csv"]


def test_nan_guard_stops_with_a_clear_error(tmp_path):
    cfg = cfg_with(*TINY)
    from torchrl_sherpa.training import build_run

    run = build_run(cfg, tmp_path)
    with torch.no_grad():
        params = run.loss.qvalue_network_params.flatten_keys()
        params[next(k for k in params.keys() if k.endswith("weight"))].fill_(float("nan"))
    with pytest.raises(NonFiniteLossError, match="loss_qvalue"):
        run.trainer.train()


def test_nan_guard_skip_mode_counts_and_stops_when_most_updates_are_skipped(tmp_path):
    cfg = cfg_with(*TINY, "optim.on_nonfinite=skip", "optim.skip_window=50")
    from torchrl_sherpa.training import build_run

    run = build_run(cfg, tmp_path)
    with torch.no_grad():
        for p in run.loss.qvalue_network_params.values(True, True):
            p.fill_(float("nan"))
    with pytest.raises(NonFiniteLossError, match="50 of the last 50 updates"):
        run.trainer.train()  # every update is NaN: skipped and counted, then the run stops
    assert run.stepper.skipped == 50 and run.stepper.updates == 0


def test_recipe_cli_runs_and_prints_run_dir(tmp_path):
    env = dict(os.environ, WANDB_MODE="offline")
    out = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "sherpa_sac.py"), *TINY, "logger.backend=wandb",
         "+preset=fast", f"hydra.run.dir={tmp_path}"],
        capture_output=True, text=True, env=env, timeout=600, stdin=subprocess.DEVNULL,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"run directory: {tmp_path}" in out.stdout
    assert "sherpa@fast on FetchReach-v4 (seed 0): max success " in out.stdout  # the label, not the method
    assert (tmp_path / "summary.json").is_file()
    assert list((tmp_path / "wandb").glob("offline-run-*"))


@pytest.mark.slow
def test_sherpa_learns_fetch_reach_within_5000_steps(tmp_path):
    """The one real learning test: >= 90% eval success within 5,000 env steps.

    The run stops at its first evaluation at >= 90% (eval.stop_at_success): what the test asks
    is decided there, and the rest of the 5,000 steps would only cost CI time.
    """
    cfg = cfg_with(
        "env.task=FetchReach-v4", "collector.total_frames=5000", "eval.every_frames=500",
        "eval.stop_at_success=0.9", "logger.backend=none", "progress_bar=false", "seed=0",
    )
    summary = train(cfg, tmp_path)
    assert summary["total_frames"] <= 5000
    assert summary["max_success"] >= 90.0, summary["eval_curve"]
    # the stop came at the evaluation that first reached 90%, and only there
    frames, success = summary["eval_curve"]["frames"], summary["eval_curve"]["success"]
    assert success[-1] >= 0.9 and all(s < 0.9 for s in success[:-1]), summary["eval_curve"]
    assert summary["stopped_at_success"] == frames[-1] <= summary["total_frames"] < frames[-1] + 10
    # the AUC is over the 5,000-step budget (eq. 12's T_max), the stopped curve held at its last value
    from torchrl_sherpa.metrics import auc

    assert summary["total_frames"] < 5000 and summary["auc"] == pytest.approx(auc(frames, success, t_max=5000))


def test_eval_success_is_the_exact_ratio():
    from mocks import make_mock_env, reach_first

    from torchrl_sherpa.training.evaluation import evaluate_success

    policy = reach_first(19)  # moves to the goal in envs 0..18, stands still in env 19
    rate = evaluate_success(make_mock_env((20,), max_steps=20), policy, 20, 20)
    assert rate == 0.95 and rate >= 0.95  # 19/20, not float32's 0.949999988


def test_stop_at_success_completes_the_run_at_the_first_evaluation_that_reaches_it(tmp_path):
    # 0.0 is reached by the untrained actor's evaluation at frame 0: one batch, then a complete run
    summary = train(cfg_with(*TINY, "eval.stop_at_success=0.0"), tmp_path)
    assert summary["stopped_at_success"] == 0
    assert summary["eval_curve"]["frames"] == [0]
    assert summary["total_frames"] == 10  # the batch in flight is finished (frames_per_batch=10)
    assert (tmp_path / "summary.json").is_file() and (tmp_path / "checkpoints" / "ckpt_000000000010").is_dir()
    for bad in ("1.5", "-0.1"):
        with pytest.raises(ValueError, match="stop_at_success"):
            train(cfg_with(*TINY, f"eval.stop_at_success={bad}"), tmp_path / "bad")
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match="stop_at_success"):  # the schema: a float or null
        cfg_with(*TINY, "eval.stop_at_success=true")


def test_phase_reward_and_user_heuristic_runs(tmp_path):
    src = f"{ROOT}/examples/llm_reach_heuristic.py:LLMReachHeuristic"
    # store=all: keep the phase bonus entry in the buffers (by default they keep what the loss reads)
    cfg = cfg_with(*TINY, "phase_reward=true", f"heuristic.source={src}", "replay_buffer.store=all")
    from torchrl_sherpa.training import build_run

    run = build_run(cfg, tmp_path)
    run.trainer.train()
    stored = run.replay.heuristic_buffer[:]
    assert "phase_reward" in stored["next"].keys()
    # the training reward is the env reward plus the phase bonus, and the bonus was paid
    assert float(stored["next", "phase_reward"].sum()) > 0
    assert set((stored["next", "reward"] - stored["next", "phase_reward"]).unique().tolist()) <= {-1.0, 0.0}


def test_continue_on_success_changes_the_training_envs_only(tmp_path):
    from torchrl_sherpa.envs import ContinueOnSuccess
    from torchrl_sherpa.training import build_run

    def continues(env):
        return any(isinstance(t, ContinueOnSuccess) for t in env.transform.transforms)

    run = build_run(cfg_with(*TINY, "env.continue_on_success=true"), tmp_path / "on")
    assert continues(run.env) and not continues(run.eval_env)  # evaluation plays the task's rule
    assert not continues(build_run(cfg_with(*TINY), tmp_path / "off").env)  # the default


def test_inferior_variant_and_bad_source(tmp_path):
    cfg = cfg_with(*TINY, "heuristic.variant=inferior")
    from torchrl_sherpa.training import build_run

    assert build_run(cfg, tmp_path).heuristic.max_speed < 1.0
    bad = tmp_path / "bad.py"
    bad.write_text("import torch\nfrom torchrl_sherpa.heuristics import Heuristic\n"
                   "class B(Heuristic):\n    def act(self, o, g, c):\n        return torch.zeros(3)\n"
                   "    def conditions(self, o, g):\n        return torch.zeros(*o.shape[:-1], 0, dtype=torch.bool)\n")
    from torchrl_sherpa.heuristics import HeuristicValidationError

    with pytest.raises(HeuristicValidationError, match="shape"):
        build_run(cfg_with(*TINY, f"heuristic.source={bad}:B"), tmp_path / "r2")


def test_herpa_runs_with_stepwise_injection(tmp_path):
    from torchrl_sherpa import StepwiseInjectionPolicy
    from torchrl_sherpa.training import build_run

    cfg = cfg_with(*TINY, "method=herpa", "herpa.prob=0.25")
    run = build_run(cfg, tmp_path)
    assert isinstance(run.policy, StepwiseInjectionPolicy)
    run.trainer.train()
    assert run.stepper.updates > 0
    n_h, n = len(run.replay.heuristic_buffer), len(run.replay)
    assert n == 200 and abs(n_h / n - 0.25) < 0.1  # 200 Bernoulli(0.25) draws: sd ~0.03


def test_heuristic_method_writes_the_same_summary(tmp_path):
    summary = train(cfg_with(*TINY, "method=heuristic"), tmp_path)
    assert summary["method"] == "heuristic" and summary["updates"] == 0
    assert summary["stopped_at_success"] is None  # the learners' summary keys, with nothing stopped
    assert summary["max_success"] == summary["heuristic_success"] == 100.0  # FetchReach heuristic
    assert summary["auc"] == pytest.approx(100.0)
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


def test_tensorboard_logger_writes_event_files(tmp_path):
    train(cfg_with(*TINY, "logger.backend=tensorboard"), tmp_path)
    events = list(tmp_path.rglob("events.out.tfevents.*"))
    assert events and all(e.stat().st_size > 0 for e in events)


def test_asynchronous_collection_trains_with_the_same_routing_and_update_count(tmp_path):
    from torchrl.collectors import AsyncCollector

    from torchrl_sherpa.training import build_run

    # +PR and store=all: the worker's envs carry the phase reward, and its bonus reaches D_H
    cfg = cfg_with(*TINY, "collector.asynchronous=true", "phase_reward=true", "replay_buffer.store=all")
    run = build_run(cfg, tmp_path)
    assert isinstance(run.collector, AsyncCollector)
    run.trainer.train()
    assert run.trainer.collected_frames == 200 and run.stepper.updates == 200 - 100 + 10  # as the synchronous run
    sizes = run.replay.sizes()
    assert sizes["d_h"] + sizes["d_rl"] == 200 and sizes["d_h"] > 0 and sizes["d_rl"] > 0
    stored = run.replay.heuristic_buffer[:]
    assert (stored["relay_source"] == 1).all() and float(stored["next", "phase_reward"].sum()) > 0
    # a resume restores the learner, then the worker takes its weights at the iteration's start
    from torchrl_sherpa.training import CheckpointHook, restore_run

    path = CheckpointHook(run, 100, 2).save()
    again = build_run(cfg_with(*TINY, "collector.asynchronous=true", "phase_reward=true", "replay_buffer.store=all",
                               "collector.total_frames=300"), tmp_path, start_frames=200)
    restore_run(again, path)
    again.trainer.train()
    assert again.trainer.collected_frames == 300 and again.stepper.updates == run.stepper.updates + 100


def test_asynchronous_rlingua_worker_follows_the_learners_schedule(tmp_path):
    from torchrl_sherpa.training import build_run

    # the schedule advances in the learner (p: 1 -> 0 over the first 100 frames); the worker
    # reads it through the policy's buffer with the weights, one batch behind as they are
    cfg = cfg_with(*TINY, "method=rlingua", "collector.asynchronous=true", "rlingua.prob_start=1.0",
                   "rlingua.prob_end=0.0", "rlingua.decay_fraction=0.5")
    run = build_run(cfg, tmp_path)
    shares = []
    run.trainer.register_op("batch_process", lambda b: shares.append(float((b["relay_source"] == 1).float().mean())))
    run.trainer.train()
    assert len(shares) == 20 and run.policy.frames == 200 and float(run.policy.p) == 0.0
    assert shares[:2] == [1.0, 1.0]  # p = 1 until the learner has stepped past the first batch
    assert shares[12:] == [0.0] * 8  # batch i runs at p = 1 - (i - 1) / 10: 0 from batch 11
    assert 0.0 < sum(shares[2:11]) < 9.0  # and in between it decays


def test_heuristic_check_reads_a_workers_batch():
    from tensordict import TensorDict

    from mocks import ConstantPolicy
    from torchrl_sherpa.relay import HeuristicOutputError, RelayPolicy
    from torchrl_sherpa.training.hooks import HeuristicCheck

    check = HeuristicCheck(RelayPolicy(ConstantPolicy(1.0), ConstantPolicy(-1.0), 2, max_episode_steps=4), remote=True)
    action = torch.zeros(4, 3)
    action[0] = float("nan")  # the actor's row: not the heuristic's fault
    source = torch.tensor([[0], [1], [1], [0]])
    check(TensorDict({"action": action, "relay_source": source}, [4]))
    action[2, 1] = float("inf")
    with pytest.raises(HeuristicOutputError, match="on 1 step"):
        check(TensorDict({"action": action, "relay_source": source}, [4]))
