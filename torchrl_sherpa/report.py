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

Tables I and II and the figures are read from ``summary.json`` files: ``task``, ``label``,
``variant``, ``seed``, ``eval_curve``, ``max_success``, ``auc``, ``heuristic_success``. The
presets, final-actor and milestone tables (:mod:`~torchrl_sherpa.screening`) also read each
run's final 500-episode ``eval_*.json`` (``recipes/eval_run.py``).

Examples:
    >>> fmt(83.8, 2.5, 1), fmt(43.8, None, 2)
    ('83.8 ± 2.5', '43.80')
"""

from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from torchrl_sherpa.envs import TASKS
from torchrl_sherpa.metrics import norm_scores
from torchrl_sherpa.screening import final_table, lever_table, milestone_curves, milestone_table, runs_in_progress
from torchrl_sherpa.training.labels import DEFAULT_SEGMENTS, parse_method_label, split_segments
from torchrl_sherpa.training.methods import get_method
from torchrl_sherpa.training.rundir import RunDir

__all__ = ["Cell", "collect", "fmt", "load_summaries", "mixed_budgets", "table_i", "table_ii", "write_report"]

log = logging.getLogger(__name__)

#: method order of the tables (others follow alphabetically): Table I's IL, RL, RL+Heu blocks
ORDER = ("bc", "gail", "airl", "iq_learn", "valuedice", "demodice",
         "sac_her", "td3_her", "rlingua", "herpa", "herpa+pr", "sherpa", "sherpa+pr")
CATEGORIES = ("IL", "RL", "RL+Heu", "Heuristic")  # Table I's groups (each method's ``category``)


def category(label: str) -> str:
    """The Table I group of a method label (its registry entry's ``category``; ``–`` if unknown).

    Examples:
        >>> category("bc"), category("sac_her"), category("sherpa+pr"), category("mystery")
        ('IL', 'RL', 'RL+Heu', '–')
    """
    try:
        return get_method(parse_method_label(label)["method"]).category
    except ValueError:
        return "–"
ABLATION = ("herpa", "sherpa", "herpa+pr", "sherpa+pr")  # Table II columns


def _is_ablation(label: str) -> bool:
    """A label with a non-default segment count (``sherpa-seg5``)."""
    return split_segments(label)[1] != DEFAULT_SEGMENTS


def load_summaries(root: str | os.PathLike) -> list[dict]:
    """Every ``summary.json`` under ``root``, read as a :class:`~torchrl_sherpa.training.RunSummary`
    (unreadable or malformed ones are skipped with a warning naming the file). A copied record
    (``report.py --archive``) gives its original's modification time: a git checkout keeps none."""
    out = []
    for path in sorted(Path(root).rglob("summary.json")):
        try:
            rd = RunDir(path.parent)
            s = rd.read_summary().to_dict()
            mtime = ((rd.record() or {}).get("mtimes") or {}).get(path.name, path.stat().st_mtime)
            s["_path"], s["_mtime"] = str(path.parent), float(mtime)
            out.append(s)
        except (OSError, ValueError, TypeError) as err:
            log.warning("skipping %s: %s", path, err)
    return out


def _preferred(a: dict, b: dict) -> dict:
    """Of two summaries of one (task, label, variant, seed): the one that ran more frames, then the newer file."""
    return max((a, b), key=lambda s: (int(s.get("total_frames") or 0), float(s.get("_mtime", 0.0))))


@dataclass
class Cell:
    """The seeds of one (task, label, variant).

    Examples:
        >>> c = Cell("FetchPush-v4", "sherpa", "inferior", [{"seed": 0, "final": 56.0}, {"seed": 1, "final": 67.2}])
        >>> c.seeds, [round(x, 1) for x in c.stat("final")]
        ([0, 1], [61.6, 7.9])
    """

    task: str
    label: str
    variant: str
    runs: list = field(default_factory=list)

    @property
    def seeds(self) -> list[int]:
        return [int(r["seed"]) for r in self.runs]

    def stat(self, key: str) -> tuple[float, float | None]:
        """Mean and sample std (``None`` for one seed) of a per-seed scalar; seeds without it (missing,
        ``None`` or NaN: a run with no evaluation) are left out, and with none it is NaN."""
        vals = np.array([float(r[key]) for r in self.runs if r.get(key) is not None], dtype=float)
        vals = vals[~np.isnan(vals)]
        if vals.size == 0:
            return float("nan"), None
        return float(vals.mean()), (float(vals.std(ddof=1)) if vals.size > 1 else None)

    def curve(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mean and std (over seeds) of the success curve in %, on the union of eval frames.

        Each seed's curve is linearly interpolated (held constant past its ends), as in eq. 12.
        """
        return _mean_over_seeds([(np.asarray(r["eval_curve"]["frames"], float),
                                  100 * np.asarray(r["eval_curve"]["success"], float)) for r in self.runs])


def _mean_over_seeds(curves: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(grid, mean, std)`` of per-seed ``(frames, values)`` curves on the union of their frames,
    each linearly interpolated (held constant past its ends); the std is 0 for one seed."""
    grid = np.unique(np.concatenate([f for f, _ in curves]))
    ys = np.stack([np.interp(grid, f, y) for f, y in curves])
    return grid, ys.mean(0), ys.std(0, ddof=1) if len(ys) > 1 else np.zeros_like(grid)


def collect(summaries: Iterable[dict], duplicates: list | None = None) -> dict[tuple[str, str, str], Cell]:
    """Groups summaries by ``(task, label, variant)``.

    A seed present twice (two run directories of one run, e.g. copied) keeps the summary that
    ran more frames, then the newer file (:func:`_preferred`); each such case is logged and,
    when ``duplicates`` is a list, appended to it as ``(kept path, dropped path)``.
    """
    cells: dict[tuple[str, str, str], Cell] = {}
    for s in summaries:
        key = (s["task"], s["label"], s["variant"])
        cell = cells.setdefault(key, Cell(*key))
        same = [r for r in cell.runs if int(r["seed"]) == int(s["seed"])]
        if same:
            kept = _preferred(same[0], s)
            dropped = s if kept is same[0] else same[0]
            log.warning("two summaries of %s seed %s: keeping %s, dropping %s", "/".join(key), s["seed"],
                        kept.get("_path"), dropped.get("_path"))
            if duplicates is not None:
                duplicates.append((kept.get("_path"), dropped.get("_path")))
            s = kept
        cell.runs = [r for r in cell.runs if int(r["seed"]) != int(s["seed"])] + [s]
    for cell in cells.values():
        cell.runs.sort(key=lambda r: int(r["seed"]))
    return cells


def fmt(mean: float, std: float | None, digits: int) -> str:
    """``mean ± std`` (just ``mean`` for one seed, ``–`` for no value)."""
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "–"
    return f"{mean:.{digits}f}" + ("" if std is None else f" ± {std:.{digits}f}")


def _sort_labels(labels: Iterable[str]) -> list[str]:
    labels = set(labels)
    known = [m for m in ORDER if m in labels]
    return known + sorted(labels - set(known))


def _tasks(cells) -> list[str]:
    return sorted({k[0] for k in cells})


def heuristic_success(cells, task: str, variant: str) -> tuple[float, float | None]:
    """The heuristic's success on ``task``: its own runs if any, else what the learning runs measured."""
    own = cells.get((task, "heuristic", variant))
    if own is not None:
        return own.stat("max_success")
    vals = [r["heuristic_success"] for (t, lab, v), c in cells.items() if t == task and v == variant
            for r in c.runs if r.get("heuristic_success") is not None]
    if not vals:
        return float("nan"), None
    return float(np.mean(vals)), (float(np.std(vals, ddof=1)) if len(vals) > 1 else None)


def _markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def table_i(cells, variant: str = "superior") -> tuple[list[str], list[list[str]]]:
    """Table I: methods × tasks (Max, AUC), Norm, category (IL, RL, RL+Heu, each block in that
    order), and a heuristic row. Segment ablations and presets are left out. Norm is taken over
    the tasks every listed method ran (all of them in a complete table; the column's header
    names them otherwise, and it is "–" where no task is common)."""
    tasks = _tasks(cells)
    labels = _sort_labels(lab for (t, lab, v) in cells
                          if v == variant and lab != "heuristic" and not _is_ablation(lab) and "@" not in lab)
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
        tasks = [t for t in _tasks(cells) if _long_horizon(t) == long]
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


def _plot_cells(ax, cells_and_names, colors=None) -> None:
    for i, (cell, name) in enumerate(cells_and_names):
        x, m, s = cell.curve()
        n = len(cell.runs)
        line, = ax.plot(x, m, label=f"{name} ({n} seed{'s' if n != 1 else ''})", color=None if colors is None else colors[i])
        ax.fill_between(x, m - s, m + s, alpha=0.2, color=line.get_color())


def _figure(title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    ax.set_title(title)
    ax.set_xlabel("env steps")
    ax.set_ylabel("eval success (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    return fig, ax


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.axes[0].legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_curves(cells, task: str, variant: str, path: Path) -> Path | None:
    """Fig. 3: one line per method (mean ± std over seeds), the heuristic as a horizontal line."""
    labels = _sort_labels(lab for (t, lab, v) in cells if t == task and v == variant
                          and lab != "heuristic" and not _is_ablation(lab))
    if not labels:
        return None
    fig, ax = _figure(f"{task} ({variant} heuristic)")
    _plot_cells(ax, [(cells[(task, lab, variant)], lab) for lab in labels])
    h, _ = heuristic_success(cells, task, variant)
    if not math.isnan(h):
        ax.axhline(h, color="k", ls="--", lw=1, label=f"heuristic ({h:.1f}%)")
    return _save(fig, path)


def _segment_runs(cells, task: str, variant: str, base: str) -> dict[int, Cell]:
    runs = {}
    for (t, lab, v), c in cells.items():
        b, n = split_segments(lab)
        if t == task and v == variant and b == base:
            runs[n] = c
    return runs


def _segment_bases(cells, variant: str) -> list[str]:
    """Labels with a segment ablation (``sherpa``, ``sherpa+pr``): those with some ``-seg<n>`` run."""
    return sorted({split_segments(lab)[0] for (_, lab, v) in cells if v == variant and _is_ablation(lab)})


def plot_segments(cells, task: str, variant: str, path: Path, base: str = "sherpa") -> Path | None:
    """Fig. 4: ``base`` with n segments (``base-seg<n>``; ``base`` itself is n = 2); ``None`` without ablation runs."""
    runs = _segment_runs(cells, task, variant, base)
    if len(runs) < 2:
        return None
    fig, ax = _figure(f"{task}: number of segments ({base})")
    _plot_cells(ax, [(runs[n], f"n = {n}") for n in sorted(runs)])
    return _save(fig, path)


def _variants(cells, task: str, label: str) -> list[str]:
    """The heuristic variants ``label`` ran on ``task``, sorted."""
    return sorted(v for (t, lab, v) in cells if t == task and lab == label)


def _suffix(label: str) -> str:
    """``""`` for ``sherpa``, ``"_<label>"`` otherwise: how a figure's file name names its label."""
    return "" if label == "sherpa" else f"_{label}"


def plot_heuristics(cells, task: str, path: Path, label: str = "sherpa") -> Path | None:
    """Fig. 5: ``label`` trained with each heuristic variant, and each heuristic's success."""
    variants = _variants(cells, task, label)
    if len(variants) < 2:
        return None
    fig, ax = _figure(f"{task}: heuristic quality")
    _plot_cells(ax, [(cells[(task, label, v)], f"{label}, {v}") for v in variants])
    for i, v in enumerate(variants):
        h, _ = heuristic_success(cells, task, v)
        if not math.isnan(h):
            ax.axhline(h, color=f"C{i}", ls="--", lw=1, label=f"heuristic {v} ({h:.1f}%)")
    return _save(fig, path)


def _mean_curves(runs: list[dict]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per milestone, the mean share in % over the seeds that logged it, on the union of their
    eval frames (:func:`_mean_over_seeds`), in the first seed's order."""
    per_seed = [c for c in (milestone_curves(r) for r in runs) if c]
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name in dict.fromkeys(n for c in per_seed for n in c):
        grid, mean, _ = _mean_over_seeds([c[name] for c in per_seed if name in c])
        out[name] = grid, 100 * mean
    return out


def plot_milestones(cells, task: str, variant: str, path: Path) -> Path | None:
    """Where the in-run evaluations stall: one panel per label, the share of eval episodes in which
    each of the heuristic's milestone conditions held (mean over seeds, from the runs' logged
    ``eval/milestone/<name>``) over env steps, with the eval success and the heuristic's success;
    ``None`` if no run of ``task`` logged milestones."""
    panels = []
    for lab in _sort_labels(lab for (t, lab, v) in cells if t == task and v == variant and lab != "heuristic"):
        curves = _mean_curves(cells[(task, lab, variant)].runs)
        if curves:
            panels.append((lab, curves))
    if not panels:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(max(6.0, 4.5 * cols), 3.6 * rows + 0.4), dpi=100,
                             squeeze=False, sharey=True)
    h, _ = heuristic_success(cells, task, variant)
    for ax, (lab, curves) in zip(axes.flat, panels):
        for i, (name, (x, y)) in enumerate(curves.items()):
            ax.plot(x, y, color=f"C{i}", label=name)
        x, m, _ = cells[(task, lab, variant)].curve()
        ax.plot(x, m, color="k", lw=2, label="success")
        if not math.isnan(h):
            ax.axhline(h, color="k", ls="--", lw=1, label=f"heuristic ({h:.1f}%)")
        n = len(cells[(task, lab, variant)].runs)
        ax.set_title(f"{lab} ({n} seed{'s' if n != 1 else ''})", fontsize=10)
        ax.set_xlabel("env steps")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 1000:g}k" if v else "0"))
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("eval episodes (%)")
    fig.suptitle(f"{task}: milestones reached in the in-run evaluations\n({variant} heuristic)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _variant_key(label: str) -> str:
    """The table name of ``label``'s Fig. 5 table: ``heuristic_variants`` for ``sherpa``, else suffixed."""
    return "heuristic_variants" if label == "sherpa" else f"heuristic_variants:{label}"


def _variant_labels(cells) -> list[str]:
    """The labels that ran two or more heuristic variants on one task (Fig. 5), ``sherpa`` first."""
    labels = {lab for (t, lab, _) in cells if lab != "heuristic" and len(_variants(cells, t, lab)) > 1}
    return sorted(labels, key=lambda lab: (lab != "sherpa", lab))


def _variant_table(cells, label: str = "sherpa"):
    tasks = [t for t in _tasks(cells) if len(_variants(cells, t, label)) > 1]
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
    per = {(t, b): _segment_runs(cells, t, variant, b) for b in _segment_bases(cells, variant) for t in _tasks(cells)}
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


def mixed_budgets(cells: dict[tuple[str, str, str], Cell]) -> list[str]:
    """One line per (task, label, variant) whose seeds ran different ``total_frames``: a cell
    of Table I then averages runs of different lengths.

    Examples:
        >>> c = Cell("PandaPush-v3", "sherpa", "superior", [{"seed": 0, "total_frames": 50000},
        ...                                                  {"seed": 1, "total_frames": 100000}])
        >>> mixed_budgets({("PandaPush-v3", "sherpa", "superior"): c})
        ['PandaPush-v3 / sherpa / superior: seed 0 50000, seed 1 100000 frames']
    """
    lines = []
    for (task, label, variant), cell in sorted(cells.items()):
        frames = [int(r.get("total_frames") or 0) for r in cell.runs]
        if len(set(frames)) > 1:
            seeds = ", ".join(f"seed {s} {f}" for s, f in sorted(zip(cell.seeds, frames)))
            lines.append(f"{task} / {label} / {variant}: {seeds} frames")
    return lines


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
                    ("final", final_table(cells)), ("milestones", milestone_table(cells))):
        if t is not None:
            tables[name] = t
    figures: list[Path] = []
    for task in _tasks(cells):
        safe = task.replace("/", "_")
        seg = [plot_segments(cells, task, variant, out / f"segments_{safe}{_suffix(b)}.png", b)
               for b in _segment_bases(cells, variant)]
        fig5 = [plot_heuristics(cells, task, out / f"heuristics_{safe}{_suffix(lab)}.png", lab) for lab in fig5_labels]
        stall = plot_milestones(cells, task, variant, out / f"milestones_{safe}.png")
        for fig in (plot_curves(cells, task, variant, out / f"curves_{safe}.png"), *seg, *fig5, stall):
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
