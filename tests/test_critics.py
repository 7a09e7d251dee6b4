"""The critics' values against the return range: :mod:`torchrl_sherpa.critics` and the
:class:`~torchrl_sherpa.training.observers.CriticRange` hook a run logs them with."""

from __future__ import annotations

import logging
from types import SimpleNamespace

import pytest
import torch

from torchrl_sherpa.critics import critic_values, range_stats
from torchrl_sherpa.envs import make_env
from torchrl_sherpa.relay import ACTOR, HEURISTIC
from torchrl_sherpa.training import build_run, make_config
from torchrl_sherpa.training.factories import make_qvalue, make_sac_actor, make_sac_loss
from torchrl_sherpa.training.observers import CriticRange
from torchrl_sherpa.training.trainer import restore_run


@pytest.fixture(scope="module")
def env():
    e = make_env("FetchReach-v4", seed=0)
    yield e
    e.close()


def constant_critics(env, values: tuple[float, ...]):
    """A SAC loss whose k-th critic outputs ``values[k]`` everywhere (last layer: zero weights, that bias)."""
    loss = make_sac_loss(make_sac_actor(env, (16,)), make_qvalue(env, (16,)))
    params = loss.qvalue_network_params
    last = [k for k in params.keys(True, True) if k[-1] == "bias"][-1]
    weight = last[:-1] + ("weight",)
    with torch.no_grad():
        params.get(weight).zero_()
        params.get(last).copy_(torch.tensor(values).reshape(-1, 1))
    return loss


def test_range_stats_counts_values_past_each_edge_and_far_outside():
    s = range_stats(torch.tensor([-31.0, -21.0, -10.0, 0.5, 9.0, 11.0]), -20.0, 0.0)
    assert s["q_min"] == -31.0 and s["q_max"] == 11.0 and s["q_mean"] == pytest.approx(-41.5 / 6)
    assert s["share_below"] == pytest.approx(2 / 6) and s["share_above"] == pytest.approx(3 / 6)
    assert s["share_outside"] == pytest.approx(2 / 6)  # -31 and 11: more than 10 past an edge
    assert range_stats(torch.tensor([-5.0, float("nan"), float("inf"), -1.0]), -20.0, 0.0)["share_outside"] == 0.5
    with pytest.raises(ValueError, match="low < high"):
        range_stats(torch.zeros(3), 0.0, 0.0)


def test_critic_values_gives_each_critic_its_own_row(env):
    loss = constant_critics(env, (7.0, -3.0))
    q = critic_values(loss, env.rollout(5))
    assert q.shape == (2, 5)
    assert torch.allclose(q[0], torch.full((5,), 7.0)) and torch.allclose(q[1], torch.full((5,), -3.0))
    assert not q.requires_grad and q.grad_fn is None


def _hooked(monitor: CriticRange) -> dict:
    ops: dict = {}
    trainer = SimpleNamespace(register_op=lambda name, op: ops.setdefault(name, []).append(op), collected_frames=0)
    monitor.register(trainer)
    return {"trainer": trainer, "keep": ops["post_optim_log"][0], "log": ops["post_steps_log"][0]}


class _Logger:
    def __init__(self):
        self.scalars: dict[str, list] = {}

    def log_scalar(self, name, value, step=None):
        self.scalars.setdefault(name, []).append((step, value))


def test_a_critic_in_range_is_logged_and_not_flagged(env, caplog):
    logger = _Logger()
    monitor = CriticRange(constant_critics(env, (-5.0, -6.0)), -20.0, 0.0, every_frames=100, logger=logger)
    hook = _hooked(monitor)
    rows = env.rollout(4)
    rows.set("relay_source", torch.tensor([HEURISTIC, HEURISTIC, ACTOR, ACTOR]).reshape(4, 1))
    hook["trainer"].collected_frames = 100
    with caplog.at_level(logging.WARNING):
        hook["keep"](rows)
        hook["log"](None)
    assert logger.scalars["critic/q_mean"] == [(100, pytest.approx(-5.5))]
    assert logger.scalars["critic/q_mean_heuristic"] == [(100, pytest.approx(-5.5))]
    assert logger.scalars["critic/share_outside"] == [(100, 0.0)]
    assert monitor.first_outside is None and "diverged" not in caplog.text


def _play(monitor: CriticRange, frames_list, rows) -> None:
    hook = _hooked(monitor)
    for frames in frames_list:
        hook["trainer"].collected_frames = frames
        hook["keep"](rows)
        hook["log"](None)


def test_a_critic_far_past_the_range_is_flagged_once_with_the_frame_it_left(env, caplog):
    logger = _Logger()
    monitor = CriticRange(constant_critics(env, (-5.0, 400.0)), -20.0, 0.0, every_frames=100, logger=logger,
                          patience_frames=200)
    with caplog.at_level(logging.WARNING):
        _play(monitor, (50, 100, 150, 200, 300, 400, 500), env.rollout(4))
    # measured at 50 (the first batch), then once every 100 frames
    assert [f for f, _ in logger.scalars["critic/share_outside"]] == [50, 150, 300, 400, 500]
    assert logger.scalars["critic/share_outside"][0][1] == pytest.approx(0.5)  # one critic of two
    assert monitor.first_outside == 50  # outside since 50, for 250 >= 200 frames at 300
    assert caplog.text.count("diverged") == 1 and "frames 50-300" in caplog.text
    assert "value.target_clip=true" in caplog.text


