"""Learning benchmark: SHERPA vs its heuristic, success rate at a stated env-step budget.

Runs ``recipes/sherpa_sac.py`` for every task x seed (each in its own process, skipping runs
whose ``summary.json`` exists) and prints one row per run plus the mean over seeds:

    python benchmarks/learning.py --tasks PandaPush-v3 FetchPush-v4 --seeds 0 1 --frames 40000

Extra ``key=value`` arguments after ``--`` go to every run (e.g. ``-- relay.num_segments=3``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from torchrl_sherpa.training import RunDir

ROOT = Path(__file__).resolve().parents[1]


def run_one(task: str, seed: int, frames: int, out: Path, extra: list[str], threads: int) -> dict:
    rundir = RunDir(out / task / f"seed{seed}")
    run_dir = rundir.path
    if rundir.read_summary() is None:
        env = dict(os.environ, OMP_NUM_THREADS=str(threads), WANDB_MODE=os.environ.get("WANDB_MODE", "offline"))
        cmd = [
            sys.executable, str(ROOT / "recipes" / "sherpa_sac.py"), f"env.task={task}", f"seed={seed}",
            f"collector.total_frames={frames}", "progress_bar=false", f"hydra.run.dir={run_dir}", *extra,
        ]
        subprocess.run(cmd, check=True, env=env, stdin=subprocess.DEVNULL)
    return rundir.read_summary().to_dict()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", default=["PandaPush-v3"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    p.add_argument("--frames", type=int, default=40_000)
    p.add_argument("--out", default="runs/bench_learning")
    p.add_argument("--threads", type=int, default=1, help="torch threads per run")
    p.add_argument("extra", nargs="*", help="hydra overrides passed to every run")
    a = p.parse_args()
    out = Path(a.out)
    rows = []
    for task in a.tasks:
        for seed in a.seeds:
            s = run_one(task, seed, a.frames, out, a.extra, a.threads)
            rows.append(s)
    print(f"{'task':22s} {'seed':>4s} {'frames':>7s} {'heur%':>6s} {'max%':>6s} {'final%':>7s} {'AUC%':>6s} {'first>=95%':>10s} {'wall_min':>8s}")
    for s in rows:
        f, y = s["eval_curve"]["frames"], s["eval_curve"]["success"]
        first = next((fr for fr, v in zip(f, y) if v >= 0.95), None)
        print(
            f"{s['task']:22s} {s['seed']:>4d} {s['total_frames']:>7d} {s['heuristic_success'] or float('nan'):6.1f} "
            f"{s['max_success']:6.1f} {s['final_success']:7.1f} {s['auc']:6.1f} {str(first):>10s} {s['wall_time_s'] / 60:8.1f}"
        )
    for task in a.tasks:
        sel = [s for s in rows if s["task"] == task]
        mean = lambda k: sum(s[k] for s in sel) / len(sel)  # noqa: E731
        print(f"mean {task}: heuristic {mean('heuristic_success'):.1f}%, max {mean('max_success'):.1f}%, "
              f"final {mean('final_success'):.1f}%, AUC {mean('auc'):.1f}% over {len(sel)} seeds")


if __name__ == "__main__":
    main()
