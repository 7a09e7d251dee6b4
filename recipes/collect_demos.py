"""Heuristic demonstrations for the IL methods: ``python recipes/collect_demos.py env.task=FetchPush-v4 episodes=500 out=<dir>``.

Plays the task's heuristic (``heuristic.variant``, or user code ``heuristic.source=file.py:Class``),
keeps the successful episodes until ``episodes`` are in hand (at most ``max_tries`` episodes
played; a heuristic with no success in its first 100 stops at once) and writes them to ``out``
as a TorchRL replay buffer with ``manifest.json``; the failed episodes and ``random_episodes``
episodes of random actions go beside them (DemoDICE's union data). Train on them with
``python recipes/sherpa_sac.py method=bc demos.path=<dir>``.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from torchrl_sherpa.demos import DemoError, check_demo_dir_free
from torchrl_sherpa.heuristics import build_heuristic
from torchrl_sherpa.training.imitation import collect_task_demos


@hydra.main(config_path="config", config_name="collect_demos", version_base="1.3")
def main(cfg: DictConfig) -> None:
    if not cfg.out:
        print("collect_demos: give the directory to write: out=<dir>", file=sys.stderr)
        sys.exit(2)
    try:  # bad input (a used out=, an unknown task / variant / source): one line, exit 2
        check_demo_dir_free(cfg.out)
        heuristic = build_heuristic(cfg.env.task, cfg.heuristic.variant, cfg.heuristic.source, seed=int(cfg.seed))
    except (ValueError, FileNotFoundError) as err:
        print(f"collect_demos: {err}", file=sys.stderr)
        sys.exit(2)
    try:
        m = collect_task_demos(cfg.env.task, cfg.out, int(cfg.episodes), cfg.heuristic.variant, cfg.heuristic.source,
                               int(cfg.seed), int(cfg.num_envs), cfg.max_tries, int(cfg.random_episodes),
                               heuristic=heuristic)
    except DemoError as err:  # a bad count, too few successes; anything else keeps its traceback
        print(f"collect_demos: {err}", file=sys.stderr)
        sys.exit(2)
    print(f"{m['task']} {m['heuristic']}: {m['episodes']} successful episodes ({m['rows']} steps) of "
          f"{m['episodes_played']} played ({100 * m['success_rate']:.1f}%), {m['suboptimal_rows']} suboptimal steps "
          f"-> {cfg.out}")


if __name__ == "__main__":
    main()