def test_a_spell_outside_shorter_than_the_patience_is_not_flagged(env, caplog):
    outside, inside = constant_critics(env, (-5.0, 400.0)), constant_critics(env, (-5.0, -6.0))
    monitor = CriticRange(outside, -20.0, 0.0, every_frames=100, patience_frames=200)
    rows = env.rollout(4)
    with caplog.at_level(logging.WARNING):
        _play(monitor, (100, 200), rows)  # outside for 100 frames: under the patience
        assert monitor.outside_since == 100
        monitor.loss = inside
        _play(monitor, (300,), rows)  # back inside: the spell ends
        assert monitor.outside_since is None
        monitor.loss = outside
        _play(monitor, (400, 500), rows)  # a new spell, 100 frames so far
    assert monitor.first_outside is None and "diverged" not in caplog.text
    assert monitor.outside_since == 400


def test_non_finite_critics_count_as_outside(env, caplog):
    monitor = CriticRange(constant_critics(env, (float("nan"), -5.0)), -20.0, 0.0, every_frames=100, patience_frames=0)
    with caplog.at_level(logging.WARNING):
        _play(monitor, (100,), env.rollout(4))
    assert monitor.first_outside == 100 and "diverged" in caplog.text


def test_no_measurement_without_an_update_batch(env):
    logger = _Logger()
    hook = _hooked(CriticRange(constant_critics(env, (0.0, 0.0)), -20.0, 0.0, every_frames=10, logger=logger))
    hook["trainer"].collected_frames = 1000
    hook["log"](None)  # warm-up: no update has run
    assert logger.scalars == {}


def test_bad_range_or_share_is_refused(env):
    loss = constant_critics(env, (0.0, 0.0))
    with pytest.raises(ValueError, match=r"low < high, got \[0.0, -20.0\]"):
        CriticRange(loss, 0.0, -20.0, every_frames=10)
    with pytest.raises(ValueError, match=r"warn_share must lie in \[0, 1\), got 1.5"):
        CriticRange(loss, -20.0, 0.0, every_frames=10, warn_share=1.5)
    with pytest.raises(ValueError, match="patience_frames must be >= 0, got -1"):
        CriticRange(loss, -20.0, 0.0, every_frames=10, patience_frames=-1)


TINY = [
    "env.task=FetchReach-v4", "collector.total_frames=200", "collector.frames_per_batch=10",
    "collector.learning_starts=100", "replay_buffer.batch_size=32", "replay_buffer.size=10000",
    "network.hidden=[32,32]", "network.obs_norm_episodes=1", "eval.every_frames=100", "eval.episodes=2",
    "eval.num_envs=2", "checkpoint.every_frames=100", "logger.backend=none", "progress_bar=false",
]


def test_a_run_keeps_the_frame_its_critic_left_across_a_checkpoint(tmp_path):
    run = build_run(make_config(TINY), tmp_path / "a")
    assert run.extras["critics"] is not None and run.extras["critics"].first_outside is None
    run.extras["critics"].first_outside = 1234
    path = run.state.save(tmp_path / "a" / "checkpoints", frames=100)
    again = build_run(make_config(TINY), tmp_path / "b", start_frames=100)
    restore_run(again, path)
    assert again.extras["critics"].first_outside == 1234


@pytest.mark.parametrize("method,overrides,monitored", [
    ("sherpa", [], True), ("td3_her", [], True), ("sherpa", ["phase_reward=true"], True),
    ("gail", [], False),  # its critics learn the discriminator's rewards, not the env's range
    ("sherpa", ["optim.gamma=1.0"], False),  # no finite range
])
def test_which_runs_get_a_monitor(env, method, overrides, monitored):
    from torchrl_sherpa.training import get_method
    from torchrl_sherpa.training.observers import attach_observers

    cfg = make_config([*TINY, f"method={method}", *overrides])
    parts = SimpleNamespace(base_loss=constant_critics(env, (0.0, 0.0)), replay=None, actor=None)
    ops: dict = {}
    trainer = SimpleNamespace(register_op=lambda name, op: ops.setdefault(name, []).append(op))
    got = attach_observers(trainer, cfg, get_method(method), parts, None, None, None, None)
    assert (got is not None) == monitored
    assert ("post_optim_log" in ops) == monitored
    if got is not None:
        assert (got.low, got.high) == ((-20.0, 20.0) if overrides else (-20.0, 0.0))


@pytest.mark.parametrize("overrides,num_critics", [
    (["method=td3_her"], 2),  # TD3Loss
    (["network.num_critics=3"], 3),  # REDQLoss's ensemble
    ([], 2),  # the default (fused) SAC loss
])
def test_the_monitor_reads_every_critic_of_each_loss_kind(tmp_path, overrides, num_critics):
    run = build_run(make_config([*TINY, *overrides]), tmp_path / "run")
    monitor = run.extras["critics"]
    rows = run.env.rollout(3)
    q = critic_values(monitor.loss, rows)
    assert q.shape == (num_critics, 3) and bool(torch.isfinite(q).all())
    stats = monitor.measure(rows)
    assert stats["q_min"] == pytest.approx(float(q.min())) and stats["q_max"] == pytest.approx(float(q.max()))
    run.collector.shutdown()
