"""Checkpoints, resume after SIGKILL, SIGTERM stop, skip of finished runs, bad checkpoints."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from test_training import ROOT, TINY, cfg_with

from torchrl_sherpa.checkpoint import CheckpointError, list_checkpoints, load_checkpoint, save_checkpoint
from torchrl_sherpa.training import build_run, restore_run, train

LONG = [a for a in TINY if not a.startswith(("collector.total_frames", "checkpoint.every_frames", "eval.every_frames"))]
LONG += ["collector.total_frames=600", "checkpoint.every_frames=100", "eval.every_frames=200", "checkpoint.keep=3"]


def sigint_default() -> None:
    """``preexec_fn``: the child starts with SIGINT at its default action, so Python turns it into
    KeyboardInterrupt. A shell without job control starts background jobs (``cmd &``) with
    SIGINT ignored, and a child inherits that: a test run so would see its Ctrl-C ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def launch(run_dir, *extra):
    env = dict(os.environ, WANDB_MODE="offline", PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, str(ROOT / "recipes" / "sherpa_sac.py"), *LONG, f"hydra.run.dir={run_dir}", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, stdin=subprocess.DEVNULL,
        preexec_fn=sigint_default,
    )


def wait_for_checkpoint(run_dir, proc, timeout=300):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if list_checkpoints(Path(run_dir) / "checkpoints"):
            return
        if proc.poll() is not None:
            raise AssertionError(f"run ended before its first checkpoint: {proc.stderr.read()[-2000:]}")
        time.sleep(0.2)
    raise AssertionError("no checkpoint in time")


