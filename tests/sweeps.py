"""A tiny real sweep, run once per test session and shared by the sweep and report tests."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ROOT / "recipes" / "sweep.py"

#: a learning run of a few seconds: real updates (learning_starts < total_frames), 3 evals
TINY_RUN = [
    "collector.total_frames=200",
    "collector.learning_starts=100",
    "replay_buffer.batch_size=32",
    "replay_buffer.size=10000",  # tiny runs: no 1,000,000-row storage to allocate
    "network.hidden=[32]",
    "network.obs_norm_episodes=1",
    "eval.every_frames=100",
    "eval.episodes=2",
    "eval.num_envs=1",
    "checkpoint.every_frames=100",
    "logger.backend=csv",
    "progress_bar=false",
]
#: grid A: Table I / Fig. 3 / Fig. 4 material (6 runs); grid B: the inferior heuristic (Fig. 5)
GRID_A = ["tasks=[FetchReach-v4]", "methods=[heuristic,sherpa,sherpa-seg3]", "seeds=[0,1]"]
GRID_B = ["tasks=[FetchReach-v4]", "methods=[heuristic,sherpa]", "seeds=[0]", "variants=[inferior]"]


def run_sweep(out: Path, *args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    env = dict(os.environ, WANDB_MODE="offline", OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, str(SWEEP), *args, f"hydra.sweep.dir={out}"],
        capture_output=True, text=True, env=env, timeout=timeout, stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def joblib_sweep(out: Path, grid, *extra: str) -> subprocess.CompletedProcess:
    return run_sweep(out, *grid, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", *TINY_RUN, *extra)


@pytest.fixture(scope="session")
def tiny_sweep(tmp_path_factory) -> Path:
    """``runs/``-like directory of grids A and B, made by two real joblib sweeps."""
    out = tmp_path_factory.mktemp("sweep") / "runs"
    joblib_sweep(out, GRID_A)
    joblib_sweep(out, GRID_B)
    return out
