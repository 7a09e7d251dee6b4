"""Tables and figures of the paper from a directory of runs (each with its ``summary.json``).

* **Table I** style: one row per method label, per task Max and AUC (eq. 12) as mean ± std over
  seeds, and Norm (:func:`~torchrl_sherpa.metrics.norm_scores` of the mean AUCs); a last row gives
  the heuristic's success.
* **Table II** style: one row per task, HERPA / SHERPA / HERPA+PR / SHERPA+PR columns (those
  present), short- and long-horizon tasks apart.
* **Fig. 3** style learning curves per task (mean ± std over seeds, one line per method, the
  heuristic as a horizontal line), **Fig. 4** (segment counts: ``sherpa-seg<n>`` and ``sherpa``)
  and **Fig. 5** (superior vs inferior heuristic: one table and figure per label that ran both,
  ``heuristics_<task>.png`` for ``sherpa``, ``heuristics_<task>_<label>.png`` for the others)
  where those runs exist.
* **Where episodes stall** (``milestones_<task>.png``): per label, the share of in-run eval
  episodes reaching each of the heuristic's milestone conditions over env steps, read from the
  runs' CSV scalars ``eval/milestone/<name>``.
* **The critics** (``critics_<task>.png``): per label and seed, the critic loss over env steps
  and, where logged, the critics' largest and smallest values against the return range.

Tables I and II and the curves are read from ``summary.json`` files: ``task``, ``label``,
``variant``, ``seed``, ``eval_curve``, ``max_success``, ``auc``, ``heuristic_success``; the
milestone and critics figures from the CSV scalars beside them (and each run's ``config.yaml``
for the return range). The
presets, final-actor and milestone tables (:mod:`~torchrl_sherpa.screening`) also read each
run's final 500-episode ``eval_*.json`` (``recipes/eval_run.py``); where those kept each
episode (``outcomes=true``), the actors of two labels are also paired with each other on the
same episodes (:func:`~torchrl_sherpa.screening.between_table`). The runs are read and
grouped by :mod:`torchrl_sherpa.cells`, the figures drawn by :mod:`torchrl_sherpa.figures`;
this module writes the tables and the report.

Examples:
    >>> fmt(83.8, 2.5, 1), fmt(43.8, None, 2)
    ('83.8 ± 2.5', '43.80')
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Sequence

from torchrl_sherpa.cells import (
    CATEGORIES,
    Cell,
    category,
    collect,
    fmt,
    heuristic_success,
    is_ablation,
    load_summaries,
    mixed_budgets,
    segment_bases,
    segment_runs,
    sort_labels,
    tasks_of,
    variants_of,
)
from torchrl_sherpa.envs import TASKS
from torchrl_sherpa.figures import plot_critics, plot_curves, plot_heuristics, plot_milestones, plot_segments
from torchrl_sherpa.metrics import norm_scores
from torchrl_sherpa.screening import (
    between_table,
    final_table,
    lever_table,
    milestone_table,
    runs_in_progress,
    speed_table,
)

__all__ = ["Cell", "collect", "fmt", "load_summaries", "mixed_budgets", "table_i", "table_ii", "write_report"]

ABLATION = ("herpa", "sherpa", "herpa+pr", "sherpa+pr")  # Table II columns


def _markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def table_i(cells, variant: str = "superior") -> tuple[list[str], list[list[str]]]:
    """Table I: methods × tasks (Max, AUC), Norm, category (IL, RL, RL+Heu, each block in that
    order), and a heuristic row. Segment ablations and presets are left out. Norm is taken over
    the tasks every listed method ran (all of them in a complete table; the column's header
    names them otherwise, and it is "–" where no task is common)."""
    tasks = tasks_of(cells)
    labels = sort_labels(lab for (t, lab, v) in cells
                         if v == variant and lab != "heuristic" and not is_ablation(lab) and "@" not in lab)
    rank = {c: i for i, c in enumerate(CATEGORIES)}
    labels.sort(key=lambda lab: rank.get(category(lab), len(rank)))  # stable: ORDER within a block
    aucs = {lab: {t: cells[(t, lab, variant)].stat("auc")[0] for t in tasks
                  if (t, lab, variant) in cells and not math.isnan(cells[(t, lab, variant)].stat("auc")[0])}
            for lab in labels}  # a cell with no AUC (no evaluation) counts as a task the method did not run
    # Norm compares methods over the same tasks: in a table where some method lacks a task, it is
    # taken over the tasks every method ran (the header names them), so that no method scores 1
    # on a task it ran alone, nor 0 on one it did not run
    common = [t for t in tasks if all(t in row for row in aucs.values())]
    norms = norm_scores({lab: {t: row[t] for t in common} for lab, row in aucs.items()}) if common else {}
    norm_col = "Norm" if common == tasks else f"Norm over {', '.join(common) or 'no common task'}"
    header = ["method"] + [f"{t} {m}" for t in tasks for m in ("Max", "AUC")] + [norm_col, "category"]
    rows = []
    for lab in labels:
        row = [lab]
        for t in tasks:
            c = cells.get((t, lab, variant))
            row += [fmt(*c.stat("max_success"), 1), fmt(*c.stat("auc"), 2)] if c else ["–", "–"]
        rows.append(row + [f"{norms[lab]:.3f}" if lab in norms else "–", category(lab)])
    h = ["heuristic"]
    for t in tasks:
        h += [fmt(*heuristic_success(cells, t, variant), 1), "–"]
    rows.append(h + ["–", "Heuristic"])
    return header, rows


def _long_horizon(task: str) -> bool:
    spec = TASKS.get(task)
    return bool(spec and spec.long_horizon)


def table_ii(cells, variant: str = "superior") -> tuple[list[str], list[list[str]]] | None:
    """Table II: tasks × (HERPA, SHERPA, HERPA+PR, SHERPA+PR present) Max and AUC; ``None`` if none."""
    labels = [lab for lab in ABLATION if any(k[1] == lab and k[2] == variant for k in cells)]
    if not labels:
        return None
    header = ["task"] + [f"{lab} {m}" for lab in labels for m in ("Max", "AUC")]
    rows = []
    for group, long in (("*short-horizon*", False), ("*long-horizon*", True)):
        tasks = [t for t in tasks_of(cells) if _long_horizon(t) == long]
        if not tasks:
            continue
        rows.append([group] + [""] * (len(header) - 1))
        for t in tasks:
            row = [t]
            for lab in labels:
                c = cells.get((t, lab, variant))
                row += [fmt(*c.stat("max_success"), 1), fmt(*c.stat("auc"), 2)] if c else ["–", "–"]
            rows.append(row)
    return header, rows


def _suffix(label: str) -> str:
    """``""`` for ``sherpa``, ``"_<label>"`` otherwise: how a figure's file name names its label."""
    return "" if label == "sherpa" else f"_{label}"


