"""Does the frozen input normaliser cover the states training later sees? (issue 20, lever 6)

The networks normalise ``observation_goal`` with statistics fitted once, before training, on
``network.obs_norm_episodes`` (10) episodes of heuristic-or-random steps (``fit_obs_norm``), and
frozen after. A running normaliser (DDPG+HER's) would matter if later data fell outside them. This
fits the run's normaliser the run's way, then rolls the heuristic alone (the rows D_H holds) and
prints, per input dimension, the frozen std, the heuristic rollout's std and the share of its rows
that the normaliser clips (|z| > 5):

    python benchmarks/norm_coverage.py --task FetchPush-v4 --episodes 40
"""

from __future__ import annotations

import argparse

import torch

from torchrl_sherpa.envs import make_env, task_spec
from torchrl_sherpa.heuristics import make_heuristic
from torchrl_sherpa.normalization import RunningNorm, fit_obs_norm


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="FetchPush-v4")
    p.add_argument("--variant", default="superior")
    p.add_argument("--fit-episodes", type=int, default=10, help="network.obs_norm_episodes")
    p.add_argument("--episodes", type=int, default=40, help="heuristic episodes to compare with")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.set_num_threads(1)
    steps = task_spec(args.task).max_episode_steps
    env = make_env(args.task, seed=args.seed)
    heuristic = make_heuristic(args.task, variant=args.variant)
    dim = env.reset()["observation_goal"].shape[-1]
    frozen = RunningNorm(dim)
    fit_obs_norm([frozen], env, heuristic, args.fit_episodes, steps, args.seed)
    env.set_seed(args.seed + 1000)
    x = env.rollout(steps * args.episodes, heuristic, break_when_any_done=False)["observation_goal"]
    later = RunningNorm(dim)
    later.update(x)
    z = (x - frozen.mean) / torch.sqrt(frozen.var + frozen.eps)
    clipped = z.abs() > frozen.clip
    print(f"{args.task} ({args.variant} heuristic): frozen on {args.fit_episodes} episodes, "
          f"compared with {x.shape[0]} heuristic rows")
    print("| dim | frozen std | heuristic rows' std | rows clipped |")
    print("|---|---|---|---|")
    for i in range(dim):
        print(f"| {i} | {frozen.var[i].sqrt():.4f} | {later.var[i].sqrt():.4f} | {clipped[:, i].float().mean():.1%} |")
    print(f"rows with any clipped dim: {clipped.any(-1).float().mean():.1%}")


if __name__ == "__main__":
    main()
