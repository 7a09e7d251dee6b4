"""The report's figures (PNG, matplotlib's Agg backend), drawn from :class:`~torchrl_sherpa.cells.Cell` objects.

* :func:`plot_curves`: Fig. 3, one line per method (mean ± std over seeds), the heuristic as a line;
* :func:`plot_segments`: Fig. 4, a label with n segments (``<label>-seg<n>``);
* :func:`plot_heuristics`: Fig. 5, a label trained with each heuristic variant;
* :func:`plot_milestones`: where episodes stall, the share of in-run eval episodes at each of the
  heuristic's milestones over env steps, one panel per label;
* :func:`plot_critics`: the critics over env steps, one panel per label and a line per seed: the
  critic loss (where a method logs one: BC, ValueDICE and DemoDICE do not) and, where a run logged
  ``critic/*`` (:class:`~torchrl_sherpa.training.observers.CriticRange`), the largest and smallest value on the
  update batch against the return range: a diverged critic shows here.

Each returns the path it wrote, or ``None`` where its runs do not exist.

Examples:
    >>> import tempfile
    >>> from torchrl_sherpa.cells import Cell
    >>> run = {"seed": 0, "eval_curve": {"frames": [0, 1000], "success": [0.0, 0.5]}, "heuristic_success": 0.9}
    >>> cells = {("FetchReach-v4", "sherpa", "superior"): Cell("FetchReach-v4", "sherpa", "superior", [run])}
    >>> plot_curves(cells, "FetchReach-v4", "superior", Path(tempfile.mkdtemp()) / "c.png").name
    'c.png'
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from torchrl_sherpa.cells import (
    heuristic_success,
    run_scalar,
    is_ablation,
    mean_over_seeds,
    segment_runs,
    sort_labels,
    variants_of,
)
from torchrl_sherpa.screening import milestone_curves

__all__ = ["plot_critics", "plot_curves", "plot_heuristics", "plot_milestones", "plot_segments"]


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
    labels = sort_labels(lab for (t, lab, v) in cells if t == task and v == variant
                         and lab != "heuristic" and not is_ablation(lab))
    if not labels:
        return None
    fig, ax = _figure(f"{task} ({variant} heuristic)")
    _plot_cells(ax, [(cells[(task, lab, variant)], lab) for lab in labels])
    h, _ = heuristic_success(cells, task, variant)
    if not math.isnan(h):
        ax.axhline(h, color="k", ls="--", lw=1, label=f"heuristic ({h:.1f}%)")
    return _save(fig, path)


def plot_segments(cells, task: str, variant: str, path: Path, base: str = "sherpa") -> Path | None:
    """Fig. 4: ``base`` with n segments (``base-seg<n>``; ``base`` itself is n = 2); ``None`` without ablation runs."""
    runs = segment_runs(cells, task, variant, base)
    if len(runs) < 2:
        return None
    fig, ax = _figure(f"{task}: number of segments ({base})")
    _plot_cells(ax, [(runs[n], f"n = {n}") for n in sorted(runs)])
    return _save(fig, path)


def plot_heuristics(cells, task: str, path: Path, label: str = "sherpa") -> Path | None:
    """Fig. 5: ``label`` trained with each heuristic variant, and each heuristic's success."""
    variants = variants_of(cells, task, label)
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
    eval frames (:func:`mean_over_seeds`), in the first seed's order."""
    per_seed = [c for c in (milestone_curves(r) for r in runs) if c]
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name in dict.fromkeys(n for c in per_seed for n in c):
        grid, mean, _ = mean_over_seeds([c[name] for c in per_seed if name in c])
        out[name] = grid, 100 * mean
    return out


def plot_milestones(cells, task: str, variant: str, path: Path) -> Path | None:
    """Where the in-run evaluations stall: one panel per label, the share of eval episodes in which
    each of the heuristic's milestone conditions held (mean over seeds, from the runs' logged
    ``eval/milestone/<name>``) over env steps, with the eval success and the heuristic's success;
    ``None`` if no run of ``task`` logged milestones."""
    panels = []
    for lab in sort_labels(lab for (t, lab, v) in cells if t == task and v == variant and lab != "heuristic"):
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


def _return_range(run: dict) -> tuple[float, float] | None:
    """The run's return range (:func:`~torchrl_sherpa.training.levers.target_clip_range`) from the
    config beside its summary; ``None`` if that cannot be read (missing or malformed) or γ >= 1."""
    import yaml

    from torchrl_sherpa.training.levers import target_clip_range
    from torchrl_sherpa.training.rundir import RunDir

    try:
        cfg = RunDir(run.get("_path") or run.get("run_dir") or ".").current_config()
        return target_clip_range(cfg) if float(cfg.optim.gamma) < 1.0 else None
    except (ValueError, OSError, AttributeError, KeyError, TypeError, ZeroDivisionError, yaml.YAMLError):
        return None


