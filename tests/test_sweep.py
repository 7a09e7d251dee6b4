"""Sweeps: method labels, the multirun command, and real sweeps (joblib; Ray on a local head)."""

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from sweeps import GRID_A, ROOT, SWEEP, joblib_sweep, run_sweep
from torchrl_sherpa.sweep import (
    SweepError,
    method_label_yaml,
    parse_method_label,
    parse_sweep_args,
    sweep_command,
)
from torchrl_sherpa.training import run_label


@pytest.mark.parametrize(
    "label,method,pr,n,preset",
    [("sherpa", "sherpa", False, 2, None), ("sherpa+pr", "sherpa", True, 2, None),
     ("sherpa-seg5", "sherpa", False, 5, None), ("sherpa+pr-seg10", "sherpa", True, 10, None),
     ("herpa+pr", "herpa", True, 2, None), ("heuristic", "heuristic", False, 2, None),
     ("sherpa@fast", "sherpa", False, 2, "fast"), ("sherpa+pr-seg3@mcbound", "sherpa", True, 3, "mcbound")],
)
def test_method_labels_round_trip_to_run_labels(label, method, pr, n, preset):
    p = parse_method_label(label)
    assert p == {"method": method, "phase_reward": pr, "num_segments": n, "preset": preset}
    assert run_label(method, pr, n, preset) == label  # the run directory has the name the user typed


@pytest.mark.parametrize(
    "label,match",
    [("ppo", "Unknown method label"), ("sherpa-seg2", "write 'sherpa'"), ("herpa-seg3", "write 'herpa'"),
     ("heuristic+pr", "write 'heuristic'"), ("sherpa-pr", "Unknown method label"),
     ("sherpa@Fast", "Unknown method label"),
     ("sherpa@nopreset", r"'sherpa@nopreset' names the preset 'nopreset'.*the presets are cheap, fast, ")],
)
def test_bad_method_labels_name_the_fix(label, match):
    with pytest.raises(SweepError, match=match):
        parse_method_label(label)


def test_label_config_sets_the_three_fields():
    text = method_label_yaml("sherpa+pr-seg3")
    assert text.startswith("# @package _global_")
    assert "method: sherpa\nphase_reward: true\nrelay:\n  num_segments: 3\n" in text


def test_command_is_one_multirun_with_every_other_override(tmp_path):
    cmd = sweep_command(
        ["tasks=[FetchPush-v4,PandaPush-v3]", "methods=[sherpa,sherpa+pr]", "seeds=[0,1,2]",
         "variants=[superior,inferior]", "collector.total_frames=20000", "hydra/launcher=joblib",
         f"hydra.sweep.dir={tmp_path}"],
        "recipes/sherpa_sac.py", python="python",
    )
    assert cmd[:3] == ["python", "recipes/sherpa_sac.py", "--multirun"]
    for arg in ("env.task=FetchPush-v4,PandaPush-v3", "+method_label=sherpa,sherpa+pr", "seed=0,1,2",
                "heuristic.variant=superior,inferior", "resume=auto", "collector.total_frames=20000",
                "hydra/launcher=joblib", f"hydra.sweep.dir={tmp_path}",
                f"hydra.searchpath=[file://{tmp_path}/.method_labels]"):
        assert arg in cmd
    assert (tmp_path / ".method_labels" / "method_label" / "sherpa+pr.yaml").is_file()


def test_grid_fields_cannot_be_overridden_directly():
    for arg in ("seed=3", "method=herpa", "phase_reward=true", "relay.num_segments=5", "env.task=FetchPush-v4",
                "+preset=fast"):
        with pytest.raises(SweepError, match=r"would override the grid"):
            parse_sweep_args(["tasks=[FetchReach-v4]", "methods=[sherpa]", arg])
    with pytest.raises(SweepError, match="needs methods"):
        parse_sweep_args(["tasks=[FetchReach-v4]"])
    grid, rest = parse_sweep_args(["tasks=FetchReach-v4", "methods=[sherpa]", "eval.episodes=5"])
    assert grid == {"tasks": ["FetchReach-v4"], "methods": ["sherpa"], "seeds": ["0"]} and rest == ["eval.episodes=5"]


