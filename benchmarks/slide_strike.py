"""Where FetchSlide's heuristic leaves the puck: the error along and across the puck-goal line,
by the goal's initial distance (the figures of docs/heuristics.md's FetchSlide paragraph).

    python benchmarks/slide_strike.py                       # the registry's superior variant
    python benchmarks/slide_strike.py --variant inferior
    python benchmarks/slide_strike.py --kwargs '{"angle_correction": false}'   # SlideHeuristic(**kwargs)

Prints the success rate, then per distance bucket: episodes, success, the mean (and sd) of the
signed along-line error (negative: short), the mean lateral error, and how the failures split
(short / long by more than 5 cm, off the line by more than 5 cm).
"""

from __future__ import annotations

import argparse
import json

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_sherpa.envs import make_env
from torchrl_sherpa.heuristics import SlideHeuristic, make_heuristic

BUCKETS = [(0.0, 0.2), (0.2, 0.3), (0.3, 0.4), (0.4, 0.5), (0.5, 0.8)]


def outcomes(heuristic, episodes: int, seed: int, num_envs: int = 20) -> torch.Tensor:
    """``[episodes, 4]``: initial puck-goal distance, along-line error, lateral error, success."""
    env = make_env("FetchSlide-v4", num_envs=num_envs, seed=seed)
    rows = []
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        for _ in range(-(-episodes // num_envs)):
            td = env.rollout(50, heuristic, break_when_any_done=False)
            puck0, goal = td["observation"][:, 0, 3:5], td["desired_goal"][:, 0, :2]
            end = td["next", "achieved_goal"][:, -1, :2]
            line = goal - puck0
            dist = line.norm(dim=-1)
            u = line / dist.unsqueeze(-1)
            err = end - goal
            along = (err * u).sum(-1)
            lateral = err[:, 0] * -u[:, 1] + err[:, 1] * u[:, 0]
            success = td["next", "is_success"][:, -1].reshape(-1).float()
            rows.append(torch.stack([dist, along, lateral, success], -1))
    env.close()
    return torch.cat(rows)[:episodes]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default="superior")
    parser.add_argument("--kwargs", default=None, help="JSON keyword arguments of SlideHeuristic (overrides --variant)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=123)
    args = parser.parse_args()
    heuristic = SlideHeuristic(**json.loads(args.kwargs)) if args.kwargs else make_heuristic("FetchSlide-v4", args.variant)
    t = outcomes(heuristic, args.episodes, args.seed)
    print(f"FetchSlide-v4 {args.kwargs or args.variant}: success {100 * t[:, 3].mean():.1f}% over {len(t)} episodes "
          f"(seed {args.seed}); |lateral| {100 * t[:, 2].abs().mean():.1f} cm on average")
    print("distance (m) | episodes | success | along mean (sd), cm | |lateral|, cm | failures short / long / off-line")
    for lo, hi in BUCKETS:
        m = (t[:, 0] >= lo) & (t[:, 0] < hi)
        if not bool(m.any()):
            continue
        f = m & (t[:, 3] < 0.5)
        sd = 100 * t[m, 1].std() if int(m.sum()) > 1 else float("nan")
        print(f"[{lo:.1f}, {hi:.1f}) | {int(m.sum())} | {100 * t[m, 3].mean():.0f}% | {100 * t[m, 1].mean():+.1f} ({sd:.1f}) | "
              f"{100 * t[m, 2].abs().mean():.1f} | {int((f & (t[:, 1] < -0.05)).sum())} / "
              f"{int((f & (t[:, 1] > 0.05)).sum())} / {int((f & (t[:, 2].abs() > 0.05)).sum())}")


if __name__ == "__main__":
    main()