def _finite(x: np.ndarray, y: np.ndarray, positive: bool = False) -> tuple[np.ndarray, np.ndarray]:
    keep = np.isfinite(y) & (y > 0) if positive else np.isfinite(y)
    return x[keep], y[keep]


def plot_critics(cells, task: str, variant: str, path: Path) -> Path | None:
    """The critics of every run of ``task``: one column per label, a line per seed. Top row: the
    critic loss (``loss_qvalue``) on one log scale for every panel, drawn from its finite positive
    values, a non-finite loss as a red cross on the panel's top edge; labels whose loss is never
    positive (IQ-Learn's is negative by design) and those that log none (BC, ValueDICE,
    DemoDICE) have no panel. Bottom row, where runs logged ``critic/*``: the largest (solid) and
    smallest (dashed) critic value on the update batch, symlog scale, with the return range's
    edges as grey lines where the run's config gives them. ``None`` if no run of ``task`` has a
    positive critic loss."""
    panels = []
    for lab in sort_labels(lab for (t, lab, v) in cells if t == task and v == variant and lab != "heuristic"):
        runs = [(int(r["seed"]), r, run_scalar(r, "loss_qvalue")) for r in cells[(task, lab, variant)].runs]
        runs = [(seed, r, loss) for seed, r, loss in runs if loss is not None and _finite(*loss, positive=True)[0].size]
        if runs:
            panels.append((lab, runs))
    if not panels:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    cols = min(4, len(panels))
    blocks = -(-len(panels) // cols)
    ranged = [any(run_scalar(r, "critic/q_max") is not None for k in range(b * cols, min((b + 1) * cols, len(panels)))
                  for _, r, _ in panels[k][1]) for b in range(blocks)]
    first_row = [sum(1 + int(x) for x in ranged[:b]) for b in range(blocks)]  # a value row only where a panel has one
    rows = first_row[-1] + 1 + int(ranged[-1])
    fig, axes = plt.subplots(rows, cols, figsize=(max(6.0, 4.0 * cols), 3.0 * rows + 0.5), dpi=100, squeeze=False)
    steps = FuncFormatter(lambda v, _: f"{v / 1000:g}k" if v else "0")
    losses = np.concatenate([_finite(*loss, positive=True)[1] for _, runs in panels for _, _, loss in runs])
    shared = (float(losses.min()) / 1.5, float(losses.max()) * 1.5)  # one scale: a diverged run stands out
    for k, (lab, runs) in enumerate(panels):
        top = axes[first_row[k // cols], k % cols]
        for i, (seed, r, (x, y)) in enumerate(sorted(runs, key=lambda t: t[0])):
            fx, fy = _finite(x, y, positive=True)
            top.plot(fx, fy, color=f"C{i}", lw=1, marker="." if fx.size == 1 else None, label=f"seed {seed}")
            bad = x[~np.isfinite(y)]
            if bad.size:
                top.plot(bad, np.full(bad.size, shared[1]), "x", color="red", ms=6, clip_on=False,
                         label=f"seed {seed} non-finite")
        top.set_yscale("log")
        top.set_ylim(*shared)
        top.set_title(lab, fontsize=9)
        top.set_ylabel("critic loss", fontsize=8)
        if ranged[k // cols]:
            low = axes[first_row[k // cols] + 1, k % cols]
            edges, drawn = set(), False
            for i, (seed, r, _) in enumerate(sorted(runs, key=lambda t: t[0])):
                hi, lo = run_scalar(r, "critic/q_max"), run_scalar(r, "critic/q_min")
                if hi is not None and lo is not None:
                    for curve, ls, name in ((hi, "-", "max"), (lo, "--", "min")):
                        fx, fy = _finite(*curve)
                        low.plot(fx, fy, color=f"C{i}", lw=1, ls=ls, marker="." if fx.size == 1 else None,
                                 label=f"seed {seed} {name}")
                    drawn = True
                    edges.update(_return_range(r) or ())
            for e in edges:
                low.axhline(e, color="0.5", lw=0.8)
            low.set_yscale("symlog", linthresh=10.0)
            low.set_ylabel("critic value", fontsize=8)
            low.xaxis.set_major_formatter(steps)
            low.grid(alpha=0.3)
            if drawn:
                low.legend(fontsize=6, loc="best")
            else:
                low.set_visible(False)
        top.xaxis.set_major_formatter(steps)
        top.grid(alpha=0.3)
        top.legend(fontsize=7, loc="best")
    for k in range(len(panels), blocks * cols):
        for j in range(1 + int(ranged[-1])):
            axes[first_row[-1] + j, k % cols].set_visible(False)
    fig.suptitle(f"{task}: the critics over env steps ({variant} heuristic)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.98))  # room for the title
    fig.savefig(path)
    plt.close(fig)
    return path