@pytest.mark.parametrize("arg, match", [
    ("tasks=[FetchPush-v9]", r"tasks: 'FetchPush-v9' is not a task; the tasks are FetchReach-v4, "),
    ("seeds=[0,x]", r"seeds: 'x' is not an integer seed"),
    ("variants=[superiour]", r"variants: 'superiour' is not a heuristic variant; the variants are superior, inferior"),
    ("seeds=[0,1", r"'seeds=\[0,1' is not a Hydra list .*write e.g. seeds=\[a,b\]"),
])
def test_a_grid_no_run_could_take_is_refused_before_launching(arg, match):
    base = {"tasks": "tasks=[FetchReach-v4]", "methods": "methods=[sherpa]"}
    base[arg.partition("=")[0]] = arg
    with pytest.raises(SweepError, match=match):
        parse_sweep_args(list(base.values()))


def test_a_preset_grid_cannot_override_the_grid_in_its_overrides(tmp_path):
    (tmp_path / "bad.yaml").write_text("tasks: [FetchReach-v4]\nmethods: [sherpa]\noverrides: [seed=3]\n")
    with pytest.raises(SweepError, match=r"'seed=3' \(in preset 'bad'.s overrides\) would override the grid"):
        parse_sweep_args(["preset=bad"], presets_dir=tmp_path)


PRESETS = ROOT / "recipes" / "sweeps"
def _registered() -> tuple[str, ...]:
    from torchrl_sherpa.training import METHODS

    return tuple(METHODS)  # every method of the registry, the IL ones included


@pytest.mark.parametrize("name", ["table_i", "table_ii", "fig3", "fig4", "fig5"])
def test_paper_presets_are_valid_grids(name):
    from torchrl_sherpa.envs import TASKS

    grid, rest = parse_sweep_args([f"preset={name}"], PRESETS)
    assert set(grid["tasks"]) <= set(TASKS) and len(grid["seeds"]) == 5 and rest == []
    for label in grid["methods"]:
        parse_method_label(label, known=_registered())


def test_preset_keys_given_beside_it_win(tmp_path):
    grid, rest = parse_sweep_args(["preset=fig5", "seeds=[7]", "collector.total_frames=10"], PRESETS)
    assert grid["seeds"] == ["7"] and grid["variants"] == ["superior", "inferior"]
    assert rest == ["collector.total_frames=10"]
    (tmp_path / "mine.yaml").write_text("tasks: [FetchReach-v4]\nmethods: [sherpa]\noverrides: [eval.episodes=3]\n")
    grid, rest = parse_sweep_args([f"preset={tmp_path / 'mine.yaml'}", "eval.episodes=4"], PRESETS)
    assert grid["tasks"] == ["FetchReach-v4"] and rest == ["eval.episodes=3", "eval.episodes=4"]
    with pytest.raises(SweepError, match="Presets: fig3, fig4, fig5, table_i, table_ii"):
        parse_sweep_args(["preset=table_iii"], PRESETS)


