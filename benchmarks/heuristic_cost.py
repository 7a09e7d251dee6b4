"""Cost of one heuristic call on 1,024 states, as a fraction of one env step (target < 5%).

All are timed side by side in this process, eager and fused (``Heuristic.compile_core``):
    python benchmarks/heuristic_cost.py [TASK ...]

Dynamo's caches are reset before each task: the heuristics share code objects (``Heuristic._core``,
one ``_rules`` per class), and after ``torch._dynamo.config.recompile_limit`` (8) compilations of
one code object Dynamo falls back to eager with its guard overhead on top, which made the 9th and
later tasks of this loop look slower fused than eager.
"""

from __future__ import annotations

import sys
import time

import torch

from torchrl_sherpa.envs import make_env
from torchrl_sherpa.heuristics import HEURISTICS, make_heuristic


def per_call(fn, n: int) -> float:
    for _ in range(10):
        fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def main() -> None:
    tasks = sys.argv[1:] or sorted(HEURISTICS)
    torch.set_num_threads(1)
    print("| task | env step (ms) | heuristic on 1024 states, eager (ms) | ratio | compiled (ms) | ratio |")
    print("|---|---|---|---|---|---|")
    for task in tasks:
        env = make_env(task, seed=0)
        td = env.reset()
        state = {"td": td}

        def step():
            out = env.rand_step(state["td"])
            state["td"] = env.reset() if out["next", "done"].any() else env.step_mdp(out)

        env_s = per_call(step, 200)
        batch = env.rollout(8).reshape(-1)
        h = make_heuristic(task)
        big = batch.select(*h.in_keys)[torch.arange(1024) % batch.shape[0]]
        h_s = per_call(lambda: h(big.copy()), 200)
        torch._dynamo.reset()
        hc = make_heuristic(task).compile_core(dynamic=False)
        hc(big.copy())  # compile outside the timing
        c_s = per_call(lambda: hc(big.copy()), 200)
        env_s = (env_s + per_call(step, 200)) / 2  # env timed before and after the heuristics
        print(
            f"| {task} | {1e3 * env_s:.3f} | {1e3 * h_s:.3f} | {100 * h_s / env_s:.1f}% "
            f"| {1e3 * c_s:.3f} | {100 * c_s / env_s:.1f}% |",
            flush=True,
        )
        env.close()


if __name__ == "__main__":
    main()
