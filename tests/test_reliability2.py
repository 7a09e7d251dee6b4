"""Reliability, round two: resume from the run's own config, checkpoint fallback, the run
directory lock, declared ranges, a heuristic that turns NaN at run time, skipped updates, W&B
without a network, double Ctrl-C, report inputs of the wrong shape, a full disk."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from test_reliability import launch, sigint_default, wait_for_checkpoint
from test_training import ROOT, TINY

from torchrl_sherpa.checkpoint import CheckpointError, list_checkpoints, load_checkpoint
from torchrl_sherpa.relay import HeuristicOutputError
from torchrl_sherpa.training import (
    GuardedOptimizationStepper,
    NonFiniteLossError,
    RunDir,
    RunSummary,
    evaluate_heuristic,
    make_config,
    train,
    validate_config,
)
from torchrl_sherpa.training.signals import GracefulStop
from torchrl_sherpa.training.resume import ResumeRefused
from torchrl_sherpa.training.rundir import RunDirLocked

RECIPE = str(ROOT / "recipes" / "sherpa_sac.py")
SHORT = [a for a in TINY if not a.startswith(("collector.total_frames", "checkpoint.keep"))]
SHORT += ["collector.total_frames=300", "checkpoint.keep=10"]


def recipe(*args, timeout=300, env=None, cwd=None):
    env = dict(os.environ, WANDB_MODE="offline", **(env or {}))
    return subprocess.run([sys.executable, RECIPE, *args], capture_output=True, text=True, timeout=timeout,
                          env=env, stdin=subprocess.DEVNULL, cwd=cwd)


@pytest.fixture
def stopped_run(tmp_path):
    """A FetchReach run of 300 frames, cut back to its frame-200 checkpoint (as if stopped there)."""
    train(make_config(SHORT), tmp_path)
    (tmp_path / "summary.json").unlink()
    ckpts = list_checkpoints(tmp_path / "checkpoints")
    assert [p.name[-3:] for p in ckpts] == ["100", "200", "300"]
    import shutil

    shutil.rmtree(ckpts[-1])
    return tmp_path


# 1. resume reads the run's own config -------------------------------------------------------------

def test_resume_with_only_the_run_dir_continues_as_configured(stopped_run, tmp_path_factory):
    before = (stopped_run / "config.yaml").read_text()
    elsewhere = tmp_path_factory.mktemp("cwd")
    out = recipe(f"resume={stopped_run}", cwd=elsewhere)  # the defaults say FetchPush-v4, 50,000 frames
    assert out.returncode == 0, out.stderr[-3000:]
    # Hydra's log and record go to the resumed run, not to the defaults' label path under the cwd
    assert list(elsewhere.iterdir()) == []
    assert "resuming" in (stopped_run / "sherpa_sac.log").read_text()
    assert (stopped_run / ".hydra" / "resume-1" / "overrides.yaml").read_text().strip() == f"- resume={stopped_run}"
    s = RunDir(stopped_run).read_summary()
    assert s.task == "FetchReach-v4" and s.total_frames == 300 and s.eval_curve["frames"] == [0, 100, 200, 300]
    assert s.resumed_from.endswith("ckpt_000000000200")
    assert (stopped_run / "config.yaml").read_text() == before
    assert f"run directory: {stopped_run}" in out.stdout


def test_resume_refuses_changed_keys_listing_each(stopped_run):
    cfg = make_config([*SHORT, f"resume={stopped_run}", "seed=1", "optim.gamma=0.9"])
    with pytest.raises(ResumeRefused, match=r"seed: 0 -> 1; optim\.gamma: 0\.95 -> 0\.9"):
        train(cfg, stopped_run, overrides=[f"resume={stopped_run}", "seed=1", "optim.gamma=0.9"])
    # a changed network is refused before anything is built, not by a tensordict error
    cfg = make_config([*SHORT, f"resume={stopped_run}", "network.hidden=[64]"])
    with pytest.raises(ResumeRefused, match=r"network\.hidden: \[32, 32\] -> \[64\]"):
        train(cfg, stopped_run, overrides=[f"resume={stopped_run}", "network.hidden=[64]"])
    assert not list(stopped_run.glob("config.resume-*"))
    # a start without resume= would lose the trained state: refused, naming both ways on
    with pytest.raises(CheckpointError, match=r"holds a run .* resume=.* force=true"):
        train(make_config(SHORT), stopped_run)


def test_a_safe_change_is_applied_and_recorded(stopped_run):
    cfg = make_config([*SHORT, f"resume={stopped_run}", "collector.total_frames=400"])
    summary = train(cfg, stopped_run, overrides=[f"resume={stopped_run}", "collector.total_frames=400"])
    assert summary["total_frames"] == 400
    assert OmegaConf.load(stopped_run / "config.resume-1.yaml").collector.total_frames == 400
    first_leg = load_checkpoint(list_checkpoints(stopped_run / "checkpoints")[0])
    assert summary["wall_time_s"] > first_leg["wall_time_s"]
    assert summary["cpu_time_s"] > first_leg["cpu_time_s"] > 0  # both clocks add the legs


def test_a_resume_from_a_checkpoint_without_a_cpu_count_leaves_it_unknown(stopped_run):
    # a checkpoint written before cpu_time_s existed: the summary says None, not a part-sum
    import torch

    state_file = list_checkpoints(stopped_run / "checkpoints")[-1] / "state.pt"
    state = torch.load(state_file, map_location="cpu", weights_only=False)
    del state["cpu_time_s"]
    torch.save(state, state_file)
    summary = train(make_config([*SHORT, f"resume={stopped_run}"]), stopped_run, overrides=[f"resume={stopped_run}"])
    assert summary["total_frames"] == 300 and summary["cpu_time_s"] is None


def test_a_finished_run_goes_on_when_a_resume_asks_for_more_frames(tmp_path):
    """``resume=<run> collector.total_frames=<more>`` extends a finished run from its last
    checkpoint (the old summary kept beside); the same budget, or none given, returns it."""
    first = train(make_config(SHORT), tmp_path)
    assert first["total_frames"] == 300
    same = [f"resume={tmp_path}", "collector.total_frames=300"]
    assert train(make_config([*SHORT, *same]), tmp_path, overrides=same) == first
    # no budget on the command line: the default (50,000) is not a request to go on
    assert train(make_config([f"resume={tmp_path}"]), tmp_path, overrides=[f"resume={tmp_path}"]) == first
    more = [f"resume={tmp_path}", "collector.total_frames=500"]
    summary = train(make_config([*SHORT, *more]), tmp_path, overrides=more)
    assert summary["total_frames"] == 500 and summary["resumed_from"].endswith("ckpt_000000000300")
    assert summary["eval_curve"]["frames"] == [0, 100, 200, 300, 400, 500]
    assert summary["eval_curve"]["success"][:4] == first["eval_curve"]["success"]
    assert json.loads((tmp_path / "summary_300frames.json").read_text())["total_frames"] == 300
    assert RunDir(tmp_path).read_summary().total_frames == 500


# 4. a corrupt newest checkpoint, an explicit one, a stray .tmp ------------------------------------

@pytest.mark.parametrize("what", ["state", "buffer"])
def test_a_corrupt_newest_checkpoint_falls_back_to_the_one_before(stopped_run, what, caplog):
    newest = list_checkpoints(stopped_run / "checkpoints")[-1]
    bad = newest / "state.pt" if what == "state" else newest / "d_rl" / "buffer.pt"
    bad.write_bytes(bad.read_bytes()[: 200])
    (stopped_run / "checkpoints" / "ckpt_000000000250.tmp").mkdir()  # a write cut off
    with caplog.at_level("WARNING"):
        summary = train(make_config([*SHORT, "resume=auto"]), stopped_run)
    assert summary["resumed_from"].endswith("ckpt_000000000100") and summary["total_frames"] == 300
    assert str(bad) in caplog.text and "ckpt_000000000250.tmp" in caplog.text
    assert not list((stopped_run / "checkpoints").glob("*.tmp"))


def test_resume_names_a_checkpoint_explicitly(stopped_run):
    first = list_checkpoints(stopped_run / "checkpoints")[0]
    summary = train(make_config([*SHORT, f"resume={first}"]), stopped_run / "ignored")
    assert summary["resumed_from"] == str(first) and summary["eval_curve"]["frames"] == [0, 100, 200, 300]
    # the abandoned timeline's newer checkpoint is set aside, never resumed by resume=auto later
    assert [p.name for p in (stopped_run / "checkpoints" / "set_aside").iterdir()] == ["ckpt_000000000200"]
    assert [p.name[-3:] for p in list_checkpoints(stopped_run / "checkpoints")] == ["100", "200", "300"]
    assert load_checkpoint(list_checkpoints(stopped_run / "checkpoints")[1])["frames"] == 200


def test_a_refused_resume_leaves_a_finished_run_as_it_was(tmp_path):
    train(make_config(SHORT), tmp_path)
    asked = [f"resume={tmp_path}", "collector.total_frames=500", "optim.lr=0.01"]
    with pytest.raises(ResumeRefused, match="optim.lr"):
        train(make_config([*SHORT, *asked]), tmp_path, overrides=asked)
    assert RunDir(tmp_path).read_summary().total_frames == 300  # still finished, still reported
    assert not list(tmp_path.glob("summary_*frames.json"))


def test_force_starts_over_without_the_earlier_runs_outputs(tmp_path, monkeypatch):
    import torchrl_sherpa.training.trainer as trainer_module

    train(make_config(SHORT), tmp_path)
    (tmp_path / "eval_300frames_4ep_seed0.json").write_text("{}")
    scalars = list(tmp_path.glob("*/scalars"))
    assert scalars and (tmp_path / "summary.json").is_file()

    def cut_off(*args, **kwargs):  # the new run dies before it writes anything
        raise RuntimeError("cut off")

    monkeypatch.setattr(trainer_module, "_run", cut_off)
    with pytest.raises(RuntimeError, match="cut off"):
        train(make_config([*SHORT, "force=true", "optim.lr=0.01"]), tmp_path)
    # no old summary beside the new config: resume=auto would have returned it as the new run's
    assert not (tmp_path / "summary.json").exists() and not list(tmp_path.glob("eval_*.json"))
    assert not (tmp_path / "checkpoints").exists() and not any(d.exists() for d in scalars)
    assert RunDir(tmp_path).read_config().optim.lr == 0.01


def test_a_resume_that_sets_a_key_back_is_recorded(tmp_path):
    rd = RunDir(tmp_path)
    cfg = make_config(SHORT)
    rd.write_config(cfg, fresh=True)
    rd.write_config(OmegaConf.merge(cfg, {"collector": {"total_frames": 1000}}))
    rd.write_config(OmegaConf.merge(cfg, {"collector": {"total_frames": 300}}))
    assert sorted(p.name for p in tmp_path.glob("config.resume-*.yaml")) == ["config.resume-1.yaml", "config.resume-2.yaml"]
    assert rd.current_config().collector.total_frames == 300
    rd.write_config(OmegaConf.merge(cfg, {"collector": {"total_frames": 300}}))  # nothing new: nothing written
    assert len(list(tmp_path.glob("config.resume-*.yaml"))) == 2


def test_a_checkpoint_holds_the_trainers_counters_and_the_critic_monitor(stopped_run):
    from torchrl_sherpa.training import build_run, restore_run

    ckpt = list_checkpoints(stopped_run / "checkpoints")[-1]
    state = load_checkpoint(ckpt)
    saved = state["parts"]["trainer"]
    assert saved["_optim_count"] > 0 and "_last_log" in saved  # when each scalar was last logged
    assert set(state["parts"]["critics"]) == {"next_frames", "outside_since", "first_outside"}
    run = build_run(make_config([*SHORT, f"resume={stopped_run}"]), stopped_run, start_frames=200)
    restore_run(run, ckpt)
    assert run.trainer._optim_count == saved["_optim_count"] and run.trainer._last_log == saved["_last_log"]
    assert run.extras["critics"].next_frames == state["parts"]["critics"]["next_frames"] > 0
    # a checkpoint written before these parts were saved still restores
    del state["parts"]["trainer"], state["parts"]["critics"]
    torch.save(state, ckpt / "state.pt")
    fresh = build_run(make_config([*SHORT, f"resume={stopped_run}"]), stopped_run, start_frames=200)
    restore_run(fresh, ckpt)
    assert fresh.trainer.collected_frames == 200


def test_a_cuda_runs_rng_state_restores_on_a_machine_without_cuda(caplog, monkeypatch):
    from torchrl_sherpa.training.state import _GlobalRNG

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)  # a machine without CUDA, here or on a GPU host
    torch.manual_seed(0)
    state = {**_GlobalRNG().state_dict(), "torch_cuda": [torch.zeros(16, dtype=torch.uint8)]}
    expected = torch.rand(3)
    torch.rand(5)  # the generator moves on
    with caplog.at_level("WARNING"):
        _GlobalRNG().load_state_dict(state)  # TorchRL's own raises here
    assert torch.equal(torch.rand(3), expected) and "CUDA is not available here" in caplog.text


def test_a_same_frame_save_is_skipped_and_a_pending_nan_stops_the_save(tmp_path):
    from types import SimpleNamespace

    from torchrl_sherpa.checkpoint import save_checkpoint
    from torchrl_sherpa.training.hooks import CheckpointHook

    saved = []

    def save(root, frames, keep):
        saved.append(frames)
        return save_checkpoint(root, frames, {"frames": frames}, keep=keep)

    stepper = SimpleNamespace(pending=False)

    def check_nonfinite(trainer):
        if stepper.pending:
            raise FloatingPointError("pending NaN")

    stepper.check_nonfinite = check_nonfinite
    run = SimpleNamespace(trainer=SimpleNamespace(collected_frames=100), rundir=SimpleNamespace(checkpoints_dir=tmp_path),
                          state=SimpleNamespace(parts={"stepper": stepper}, save=save))
    hook = CheckpointHook(run, every_frames=100, keep=2)
    first = hook.save()
    assert hook.save() == first and saved == [100]  # the closing save at the same frame: skipped
    run.trainer.collected_frames = 150
    stepper.pending = True
    with pytest.raises(FloatingPointError):
        hook.save()
    assert saved == [100] and [p.name for p in tmp_path.iterdir()] == [first.name]
    # the same frame written again through save_checkpoint replaces it whole, leaving nothing beside
    save_checkpoint(tmp_path, 100, {"frames": 100, "again": True}, keep=2)
    assert [p.name for p in tmp_path.iterdir()] == [first.name] and load_checkpoint(first)["again"]


# 5. one process per run directory ------------------------------------------------------------------

def test_a_second_process_on_a_run_directory_is_refused(tmp_path):
    with RunDir(tmp_path).lock():
        out = recipe(*TINY, f"hydra.run.dir={tmp_path}")
        with pytest.raises(RunDirLocked, match=f"pid {os.getpid()}"):
            train(make_config(TINY), tmp_path)
    assert out.returncode == 2 and f"in use by another process (pid {os.getpid()})" in out.stderr
    assert "Traceback" not in out.stderr and not (tmp_path / "summary.json").exists()


# 3. declared ranges ----------------------------------------------------------------------------------

@pytest.mark.parametrize("override,message", [
    ("optim.gamma=1.5", "optim.gamma=1.5 is out of range: it must be in [0, 1]"),
    ("optim.lr=-1e-3", "optim.lr=-0.001 is out of range: it must be > 0"),
    ("optim.utd_ratio=-1", "optim.utd_ratio=-1.0 is out of range: it must be > 0"),
    ("checkpoint.every_frames=0", "checkpoint.every_frames=0 is out of range: it must be >= 1"),
    ("collector.frames_per_batch=0", "collector.frames_per_batch=0 is out of range: it must be >= 1"),
    ("env.num_envs=0", "env.num_envs=0 is out of range: it must be >= 1"),
    ("device=cuda" if not torch.cuda.is_available() else "device=cuda:99", "device='cuda"),
    ("replay_buffer.batch_size=20000", "replay_buffer.batch_size=20000 is larger than replay_buffer.size=10000"),
])
def test_every_numeric_field_has_a_checked_range(override, message):
    with pytest.raises(ValueError) as err:
        validate_config(make_config([*TINY, override]))
    assert message in str(err.value)


# 2. a heuristic that turns NaN at run time; skipped updates -------------------------------------

NAN_LATER = textwrap.dedent('''
    import torch
    from torchrl_sherpa.heuristics import Heuristic, exclusive

    class NaNLater(Heuristic):
        """Reaches on the states validation shows it; NaN from its 40th call on."""
        condition_names = ("near",)
        calls = 0

        def conditions(self, observation, goal):
            return exclusive([(observation[..., :3] - goal).norm(dim=-1) < 0.05])

        def act(self, observation, goal, conditions):
            type(self).calls += 1
            action = torch.zeros(*observation.shape[:-1], 4)
            action[..., :3] = (10 * (goal - observation[..., :3])).clamp(-1, 1)
            return action if type(self).calls < 40 else torch.full_like(action, float("nan"))
''')


def test_a_heuristic_that_turns_nan_stops_the_run_naming_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT (its NaN warnings) to the working directory
    src = tmp_path / "nan_later.py"
    src.write_text(NAN_LATER)
    cfg = make_config([*TINY, f"heuristic.source={src}:NaNLater", "network.obs_norm=false",
                       "eval.heuristic_baseline=false"])
    with pytest.raises(HeuristicOutputError, match=r"NaNLater acted with non-finite actions .* on \d+ step"):
        train(cfg, tmp_path / "run")
    assert not (tmp_path / "run" / "summary.json").exists()
    r = evaluate_heuristic("FetchReach-v4", episodes=2, num_envs=2, source=f"{src}:NaNLater")
    assert r["nonfinite_action_steps"] > 0


class _Trainer:
    """The part of a Trainer the stepper uses."""

    collected_frames = 0

    def __init__(self, loss):
        self.loss, self.optimizer = loss, torch.optim.SGD([loss], lr=0.1)

    def compute_loss(self, batch):
        from tensordict import TensorDict

        return TensorDict({"loss_x": self.loss * batch["w"]}, [])


def test_skipping_stops_once_most_recent_updates_were_skipped():
    from tensordict import TensorDict

    trainer = _Trainer(torch.nn.Parameter(torch.ones(())))
    stepper = GuardedOptimizationStepper("skip", max_skipped=0.5, window=10)
    for _ in range(12):  # one bad batch in three: never more than half of the last ten
        for w in (1.0, 1.0, float("nan")):
            stepper.step(trainer, TensorDict({"w": torch.tensor(w)}, []))
    assert stepper.skipped == 12 and stepper.updates == 24
    with pytest.raises(NonFiniteLossError, match=r"of the last 10 updates .* optim\.max_skipped=0\.5"):
        for _ in range(10):
            stepper.step(trainer, TensorDict({"w": torch.tensor(float("nan"))}, []))


# 6. W&B with a key but no server ------------------------------------------------------------------

def test_wandb_with_a_key_and_an_unreachable_server_goes_offline(tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = textwrap.dedent(f'''
        import time
        from torchrl_sherpa.training.loggers import make_logger
        t0 = time.time()
        logger = make_logger("wandb", {str(tmp_path)!r}, "t")
        print("offline", logger.offline, "seconds", time.time() - t0)
        logger.log_scalar("x", 1.0, step=1)
        logger.experiment.finish()
    ''')
    env = {k: v for k, v in os.environ.items() if k != "WANDB_MODE"}
    env.update(WANDB_API_KEY="0" * 40, WANDB_BASE_URL=f"http://127.0.0.1:{port}", HOME=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    seconds = float(out.stdout.split("seconds")[-1])
    assert "offline True" in out.stdout and seconds < 30
    assert "the server did not answer" in out.stderr and list((tmp_path / "wandb").glob("offline-run-*"))


# 7. two Ctrl-C in a row ----------------------------------------------------------------------------

def test_graceful_stop_asks_once_and_restores_the_handlers(caplog, capfd):
    """In-process and deterministic: the first signal asks the trainer to stop, a second only
    says so, and the previous handlers are back after the block."""

    class Trainer:
        def __init__(self) -> None:
            self.reasons: list[str] = []

        def request_stop(self, reason: str) -> None:
            self.reasons.append(reason)

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    trainer = Trainer()
    with caplog.at_level("WARNING"), GracefulStop(trainer) as stop:
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
    assert trainer.reasons == ["received SIGINT"] and stop.signum == signal.SIGINT
    assert "SIGTERM again" in caplog.text and "SIGINT again" in caplog.text
    assert capfd.readouterr().err.count(" again: the checkpoint is being written") == 2
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


def test_the_signal_handler_never_logs_and_the_next_batch_boundary_does(caplog, capfd):
    """A handler that logs can interrupt a log handler mid-write and re-enter its stream
    (CI, session 24: "RuntimeError: reentrant call inside BufferedWriter"). So the handler
    only writes to fd 2; the log gets the message from the ``post_steps`` op it registers."""

    class Trainer:
        def __init__(self) -> None:
            self.ops: dict[str, list] = {}

        def request_stop(self, reason: str) -> None:
            self.reason = reason

        def register_op(self, dest: str, op, **kwargs) -> None:
            self.ops.setdefault(dest, []).append(op)

    trainer = Trainer()
    with caplog.at_level("WARNING"), GracefulStop(trainer) as stop:
        stop(signal.SIGINT, None)  # as the interpreter calls it
        stop(signal.SIGINT, None)
        assert caplog.records == []  # nothing logged from the handler
        assert "SIGINT: finishing the current batch" in capfd.readouterr().err
        [flush] = trainer.ops["post_steps"]
        flush()  # the batch boundary
        assert [r.getMessage()[:20] for r in caplog.records] == ["SIGINT: finishing th", "SIGINT again: the ch"]
    assert len(caplog.records) == 2  # not logged twice on exit


def test_a_second_ctrl_c_waits_for_the_checkpoint(tmp_path):
    import threading

    # the second SIGINT is sent as soon as the run has written its notice of the first to
    # stderr, so it lands while the batch of 100 frames is still being collected or its
    # checkpoint written, on any machine
    proc = launch(tmp_path, "collector.frames_per_batch=100")
    first_seen, out_lines, err_lines = threading.Event(), [], []

    def read(stream, lines, watch: bool) -> None:
        for line in stream:
            lines.append(line)
            if watch and "SIGINT: finishing the current batch" in line:
                first_seen.set()

    readers = [threading.Thread(target=read, args=(proc.stdout, out_lines, False), daemon=True),
               threading.Thread(target=read, args=(proc.stderr, err_lines, True), daemon=True)]
    for reader in readers:
        reader.start()
    wait_for_checkpoint(tmp_path, proc)
    proc.send_signal(signal.SIGINT)
    assert first_seen.wait(timeout=120), "".join(err_lines)[-3000:]
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=300)
    for reader in readers:
        reader.join(timeout=60)
    out, err = "".join(out_lines), "".join(err_lines)
    assert proc.returncode == 130, err[-3000:]
    assert "SIGINT again" in err  # at once, from the handler
    log_file = (tmp_path / "sherpa_sac.log").read_text()
    assert "SIGINT again" in out and "SIGINT again" in log_file  # then in Hydra's log
    assert "Continue with: python recipes/sherpa_sac.py resume=" in err
    assert "Traceback" not in err and "Logging error" not in err + log_file
    last = load_checkpoint(list_checkpoints(tmp_path / "checkpoints")[-1])
    assert 100 <= last["frames"] < 600


# 8. the report: summaries of the wrong shape, duplicate seeds --------------------------------------

def _summary(root: Path, name: str, frames: int, seed: int = 0) -> Path:
    s = RunSummary.from_curve([0, frames], [0.0, 1.0], task="FetchReach-v4", method="sherpa", label="sherpa",
                              variant="superior", seed=seed)
    RunDir(root / name).write_summary(s)
    return root / name / "summary.json"


def test_report_skips_malformed_summaries_and_resolves_duplicate_seeds(tmp_path, caplog):
    from torchrl_sherpa.report import write_report

    runs = tmp_path / "runs"
    _summary(runs, "a", 100)
    _summary(runs, "b", 200)  # the same seed, more frames: kept
    _summary(runs, "c", 100, seed=1)
    bad = {"list": [], "null": None, "no_task": {"method": "sherpa", "seed": 0, "eval_curve": {}},
           "no_curve": {"task": "T", "method": "sherpa", "seed": 0}}
    for name, data in bad.items():
        (runs / name).mkdir(parents=True)
        (runs / name / "summary.json").write_text(json.dumps(data))
    with caplog.at_level("WARNING"):
        result = write_report(runs, tmp_path / "out")
    assert result["runs"] == 3
    for name in bad:
        assert str(runs / name / "summary.json") in caplog.text
    md = (tmp_path / "out" / "report.md").read_text()
    assert f"kept `{runs / 'b'}`, dropped `{runs / 'a'}`" in md
    with pytest.raises(FileNotFoundError, match="4 summary.json file.* none readable"):
        for name in ("a", "b", "c"):
            (runs / name / "summary.json").unlink()
        write_report(runs, tmp_path / "out2")


# 9. a full disk ------------------------------------------------------------------------------------

def test_a_failed_checkpoint_write_says_so_and_keeps_the_older_ones(tmp_path, monkeypatch):
    from torchrl_sherpa import checkpoint

    older = checkpoint.save_checkpoint(tmp_path, 100, {"x": 1})
    real_save = torch.save

    def full_disk(obj, f, *a, **k):
        if str(f).endswith("state.pt") and "000000000200" in str(f):
            raise RuntimeError("[enforce fail at inline_container.cc:778] . PytorchStreamWriter failed writing "
                               "file data/0: file write failed")
        return real_save(obj, f, *a, **k)

    monkeypatch.setattr(checkpoint.torch, "save", full_disk)
    with pytest.raises(CheckpointError, match=r"Could not write the checkpoint at frame 200 .* MiB free"):
        checkpoint.save_checkpoint(tmp_path, 200, {"x": 2})
    assert list_checkpoints(tmp_path) == [older] and not list(tmp_path.glob("*.tmp"))


def test_ctrl_c_during_setup_is_one_line_not_a_traceback(tmp_path):
    marker = tmp_path / "loading"
    slow = tmp_path / "slow_heuristic.py"  # importing it takes long: a Ctrl-C lands in the run's setup
    slow.write_text(f"import pathlib, time\npathlib.Path({str(marker)!r}).write_text('')\ntime.sleep(60)\n"
                    "from torchrl_sherpa.heuristics.strategies import ReachHeuristic as Slow\n")
    proc = subprocess.Popen([sys.executable, RECIPE, *TINY, f"heuristic.source={slow}:Slow",
                             f"hydra.run.dir={tmp_path / 'run'}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ, WANDB_MODE="offline"), stdin=subprocess.DEVNULL,
                            preexec_fn=sigint_default)
    deadline = time.time() + 120
    while not marker.exists():
        assert proc.poll() is None and time.time() < deadline, proc.stderr.read()[-2000:]
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    # a swallowed SIGINT would sleep on and train: exit 0, not 130. The wait is longer than that
    # sleep so that a loaded machine (once, in a fresh-clone CI beside 3 other jobs) is not a failure
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 130 and "Interrupted before training started" in err, err[-2000:]
    assert "Traceback" not in err