def _variant_key(label: str) -> str:
    """The table name of ``label``'s Fig. 5 table: ``heuristic_variants`` for ``sherpa``, else suffixed."""
    return "heuristic_variants" if label == "sherpa" else f"heuristic_variants:{label}"


def _variant_labels(cells) -> list[str]:
    """The labels that ran two or more heuristic variants on one task (Fig. 5), ``sherpa`` first."""
    labels = {lab for (t, lab, _) in cells if lab != "heuristic" and len(variants_of(cells, t, lab)) > 1}
    return sorted(labels, key=lambda lab: (lab != "sherpa", lab))


def _variant_table(cells, label: str = "sherpa"):
    tasks = [t for t in tasks_of(cells) if len(variants_of(cells, t, label)) > 1]
    if not tasks:
        return None
    variants = sorted({v for (t, lab, v) in cells if lab == label and t in tasks})
    header = ["task"] + [f"{label} {v} {m}" for v in variants for m in ("Max", "AUC")] + [f"heuristic {v}" for v in variants]
    rows = []
    for t in tasks:
        row = [t]
        for v in variants:
            c = cells.get((t, label, v))
            row += [fmt(*c.stat("max_success"), 1), fmt(*c.stat("auc"), 2)] if c else ["–", "–"]
        rows.append(row + [fmt(*heuristic_success(cells, t, v), 1) for v in variants])
    return header, rows


