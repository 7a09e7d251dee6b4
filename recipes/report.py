"""Tables and learning curves from runs: ``python recipes/report.py runs/ --out report/``.

Writes ``report/report.md`` (Table I / Table II-style markdown, Max and AUC as mean ± std over
seeds, Norm), ``curves_<task>.png`` (Fig. 3), ``segments_<task>.png`` (Fig. 4, where
``sherpa-seg<n>`` runs exist), ``heuristics_<task>.png`` (Fig. 5, where runs with both heuristic
variants exist), ``milestones_<task>.png`` (where episodes stall) and ``critics_<task>.png``
(each run's critic loss and, where logged, its critic range), the presets, final-actor (the
actor against its heuristic on the same 500 episodes) and milestone tables where runs have an
``eval_*.json``, and ``results.json``. ``--wandb`` also logs the tables (``wandb.Table``) and
figures to a W&B run (offline without an API key, or with ``WANDB_MODE=offline``).

``--archive`` first copies every run's record (configs, summaries, ``eval_*.json``, logs, CSV
scalars; no checkpoints or videos) into ``<out>/runs/``, beside what earlier archives put there,
and reports from that copy: ``python recipes/report.py <out>/runs --out <out>`` regenerates the
same tables after the run directories are gone.
"""

from __future__ import annotations

import argparse
import os
import sys

from torchrl_sherpa.report import write_report
from torchrl_sherpa.training.rundir import archive_runs


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", help="runs directory (searched recursively for summary.json)")
    p.add_argument("--out", default="report", help="output directory (default: report/)")
    p.add_argument("--variant", default="superior", help="heuristic variant of Table I/II, Fig. 3/4")
    p.add_argument("--wandb", action="store_true", help="also log tables and figures to W&B")
    p.add_argument("--project", default="torchrl_sherpa", help="W&B project")
    p.add_argument("--name", default=None, help="W&B run name (default: report)")
    p.add_argument("--archive", action="store_true",
                   help="copy each run's record (no checkpoints) to <out>/runs/ first and report from there")
    args = p.parse_args(argv)
    runs = args.runs
    if args.archive:
        runs = os.path.join(args.out, "runs")
        try:
            records = archive_runs(args.runs, runs)
        except (FileNotFoundError, ValueError) as err:
            print(f"report: {err}", file=sys.stderr)
            return 2
        left = sum(len(r["left_out"]) for r in records)
        print(f"report: archived {len(records)} run records from {args.runs} to {runs}"
              + (f" ({left} files over the size cap left out: see their record.json)" if left else ""))
    run = None
    if args.wandb:
        import wandb

        from torchrl_sherpa.training.loggers import wandb_mode

        mode = wandb_mode(where=args.out)
        os.makedirs(args.out, exist_ok=True)
        run = wandb.init(project=args.project, name=args.name or "report", job_type="report",
                         dir=args.out, mode=mode)
    try:
        result = write_report(runs, args.out, variant=args.variant, wandb_run=run)
    except (FileNotFoundError, ValueError) as err:  # no runs, or a --variant no run used
        print(f"report: {err}", file=sys.stderr)
        return 2
    finally:
        if run is not None:
            run.finish()
    print(f"report: {result['runs']} runs -> {os.path.join(args.out, 'report.md')} "
          f"({len(result['tables'])} tables, {len(result['figures'])} figures)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
