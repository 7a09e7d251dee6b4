"""Runs grouped for the report: every ``summary.json`` under a directory, by (task, label, variant).

:func:`load_summaries` reads the runs, :func:`collect` groups their seeds into :class:`Cell` objects
(one per task, method label and heuristic variant), and the helpers here answer what the tables
(:mod:`torchrl_sherpa.report`) and the figures (:mod:`torchrl_sherpa.figures`) both ask of
them: the method order, the heuristic's success, the segment-ablation and heuristic-variant
runs, cells whose seeds ran different budgets.

Examples:
    >>> fmt(83.8, 2.5, 1), fmt(43.8, None, 2)
    ('83.8 ± 2.5', '43.80')
    >>> sort_labels(["sherpa+pr", "zeta", "sac_her", "sherpa"])
    ['sac_her', 'sherpa', 'sherpa+pr', 'zeta']
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from torchrl_sherpa.training.labels import DEFAULT_SEGMENTS, parse_method_label, split_segments
from torchrl_sherpa.training.methods import get_method
from torchrl_sherpa.training.rundir import RunDir

__all__ = ["CATEGORIES", "Cell", "ORDER", "category", "collect", "fmt", "heuristic_success", "is_ablation",
           "load_summaries", "mean_over_seeds", "mixed_budgets", "read_scalar_csv", "run_scalar", "scalar_files",
           "segment_bases", "segment_runs", "sort_labels", "tasks_of", "variants_of"]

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


def is_ablation(label: str) -> bool:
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
        return mean_over_seeds([(np.asarray(r["eval_curve"]["frames"], float),
                                 100 * np.asarray(r["eval_curve"]["success"], float)) for r in self.runs])


def mean_over_seeds(curves: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def sort_labels(labels: Iterable[str]) -> list[str]:
    """``labels`` without repeats, in :data:`ORDER`, the others after them alphabetically."""
    labels = set(labels)
    known = [m for m in ORDER if m in labels]
    return known + sorted(labels - set(known))


def tasks_of(cells) -> list[str]:
    """The tasks of ``cells``, sorted."""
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


def segment_runs(cells, task: str, variant: str, base: str) -> dict[int, Cell]:
    """``base``'s cells on ``task`` by segment count (``base`` itself is the default count, 2)."""
    runs = {}
    for (t, lab, v), c in cells.items():
        b, n = split_segments(lab)
        if t == task and v == variant and b == base:
            runs[n] = c
    return runs


def segment_bases(cells, variant: str) -> list[str]:
    """Labels with a segment ablation (``sherpa``, ``sherpa+pr``): those with some ``-seg<n>`` run."""
    return sorted({split_segments(lab)[0] for (_, lab, v) in cells if v == variant and is_ablation(lab)})


def variants_of(cells, task: str, label: str) -> list[str]:
    """The heuristic variants ``label`` ran on ``task``, sorted."""
    return sorted(v for (t, lab, v) in cells if t == task and lab == label)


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


def read_scalar_csv(*paths: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    r"""``(steps, values)`` of CSV logger files (``step,value`` lines), merged by step in the order
    given; a step logged twice (a run resumed past an evaluation it had logged, or a resume that
    logs under a new ``logger.exp_name``) keeps its last value; unreadable lines (a non-finite
    step among them) are skipped. Values may be ``nan`` or ``inf``: a diverged loss is data.

    Examples:
        >>> import tempfile
        >>> p = Path(tempfile.mkdtemp()) / "loss.csv"
        >>> _ = p.write_text("0,1.5\n1000,2.0\nbad line\ninf,9\n1000,3.0\n")
        >>> steps, values = read_scalar_csv(p)
        >>> steps.tolist(), values.tolist()
        ([0.0, 1000.0], [1.5, 3.0])
    """
    by_step: dict[int, float] = {}
    for path in paths:
        for line in Path(path).read_text().splitlines():
            step, _, value = line.partition(",")
            try:
                by_step[int(float(step))] = float(value)
            except (ValueError, OverflowError):
                continue
    steps = np.array(sorted(by_step), dtype=float)
    return steps, np.array([by_step[int(x)] for x in steps], dtype=float)


def scalar_files(run: dict, pattern: str) -> dict[str, list[Path]]:
    """The CSV scalar files of a run matching ``pattern`` under ``*/scalars/`` beside its summary,
    by file name stem, each list in the order the legs of the run logged them: a run resumed under
    another ``logger.exp_name`` has two ``scalars/`` folders, and :func:`read_scalar_csv` of the list
    lets the later leg win a step both logged. A later leg is the one whose last step is later
    (then its first), which holds in a copied archive too, where file times do not.

    Examples:
        >>> scalar_files({"_path": "/nonexistent"}, "eval/milestone/*.csv")
        {}
    """
    where = Path(run.get("_path") or run.get("run_dir") or ".")
    files: dict[str, list[Path]] = {}
    for path in sorted(where.glob(f"*/scalars/{pattern}"), key=lambda p: (*_step_span(p), str(p))):
        files.setdefault(path.stem, []).append(path)
    return files


def _step_span(path: Path) -> tuple[float, float]:
    """``(last step, first step)`` of a CSV scalar file; ``(-inf, -inf)`` with none."""
    steps = read_scalar_csv(path)[0]
    return (float(steps[-1]), float(steps[0])) if steps.size else (-math.inf, -math.inf)


def run_scalar(run: dict, name: str) -> tuple[np.ndarray, np.ndarray] | None:
    """One logged scalar of a run, ``name`` as the CSV logger files it (``loss_qvalue``,
    ``critic/q_max``): read from ``scalars/<name>.csv`` beside the run's summary (kept by
    ``report.py --archive``); ``None`` where the run did not log it.

    Examples:
        >>> run_scalar({"_path": "/nonexistent"}, "loss_qvalue") is None
        True
    """
    paths = scalar_files(run, f"{name}.csv").get(Path(name).name, [])
    curve = read_scalar_csv(*paths)
    return curve if curve[0].size else None