def _segment_table(cells, variant: str):
    per = {(t, b): segment_runs(cells, t, variant, b) for b in segment_bases(cells, variant) for t in tasks_of(cells)}
    per = {k: d for k, d in per.items() if len(d) > 1}
    if not per:
        return None
    ns = sorted({n for d in per.values() for n in d})
    header = ["task", "method"] + [f"n={n} {m}" for n in ns for m in ("Max", "AUC")]
    rows = []
    for (t, b), d in sorted(per.items()):
        row = [t, b]
        for n in ns:
            c = d.get(n)
            row += [fmt(*c.stat("max_success"), 1), fmt(*c.stat("auc"), 2)] if c else ["–", "–"]
        rows.append(row)
    return header, rows


def write_report(
    root: str | os.PathLike, out: str | os.PathLike, variant: str = "superior", wandb_run=None
) -> dict:
    """Writes ``report.md`` (tables, figure links), PNG figures and ``results.json`` into ``out``.

    Args:
        root: a runs directory (searched recursively for ``summary.json``).
        out: output directory (created).
        variant: heuristic variant of Table I / II and Fig. 3 / 4 (Fig. 5 compares all).
        wandb_run: a ``wandb`` run; when given, each table is logged as a ``wandb.Table`` and
            each figure as a ``wandb.Image``.

    Returns:
        ``{"tables": {name: (header, rows)}, "figures": [paths], "runs": n}``.

    Raises:
        FileNotFoundError: no ``summary.json`` under ``root``.
        ValueError: no run under ``root`` used ``variant``.
    """
    summaries = load_summaries(root)
    if not summaries:
        found = len(list(Path(root).rglob("summary.json")))
        if found:
            raise FileNotFoundError(f"{found} summary.json file(s) under {root}, none readable as a run "
                                    "summary (each is named in a warning above).")
        raise FileNotFoundError(f"No summary.json under {root}: run a sweep first (recipes/sweep.py).")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    duplicates: list = []
    cells = collect(summaries, duplicates)
    variants = sorted({v for (_, _, v) in cells})
    if variant not in variants:
        raise ValueError(f"variant={variant!r}: no run under {root} used that heuristic variant; "
                         f"the runs there used {', '.join(variants)}.")
    tables = {"table_i": table_i(cells, variant)}
    fig5_labels = _variant_labels(cells)
    for name, t in (("table_ii", table_ii(cells, variant)), ("segments", _segment_table(cells, variant)),
                    *((_variant_key(lab), _variant_table(cells, lab)) for lab in fig5_labels),
                    ("levers", lever_table(cells, variant)),
                    ("final", final_table(cells)), ("speed", speed_table(cells)), ("between", between_table(cells)),
                    ("milestones", milestone_table(cells))):
        if t is not None:
            tables[name] = t
    figures: list[Path] = []
    for task in tasks_of(cells):
        safe = task.replace("/", "_")
        seg = [plot_segments(cells, task, variant, out / f"segments_{safe}{_suffix(b)}.png", b)
               for b in segment_bases(cells, variant)]
        fig5 = [plot_heuristics(cells, task, out / f"heuristics_{safe}{_suffix(lab)}.png", lab) for lab in fig5_labels]
        stall = plot_milestones(cells, task, variant, out / f"milestones_{safe}.png")
        critics = plot_critics(cells, task, variant, out / f"critics_{safe}.png")
        for fig in (plot_curves(cells, task, variant, out / f"curves_{safe}.png"), *seg, *fig5, stall, critics):
            if fig is not None:
                figures.append(fig)
    titles = {
        "table_i": f"Table I: Max (%) and AUC (%, eq. 12), mean ± std over seeds ({variant} heuristic); "
                   "Norm = mean over tasks of AUC / best AUC (over the tasks every method ran, when some lack one)",
        "table_ii": f"Table II: ablation of segments and phase rewards ({variant} heuristic)",
        "segments": f"Number of segments (Fig. 4; {variant} heuristic)",
        "heuristic_variants": "Heuristic quality (Fig. 5)",
        **{_variant_key(lab): f"Heuristic quality (Fig. 5): `{lab}`" for lab in fig5_labels if lab != "sherpa"},
        "levers": f"Presets beyond the paper (`<label>@<preset>`) beside their base ({variant} heuristic; "
                  "final actor and heuristic on the same eval_run episodes)",
        "final": "Final actor vs its heuristic on the same episodes (every run with an `eval_run ... heuristic=true`; "
                 "exact McNemar p per seed)",
        "speed": "How soon the episodes that the actor and its heuristic both solved were solved (the step of "
                 "the first success, from `eval_run ... heuristic=true outcomes=true`; pooled over seeds), and how "
                 "many episodes reached success at some step but not at the last (summed over seeds)",
        "between": "Final actors paired with each other on the same episodes (every two labels of a task, "
                   "heuristic and seed whose `eval_run` kept per-episode outcomes, `outcomes=true`; exact McNemar p)",
        "milestones": "Where episodes stall: the share of the final evaluation's episodes in which each of the "
                      "heuristic's milestone conditions held, actor / heuristic on the same episodes (mean over seeds; "
                      "the conditions are mutually exclusive, so a later one can hide an earlier one)",
    }
    seeds = [len(c.runs) for c in cells.values()]
    md = [f"# Results from `{root}`\n",
          f"{len(summaries)} runs; {min(seeds)}–{max(seeds)} seeds per (task, method, variant).\n"]
    for name, (header, rows) in tables.items():
        md += [f"## {titles[name]}\n", _markdown(header, rows)]
    progress = runs_in_progress(root)
    if progress:
        md.append("## Runs in progress (no summary yet; not in the tables above)\n")
        md.append(_markdown(["task", "label", "heuristic", "seed", "frames (last checkpoint)", "run"], progress))
    mixed = mixed_budgets(cells)
    if mixed:
        md.append("## Cells whose seeds ran different budgets\n")
        md.append("Their Max and AUC average runs of different lengths (each AUC over its own budget).\n")
        md += [f"- {line}\n" for line in mixed]
    if duplicates:
        md.append("## Duplicate runs\n")
        md.append("Two summaries of one seed: the one that ran more frames (then the newer file) is used.\n")
        md += [f"- kept `{k}`, dropped `{d}`\n" for k, d in duplicates]
    if figures:
        md.append("## Figures\n")
        md += [f"![{f.stem}]({f.name})\n" for f in figures]
    (out / "report.md").write_text("\n".join(md))
    results = {
        "runs": len(summaries),
        "duplicates": [{"kept": k, "dropped": d} for k, d in duplicates],
        "cells": [{"task": c.task, "label": c.label, "variant": c.variant, "seeds": c.seeds,
                   "max_success": c.stat("max_success"), "auc": c.stat("auc")} for c in cells.values()],
        "tables": {k: {"header": h, "rows": r} for k, (h, r) in tables.items()},
        "in_progress": progress,
        "mixed_budgets": mixed,
    }
    (out / "results.json").write_text(json.dumps(results, indent=2))
    if wandb_run is not None:
        import wandb

        wandb_run.log({f"report/{name}": wandb.Table(columns=list(h), data=[list(r) for r in rows])
                       for name, (h, rows) in tables.items()})
        wandb_run.log({f"report/{f.stem}": wandb.Image(str(f)) for f in figures})
    return {"tables": tables, "figures": figures, "runs": len(summaries)}
