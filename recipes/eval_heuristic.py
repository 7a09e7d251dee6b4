"""Success rate of a heuristic alone: ``python recipes/eval_heuristic.py env.task=FetchPush-v4 episodes=500``.

Prints the rate with a 95% Wilson interval (``episodes`` rounded up to a multiple of ``num_envs``)
and writes it as JSON (``out=...``, default
``runs/heuristics/<task>_<variant>.json``). ``heuristic.source=file.py:Class`` evaluates user code.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig

from torchrl_sherpa.heuristics import build_heuristic
from torchrl_sherpa.training import evaluate_heuristic
from torchrl_sherpa.training.run_eval import check_counts


@hydra.main(config_path="config", config_name="eval_heuristic", version_base="1.3")
def main(cfg: DictConfig) -> None:
    t0 = time.perf_counter()
    try:  # bad input (an unknown task / variant / source, a count below 1): one line, exit 2
        check_counts(cfg.episodes, cfg.num_envs)
        heuristic = build_heuristic(cfg.env.task, cfg.heuristic.variant, cfg.heuristic.source, seed=cfg.seed)
    except (ValueError, FileNotFoundError) as err:
        print(f"eval_heuristic: {err}", file=sys.stderr)
        sys.exit(2)
    result = evaluate_heuristic(  # what fails while the episodes play keeps its traceback
        cfg.env.task, cfg.heuristic.variant, cfg.episodes, seed=cfg.seed, num_envs=cfg.num_envs,
        source=cfg.heuristic.source, heuristic=heuristic,
    )
    result["wall_time_s"] = time.perf_counter() - t0
    out = Path(cfg.out or f"runs/heuristics/{cfg.env.task}_{result['variant']}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    if result["nonfinite_action_steps"]:
        print(f"eval_heuristic: the heuristic acted with non-finite actions (NaN or inf) on "
              f"{result['nonfinite_action_steps']} steps: its rate below is not meaningful.", file=sys.stderr)
    print(
        f"{result['task']} {result['variant']}: {100 * result['success']:.1f}% "
        f"(95% CI {100 * result['ci95'][0]:.1f}-{100 * result['ci95'][1]:.1f}) over {result['episodes']} episodes -> {out}"
    )


if __name__ == "__main__":
    main()
