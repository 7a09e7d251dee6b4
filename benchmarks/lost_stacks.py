"""FetchStack-v0: what happens after an actor first stacks, in the episodes where it loses the stack.

Fetch episodes go on after success and an episode counts by its last step, so an actor that
reaches the stack and then disturbs it fails the episode (``report.py``'s "solved, then undone"
column counts these). This rolls a run's final actor (deterministic) or the heuristic on fresh
episodes and, for each episode that reached success and lost it before the end, reads the
gripper opening at the first success step and what moved between then and the loss:

    python benchmarks/lost_stacks.py --run <run dir> --episodes 200
    python benchmarks/lost_stacks.py --heuristic --episodes 200

It prints the kept / never / lost counts, then for the lost episodes how many still held block B
in a closed gripper at the first success, in how many the gripper rose before the loss, in how
many block A slid more than 1 cm, and how many regained success later.
"""

from __future__ import annotations

import argparse

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_sherpa.envs import make_env
from torchrl_sherpa.envs.long_horizon import object_slice

TASK, STEPS = "FetchStack-v0", 100
#: finger opening (sum of the two finger joints) below which the gripper holds a 5 cm block
CLOSED = 0.06


def lost_episodes(success: torch.Tensor, obs: torch.Tensor) -> tuple[dict[str, int], list[dict]]:
    """Counts per episode of ``success`` ``[E, T]`` and, for each lost one, what moved (from ``obs`` ``[E, T, D]``)."""
    counts, lost = {"kept": 0, "never": 0, "lost": 0}, []
    a_lo, a_hi = object_slice(0)
    b_lo, b_hi = object_slice(1)
    for s, o in zip(success, obs):
        if not s.any():
            counts["never"] += 1
            continue
        if s[-1]:
            counts["kept"] += 1
            continue
        counts["lost"] += 1
        first = int(s.float().argmax())
        at = first + int((~s[first:]).float().argmax())  # the first step without success after it
        grip, width, a, b = o[:, 0:3], o[:, 3:5].sum(-1), o[:, a_lo:a_hi], o[:, b_lo:b_hi]
        lost.append({
            "first": first + 1, "lost": at + 1,
            "closed_on_b": bool(width[first] < CLOSED),
            "gripper_rose": bool(grip[at, 2] > grip[first, 2]),
            "a_slid": bool((a[at, :2] - a[first, :2]).norm() > 0.01),
            "regained": bool(s[at:].any()),
        })
    return counts, lost


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--run", help="a FetchStack-v0 run directory: its final actor acts")
    who.add_argument("--heuristic", action="store_true", help="the task's heuristic acts instead")
    p.add_argument("--variant", default="superior", help="heuristic variant (with --heuristic)")
    p.add_argument("--episodes", type=int, default=200, help="a multiple of --envs")
    p.add_argument("--envs", type=int, default=10)
    p.add_argument("--seed", type=int, default=777, help="env seed (session 38 used 777)")
    args = p.parse_args()
    if args.episodes % args.envs:
        p.error(f"--episodes={args.episodes} must be a multiple of --envs={args.envs}")
    torch.set_num_threads(1)
    torch.manual_seed(0)
    env = make_env(TASK, num_envs=args.envs, seed=args.seed)
    if args.heuristic:
        from torchrl_sherpa.heuristics import make_heuristic

        policy, who = make_heuristic(TASK, variant=args.variant), f"heuristic ({args.variant})"
    else:
        from torchrl_sherpa.training.run_eval import load_actor

        policy, frames = load_actor(args.run, env)
        who = f"{args.run} (frame {frames})"
    success, obs = [], []
    for _ in range(args.episodes // args.envs):
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            td = env.rollout(STEPS, policy, break_when_any_done=False)
        success.append(td["next", "is_success"].squeeze(-1).bool())
        obs.append(td["next", "observation"])
    counts, lost = lost_episodes(torch.cat(success), torch.cat(obs))
    n = len(lost)
    print(f"{TASK}, {who}, {args.episodes} episodes, env seed {args.seed}: {counts}")
    for key, what in (("closed_on_b", f"gripper closed on block B (opening < {CLOSED}) at the first success"),
                      ("gripper_rose", "gripper rose between the first success and the loss"),
                      ("a_slid", "block A slid more than 1 cm by the loss"),
                      ("regained", "success regained later")):
        print(f"  {what}: {sum(r[key] for r in lost)} of {n}")


if __name__ == "__main__":
    main()
