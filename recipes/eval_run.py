"""Success rate of a trained run's actor: ``python recipes/eval_run.py run=runs/<task>/<label>/<variant>/seed<seed> episodes=500``.

Plays the actor of the run's latest checkpoint (``checkpoint=<ckpt dir>`` for another), alone
and deterministic, on ``episodes`` seeded episodes; ``heuristic=true`` also plays the run's
heuristic on the same episodes. Prints the rates with 95% Wilson intervals and writes them as
JSON (``out=...``, default ``<run>/eval_<frames>frames_<episodes>ep_seed<seed>.json``, with
``_<n>envs`` before ``.json`` for another ``num_envs`` than 10; a file there that holds more, such
as the heuristic's play or the per-episode outcomes, is kept and the result goes beside it).
``outcomes=true`` also says how the episodes went: steps to success, discounted return (at
``gamma=``, default the run's ``optim.gamma``), near misses, and per-episode figures in the JSON.
Both players' episodes are checked against the heuristic's milestone conditions: the share of
episodes that reached each is printed and written (``milestones_reached``): where they stall.
"""

from __future__ import annotations

import sys
import time

import hydra
from omegaconf import DictConfig

from torchrl_sherpa.checkpoint import CheckpointError
from torchrl_sherpa.training import RunDir, evaluate_run


def _line(name: str, r: dict) -> str:
    lo, hi = r["ci95"]
    return f"{name}: {100 * r['success']:.1f}% (95% CI {100 * lo:.1f}-{100 * hi:.1f}) over {r['episodes']} episodes"


def _milestones_line(r: dict, names: list[str]) -> str:
    shares = r.get("milestones_reached") or []
    return "  milestones reached: " + ", ".join(f"{n} {100 * s:.0f}%" for n, s in zip(names, shares))


def _outcomes_line(o: dict) -> str:
    first = o.get("mean_steps_to_success", o["mean_steps_success"])  # older results: the episode length
    steps = "-" if first is None else f"{first:.1f}"
    return (f"mean discounted return (gamma {o['gamma']}) {o['mean_discounted_return']:.2f}, "
            f"steps to success {steps}, failures {o['failures']} ({o['near_misses']} came within "
            f"{o['near']} of the goal)")


@hydra.main(config_path="config", config_name="eval_run", version_base="1.3")
def main(cfg: DictConfig) -> None:
    if not cfg.run:
        print("eval_run: give the run directory: run=runs/<task>/<label>/<variant>/seed<seed>", file=sys.stderr)
        sys.exit(2)
    t0 = time.perf_counter()
    try:
        result = evaluate_run(cfg.run, cfg.episodes, seed=cfg.seed, num_envs=cfg.num_envs,
                              checkpoint=cfg.checkpoint, heuristic=cfg.heuristic, device=cfg.device,
                              outcomes=cfg.outcomes, gamma=cfg.gamma,
                              heuristic_cache=cfg.get("heuristic_cache"))
    except (FileNotFoundError, ValueError, CheckpointError) as err:  # bad input: one line, exit 2
        print(f"eval_run: {err}", file=sys.stderr)
        sys.exit(2)
    result["wall_time_s"] = time.perf_counter() - t0
    out = RunDir(cfg.run).write_eval(result, cfg.out)
    print(_line(f"{result['task']} {result['label']} actor at {result['frames']} frames", result))
    names = result.get("milestone_names") or []
    if names:
        print(_milestones_line(result, names))
    if "outcomes" in result:
        print("  " + _outcomes_line(result["outcomes"]))
    if "heuristic" in result:
        print(_line(f"{result['task']} heuristic ({result['heuristic']['variant']})", result["heuristic"]))
        if names and result["heuristic"].get("milestones_reached"):
            print(_milestones_line(result["heuristic"], names))
        if "outcomes" in result["heuristic"]:
            print("  " + _outcomes_line(result["heuristic"]["outcomes"]))
    if "paired" in result:
        p = result["paired"]
        print(f"same episodes: both {p['both']}, actor only {p['actor_only']}, heuristic only "
              f"{p['heuristic_only']}, neither {p['neither']} (exact McNemar p = {p['mcnemar_p']:.3g})")
    print(f"-> {out}")


if __name__ == "__main__":
    main()
