"""Success of every built-in heuristic (task x variant), as a markdown table vs the paper's row.

    python benchmarks/heuristics.py --episodes 500
    python benchmarks/heuristics.py --episodes 500 --num-envs 50 --tasks FetchClean-v0

Every episode is played through the one evaluation path (``evaluate_heuristic``: ``make_env``
with ``--num-envs`` envs, seed 0), so the rates are those ``recipes/eval_heuristic.py`` and
``recipes/eval_run.py heuristic=true`` print for the same seed and number of envs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from torchrl_sherpa.heuristics import HEURISTICS
from torchrl_sherpa.training import evaluate_heuristic

PAPER = {
    ("FetchReach-v4", "superior"): 100.0, ("FetchPush-v4", "superior"): 75.8,
    ("FetchPickAndPlace-v4", "superior"): 94.5, ("FetchSlide-v4", "superior"): 52.2,
    ("PandaPush-v3", "superior"): 82.6, ("PandaPickAndPlace-v3", "superior"): 90.8,
    ("FetchReach-v4", "inferior"): 87.0, ("FetchPush-v4", "inferior"): 58.7,
    ("FetchPickAndPlace-v4", "inferior"): 75.0, ("FetchSlide-v4", "inferior"): 44.7,
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--tasks", nargs="*", default=sorted(HEURISTICS))
    p.add_argument("--json", default=None)
    p.add_argument("--direct", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--num-envs", type=int, default=10, help="envs played side by side (10: eval_heuristic's default)")
    p.add_argument("--variants", nargs="*", default=None)
    a = p.parse_args()
    if a.direct:
        p.error("--direct was removed: every evaluation goes through torchrl_sherpa.evaluation; "
                "for speed use --num-envs 50 (other episodes than the default 10 envs)")
    rows = []
    print("| task | variant | success % (95% CI) | paper % |")
    print("|---|---|---|---|")
    for task in a.tasks:
        for variant in a.variants or HEURISTICS[task]:
            r = evaluate_heuristic(task, variant, a.episodes, num_envs=a.num_envs)
            rows.append(r)
            paper = PAPER.get((task, variant))
            print(
                f"| {task} | {variant} | {100 * r['success']:.1f} ({100 * r['ci95'][0]:.1f}–{100 * r['ci95'][1]:.1f}) "
                f"| {'–' if paper is None else paper} |", flush=True,
            )
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