def test_cli_refuses_a_bad_label_before_launching(tmp_path):
    out = subprocess.run(
        [sys.executable, str(SWEEP), "tasks=[FetchReach-v4]", "methods=[sherpa-seg2]", f"hydra.sweep.dir={tmp_path}"],
        capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 2 and "write 'sherpa'" in out.stderr
    assert not (tmp_path / "FetchReach-v4").exists()


def _summaries(root: Path) -> dict[str, dict]:
    return {str(p.parent.relative_to(root)): json.loads(p.read_text()) for p in root.rglob("summary.json")}


def _mtimes(root: Path) -> dict[str, int]:
    return {str(p.parent.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("summary.json")}


def test_sweep_runs_every_grid_point_in_its_own_directory(tiny_sweep):
    got = _summaries(tiny_sweep)
    want = {f"FetchReach-v4/{label}/superior/seed{s}" for label in ("heuristic", "sherpa", "sherpa-seg3") for s in (0, 1)}
    want |= {"FetchReach-v4/heuristic/inferior/seed0", "FetchReach-v4/sherpa/inferior/seed0"}
    assert set(got) == want
    for rel, s in got.items():
        task, label, variant, seed = rel.split("/")
        assert (s["task"], s["label"], s["variant"], f"seed{s['seed']}") == (task, label, variant, seed)
        if label != "heuristic":
            assert s["updates"] > 0 and s["total_frames"] == 200  # the pass-through overrides reached the run
    assert got["FetchReach-v4/sherpa-seg3/superior/seed0"]["num_segments"] == 3


def test_rerun_of_a_killed_sweep_skips_finished_runs_and_resumes_the_rest(tiny_sweep):
    # what a sweep killed during a run's second half leaves: a checkpoint at frame 100, no summary
    run = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed1"
    (run / "summary.json").unlink()
    shutil.rmtree(run / "checkpoints" / "ckpt_000000000200")
    before = _mtimes(tiny_sweep)
    proc = joblib_sweep(tiny_sweep, GRID_A)
    after = _mtimes(tiny_sweep)
    assert {k: v for k, v in after.items() if k in before} == before  # finished runs were not rerun
    assert (proc.stdout + proc.stderr).count("this run is complete") == 5
    s = json.loads((run / "summary.json").read_text())
    assert s["resumed_from"].endswith("ckpt_000000000100") and s["total_frames"] == 200
    assert s["eval_curve"]["frames"][0] == 0 and s["eval_curve"]["frames"][-1] == 200


def test_sigkilled_sweep_resumes_the_interrupted_run(tmp_path):
    # a real kill -9 of the whole sweep (front, Hydra and the run) once the run has a checkpoint
    from sweeps import TINY_RUN

    out = tmp_path / "runs"
    args = [sys.executable, str(SWEEP), "tasks=[FetchReach-v4]", "methods=[sherpa]", "seeds=[0]",
            *[a for a in TINY_RUN if not a.startswith("collector.total_frames")], "collector.total_frames=400",
            f"hydra.sweep.dir={out}"]
    env = dict(os.environ, WANDB_MODE="offline", OMP_NUM_THREADS="1")
    run = out / "FetchReach-v4" / "sherpa" / "superior" / "seed0"
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 300
        while not (run / "checkpoints" / "ckpt_000000000100" / "state.pt").is_file():
            assert proc.poll() is None and time.time() < deadline, "the sweep ended before its first checkpoint"
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert not (run / "summary.json").exists()
    done = subprocess.run(args, capture_output=True, text=True, env=env, timeout=600, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr[-3000:]
    s = json.loads((run / "summary.json").read_text())
    assert s["resumed_from"] is not None and s["total_frames"] == 400


def test_submitit_local_launcher_composes_in_the_worker(tmp_path):
    # submitit (SLURM, and its local flavour) composes each job's config in the worker process:
    # the generated method_label group must be found there too
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    out = tmp_path / "runs"
    run_sweep(out, "tasks=[FetchReach-v4]", "methods=[heuristic]", "seeds=[0,1]", "hydra/launcher=submitit_local",
              "hydra.launcher.timeout_min=10", "eval.episodes=2", "eval.num_envs=1", "progress_bar=false")
    assert set(_summaries(out)) == {"FetchReach-v4/heuristic/superior/seed0", "FetchReach-v4/heuristic/superior/seed1"}


def _accepts(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ray_launcher_on_a_local_head(tmp_path):
    pytest.importorskip("ray")
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    ray_bin = Path(sys.executable).with_name("ray")
    tmp = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # short: Ray's socket paths are length-limited
    token = tmp / "token"
    token.write_text(secrets.token_hex(32))
    env = dict(os.environ, RAY_AUTH_TOKEN_PATH=str(token), RAY_USAGE_STATS_ENABLED="0", OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    port = _free_port()
    head_log = open(tmp / "head.log", "w")
    head = subprocess.Popen(
        [str(ray_bin), "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2",
         "--include-dashboard=false", "--disable-usage-stats", "--object-store-memory=100000000",
         f"--temp-dir={tmp}", "--block"],
        stdout=head_log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
    )
    old = dict(os.environ)
    try:
        os.environ.update(RAY_AUTH_TOKEN_PATH=str(token), RAY_USAGE_STATS_ENABLED="0")
        deadline = time.time() + 120
        while not _accepts(port) or not list(tmp.glob("session_latest")):
            assert head.poll() is None and time.time() < deadline, (tmp / "head.log").read_text()[-3000:]
            time.sleep(1)
        out = tmp_path / "runs"
        proc = run_sweep(out, "tasks=[FetchReach-v4]", "methods=[heuristic]", "seeds=[0,1]",
                         "hydra/launcher=ray", f"hydra.launcher.ray.init.address=127.0.0.1:{port}",
                         "eval.episodes=2", "eval.num_envs=1", "progress_bar=false")
        assert "Ray Launcher is launching 2 jobs" in proc.stdout + proc.stderr
        got = _summaries(out)
        assert set(got) == {"FetchReach-v4/heuristic/superior/seed0", "FetchReach-v4/heuristic/superior/seed1"}
        assert all(s["max_success"] == 100.0 for s in got.values())
    finally:
        os.environ.clear()
        os.environ.update(old)
        os.killpg(head.pid, signal.SIGTERM)  # the head and everything it started, by its group id
        try:
            head.wait(timeout=15)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(head.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        head.wait(timeout=15)
        head_log.close()
        shutil.rmtree(tmp, ignore_errors=True)
