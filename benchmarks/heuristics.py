"""Success of every built-in heuristic (task x variant), as a markdown table vs the paper's row.

    python benchmarks/heuristics.py --episodes 500
    python benchmarks/heuristics.py --episodes 500 --direct --tasks FetchClean-v0   # faster

``--direct`` plays the episodes on plain gymnasium envs (``--num-envs`` of them, the heuristic
called once per step on the stacked observations; episode ``k`` reset with seed ``seed + k``)
instead of through ``make_env``'s TorchRL stack: the same rule and success criterion (the env's
``is_success`` on the last step), ~3-4x faster on CPU, different (but seeded) episodes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict

import torchrl_sherpa  # noqa: F401  (registers the long-horizon ids)
from torchrl_sherpa.envs import task_spec
from torchrl_sherpa.envs.make import _register_suites
from torchrl_sherpa.heuristics import HEURISTICS, make_heuristic
from torchrl_sherpa.training.heuristic_eval import evaluate_heuristic, wilson_interval

PAPER = {
    ("FetchReach-v4", "superior"): 100.0, ("FetchPush-v4", "superior"): 75.8,
    ("FetchPickAndPlace-v4", "superior"): 94.5, ("FetchSlide-v4", "superior"): 52.2,
    ("PandaPush-v3", "superior"): 82.6, ("PandaPickAndPlace-v3", "superior"): 90.8,
    ("FetchReach-v4", "inferior"): 87.0, ("FetchPush-v4", "inferior"): 58.7,
    ("FetchPickAndPlace-v4", "inferior"): 75.0, ("FetchSlide-v4", "inferior"): 44.7,
}


def evaluate_direct(task: str, variant: str, episodes: int, seed: int = 0, num_envs: int = 50) -> dict:
    """Heuristic success on plain gymnasium envs, batched across ``num_envs`` (see the module doc)."""
    spec = task_spec(task)
    _register_suites(spec.suite)
    h = make_heuristic(task, variant)
    envs = [gym.make(task) for _ in range(num_envs)]
    n = -(-episodes // num_envs) * num_envs
    wins = 0
    try:
        for r in range(n // num_envs):
            obs = [e.reset(seed=seed + r * num_envs + i)[0] for i, e in enumerate(envs)]
            for _ in range(spec.max_episode_steps):
                td = TensorDict(
                    {k: torch.as_tensor(np.stack([o[k] for o in obs]), dtype=torch.float32) for k in ("observation", "desired_goal")},
                    [num_envs],
                )
                actions = h(td)["action"].numpy()
                steps = [e.step(a) for e, a in zip(envs, actions)]
                obs = [s[0] for s in steps]
            wins += sum(bool(s[4]["is_success"] > 0.5) for s in steps)
    finally:
        for e in envs:
            e.close()
    return {"task": task, "variant": variant, "episodes": n, "seed": seed, "success": wins / n,
            "ci95": list(wilson_interval(wins, n)), "backend": "direct"}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--tasks", nargs="*", default=sorted(HEURISTICS))
    p.add_argument("--json", default=None)
    p.add_argument("--direct", action="store_true", help="plain gymnasium envs, batched heuristic (faster)")
    p.add_argument("--num-envs", type=int, default=50)
    p.add_argument("--variants", nargs="*", default=None)
    a = p.parse_args()
    rows = []
    print("| task | variant | success % (95% CI) | paper % |")
    print("|---|---|---|---|")
    for task in a.tasks:
        for variant in a.variants or HEURISTICS[task]:
            if a.direct:
                r = evaluate_direct(task, variant, a.episodes, num_envs=a.num_envs)
            else:
                r = evaluate_heuristic(task, variant, a.episodes)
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