def test_sigkill_then_resume_continues_counters_and_buffers(tmp_path):
    proc = launch(tmp_path)
    wait_for_checkpoint(tmp_path, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    ckpt = list_checkpoints(tmp_path / "checkpoints")[-1]
    saved = load_checkpoint(ckpt)
    assert 100 <= saved["frames"] < 600
    assert not (tmp_path / "summary.json").exists()
    # the buffers come back holding exactly what they held
    cfg = cfg_with(*LONG, f"resume={tmp_path}")
    run = build_run(cfg, tmp_path, start_frames=saved["frames"])
    restore_run(run, ckpt)
    assert len(run.replay) == saved["parts"]["replay"]["routed_frames"] == saved["frames"]
    assert run.trainer.collected_frames == saved["frames"]
    # and the resumed run finishes the same run
    summary = train(cfg_with(*LONG, f"resume={tmp_path}"), tmp_path / "ignored")
    assert summary["total_frames"] == 600
    assert summary["resumed_from"] == str(ckpt)
    frames = summary["eval_curve"]["frames"]
    assert frames[0] == 0 and frames == sorted(frames) and frames[-1] == 600  # the curve continues
    assert summary["buffer_sizes"]["d_h"] + summary["buffer_sizes"]["d_rl"] == 600
    assert not (tmp_path / "ignored").exists()


def test_sigterm_writes_a_checkpoint_and_says_how_to_resume(tmp_path):
    proc = launch(tmp_path)
    wait_for_checkpoint(tmp_path, proc)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 143, err[-2000:]  # 128 + SIGTERM, the shell's convention
    assert "SIGTERM" in err and f"python recipes/sherpa_sac.py resume={tmp_path}" in err
    last = load_checkpoint(list_checkpoints(tmp_path / "checkpoints")[-1])
    assert last["frames"] < 600 and not (tmp_path / "summary.json").exists()


def test_finished_run_returns_at_once(tmp_path):
    from torchrl_sherpa.training import RunDir, RunSummary

    done = RunSummary.from_curve([0, 100], [0.5, 1.0], task="FetchReach-v4", method="sherpa", label="sherpa",
                                 variant="superior", seed=0)
    RunDir(tmp_path).write_summary(done)
    t0 = time.time()
    assert train(cfg_with(*TINY), tmp_path) == done.to_dict()
    assert time.time() - t0 < 5
    # a summary.json that is no summary is named, with the way out
    (tmp_path / "summary.json").write_text(json.dumps({"done": True}))
    with pytest.raises(ValueError, match=r"summary\.json.*lacks task.*force=true"):
        train(cfg_with(*TINY), tmp_path)


def test_truncated_checkpoint_gives_a_clear_error(tmp_path):
    p = save_checkpoint(tmp_path, 10, {"x": torch.ones(100)})
    data = (p / "state.pt").read_bytes()
    (p / "state.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_checkpoint(p)
    with pytest.raises(CheckpointError, match="No checkpoint"):
        load_checkpoint(tmp_path / "nothing")


def test_checkpoint_from_another_task_or_version_is_refused(tmp_path):
    p = save_checkpoint(tmp_path / "checkpoints", 100, {"task": "FetchPush-v4", "method": "sherpa", "frames": 100})
    with pytest.raises(CheckpointError, match="task='FetchPush-v4'"):
        train(cfg_with(*TINY, f"resume={tmp_path}"), tmp_path)
    state = torch.load(p / "state.pt", weights_only=False)
    state["format_version"] = 999
    torch.save(state, p / "state.pt")
    with pytest.raises(CheckpointError, match="version"):
        load_checkpoint(p)


def test_keep_last_k_and_atomic_names(tmp_path):
    for f in (10, 20, 30, 40):
        save_checkpoint(tmp_path, f, {"f": f}, keep=2)
    names = [p.name for p in list_checkpoints(tmp_path)]
    assert names == ["ckpt_000000000030", "ckpt_000000000040"]
    assert not list(tmp_path.glob("*.tmp"))


def test_wandb_without_a_key_falls_back_to_offline_and_says_so(tmp_path, monkeypatch, caplog):
    from torchrl_sherpa.training import make_logger

    for var in ("WANDB_API_KEY", "WANDB_MODE"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.netrc
    monkeypatch.setenv("NETRC", str(tmp_path / "none"))
    with caplog.at_level("WARNING"):
        logger = make_logger("wandb", str(tmp_path), "t")
    try:
        assert logger.offline
        assert "no API key" in caplog.text and "offline" in caplog.text
        logger.log_scalar("x", 1.0, step=1)
    finally:
        logger.experiment.finish()
    assert list((tmp_path / "wandb").glob("offline-run-*"))
    with pytest.raises(ValueError, match="backend"):
        make_logger("mlflow2", str(tmp_path), "t")


def test_checkpoint_with_an_empty_buffer_round_trips(tmp_path):
    """D_H stays empty when the heuristic never acts (herpa.prob=0); the checkpoint still works."""
    from torchrl_sherpa.training import CheckpointHook

    cfg = cfg_with(*TINY, "method=herpa", "herpa.prob=0.0")
    run = build_run(cfg, tmp_path)
    run.trainer.train()
    assert len(run.replay.heuristic_buffer) == 0 and len(run.replay.actor_buffer) == 200
    path = CheckpointHook(run, 100, 2).save()
    assert load_checkpoint(path)["empty_buffers"] == ["d_h"]
    # only the 200 stored rows are written, not the 1,000,000-row preallocated storage
    size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    assert size < 5_000_000, size
    again = build_run(cfg, tmp_path, start_frames=200)
    restore_run(again, path)
    assert len(again.replay.heuristic_buffer) == 0
    torch.testing.assert_close(again.replay.actor_buffer[:]["observation_goal"], run.replay.actor_buffer[:]["observation_goal"])


def test_resumed_run_evaluates_on_the_same_frames(tmp_path):
    """Checkpoints are written after that frame's evaluation: a resume does not shift the curve."""
    cfg = cfg_with(*LONG[:-1], "checkpoint.keep=10", "collector.total_frames=400")
    full = train(cfg, tmp_path / "full")
    ckpts = list_checkpoints(tmp_path / "full" / "checkpoints")
    first = [p for p in ckpts if p.name.endswith("000000000200")]
    assert first, [p.name for p in ckpts]
    assert [f for f, _ in load_checkpoint(first[0])["parts"]["eval"]["curve"]] == [0, 200]
    # resume a copy of the run from its frame-200 checkpoint
    import shutil

    part = tmp_path / "part"
    (part / "checkpoints").mkdir(parents=True)
    shutil.copytree(first[0], part / "checkpoints" / first[0].name)
    resumed = train(cfg_with(*LONG[:-1], "collector.total_frames=400", f"resume={part}"), part)
    assert resumed["eval_curve"]["frames"] == full["eval_curve"]["frames"] == [0, 200, 400]
    # the time spent evaluating and checkpointing is summed over the legs, as the wall time
    saved = load_checkpoint(first[0])
    assert resumed["eval_time_s"] > saved["parts"]["eval"]["seconds"] > 0
    assert resumed["checkpoint_time_s"] > saved["checkpoint_time_s"] > 0


def test_an_in_run_evaluation_plays_the_same_episodes_after_a_resume(monkeypatch):
    """A resume builds a fresh eval env: unseeded, its evaluation at frame F would play the
    episodes of frame 0; seeded from (seed, F), it plays those the uninterrupted run plays."""
    from types import SimpleNamespace

    from torchrl_sherpa.envs import make_env
    import torchrl_sherpa.training.hooks as hooks

    goals = []

    def record(env, *args, **kwargs):  # the first goals each evaluation meets
        goals.append(env.reset()["desired_goal"].clone())
        return SimpleNamespace(success=0.0, milestones_reached=None)

    monkeypatch.setattr(hooks, "evaluate", record)

    def hook(seed):
        return hooks.EvalHook(make_env("FetchReach-v4", num_envs=2, seed=10_000), None, 100, 2, 50, seed=seed)

    for seed, same in ((10_000, True), (None, False)):
        goals.clear()
        uninterrupted = hook(seed)
        uninterrupted.evaluate(0)
        uninterrupted.evaluate(100)
        hook(seed).evaluate(100)  # the resumed run's first evaluation, on a fresh env
        assert torch.equal(goals[1], goals[2]) is same
        assert not torch.equal(goals[0], goals[1])
