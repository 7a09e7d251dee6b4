"""The levers table of ``recipes/report.py``: presets (``<label>@<preset>``) beside their base label.

Per task and label, over seeds: the final actor's success on the run's own 500-episode
evaluation (``recipes/eval_run.py ... heuristic=true``, the ``eval_*.json`` in the run directory
with the most episodes at the run's last frame), the heuristic on the same episodes with each
seed's exact McNemar p-value (:func:`paired_p`: "unpaired" where the episodes may differ), the in-run Max and AUC, the env steps to the first in-run
evaluation at or above 90%, the wall minutes, the CPU minutes of the training process ("–" for
runs written before ``summary.json`` held ``cpu_time_s``) and the mean load average (how many
processes shared the cores; the host's CPU count beside it). The same final evaluations give
the final-actor table (each actor against its heuristic, :func:`final_table`; how soon each
solves the episodes both solved, :func:`speed_table`), the actors of two
labels against each other on the same episodes (:func:`between_table`) and where episodes
stall (:func:`milestone_table`, :func:`milestone_curves`).

Examples:
    >>> first_reach({"frames": [0, 2500, 5000], "success": [0.1, 0.95, 0.9]}, 0.9)
    2500
    >>> first_reach({"frames": [0, 2500], "success": [0.1, 0.5]}, 0.9) is None
    True
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from torchrl_sherpa.cells import read_scalar_csv, scalar_files
from torchrl_sherpa.envs import TASKS
from torchrl_sherpa.evaluation import first_other_episode
from torchrl_sherpa.metrics import mcnemar_exact, paired_counts

__all__ = ["between_table", "episode_record", "final_eval", "final_table", "first_reach", "lever_table",
           "milestone_curves", "milestone_table", "paired_p", "runs_in_progress", "speed_table"]

_EVAL = re.compile(r"^eval_(?P<frames>[0-9]+)frames_(?P<episodes>[0-9]+)ep_seed(?P<seed>[0-9]+)\.json$")


def first_reach(curve: dict, level: float) -> int | None:
    """The frames of the first evaluation of ``curve`` at or above ``level`` (``None``: never)."""
    for f, s in zip(curve.get("frames", []), curve.get("success", [])):
        if float(s) >= level:
            return int(f)
    return None


def final_eval(run: dict) -> dict | None:
    """The run's ``eval_run`` result at its last frame with the most episodes, or ``None``."""
    # where the summary was read (``_path``, the run directory): a moved runs tree still finds its files
    where = Path(run.get("_path") or run.get("run_dir") or ".")
    best, key = None, None
    for p in where.glob("eval_*frames_*ep_seed*.json"):
        m = _EVAL.match(p.name)
        if m is None or int(m["frames"]) != int(run.get("total_frames") or -1):
            continue
        k = (int(m["episodes"]), -int(m["seed"]))
        if key is None or k > key:
            try:
                best, key = json.loads(p.read_text()), k
            except (OSError, ValueError):
                continue
    return best


def paired_p(evaluation: dict, task: str) -> float | None:
    """The exact McNemar p of an ``eval_run`` result's paired counts, or ``None`` where its pairs
    may not be the same episodes: a result for a task whose episodes end on success (panda-gym)
    written before ``evaluate_run`` checked that they are (no ``paired["same_episodes"]``; such
    results compared other episodes after the first round). Fetch tasks never end early, so their
    older results pair.

    Examples:
        >>> e = {"paired": {"mcnemar_p": 0.01}}
        >>> paired_p(e, "FetchPush-v4"), paired_p(e, "PandaPush-v3")
        (0.01, None)
        >>> paired_p({"paired": {"mcnemar_p": 0.01, "same_episodes": True}}, "PandaPush-v3")
        0.01
    """
    paired = evaluation.get("paired") or {}
    if "mcnemar_p" not in paired:
        return None
    if paired.get("same_episodes") or (task in TASKS and TASKS[task].suite == "fetch"):
        return float(paired["mcnemar_p"])
    return None


def _p(v: float | None, digits: int = 2) -> str:
    return "unpaired" if v is None else f"{v:.{digits}g}"


def _mean(vals: Sequence[float | None], digits: int, scale: float = 1.0) -> str:
    vals = [v * scale for v in vals if v is not None]
    if not vals:
        return "–"
    m = f"{np.mean(vals):.{digits}f}"
    return m if len(vals) == 1 else f"{m} ± {np.std(vals, ddof=1):.{digits}f}"


def _row(label: str, runs: list[dict]) -> list[str]:
    evals = [final_eval(r) for r in runs]
    actor = [e["success"] if e else None for e in evals]
    heur = [e["heuristic"]["success"] if e and "heuristic" in e else None for e in evals]
    episodes = sorted({e["episodes"] for e in evals if e})
    pvals = [paired_p(e, r["task"]) for e, r in zip(evals, runs) if e and "paired" in e]
    reach = [first_reach(r["eval_curve"], 0.9) for r in runs]
    reached = [x for x in reach if x is not None]
    reach_s = "not reached" if not reached else (
        f"{int(np.mean(reached))}" + ("" if len(reached) == len(reach) else f" ({len(reached)}/{len(reach)} seeds)"))
    loads = [r.get("load_avg") for r in runs]
    cpus = sorted({int(r.get("host_cpus") or 0) for r in runs} - {0})
    evaluated = sum(a is not None for a in actor)  # the final columns average these seeds only
    return [
        label, str(len(runs)) if evaluated in (0, len(runs)) else f"{len(runs)} ({evaluated} evaluated)", _mean(actor, 1, 100.0), _mean(heur, 1, 100.0),
        (_p(pvals[0], 3) if len(pvals) == 1 else ", ".join(_p(v) for v in pvals) or "–"),
        "/".join(map(str, episodes)) or "–",
        _mean([r.get("max_success") for r in runs], 1), _mean([r.get("auc") for r in runs], 1), reach_s,
        _mean([r.get("wall_time_s") for r in runs], 0, 1 / 60), _mean([r.get("cpu_time_s") for r in runs], 0, 1 / 60),
        _mean(loads, 1) + (f" / {cpus[0]}" if cpus else ""),
        _mean([r.get("total_frames") for r in runs], 0),
    ]


HEADER = ["label", "seeds", "final actor %", "heuristic % (same episodes)", "McNemar p", "episodes",
          "in-run Max %", "AUC %", "frames to 90% in-run", "wall min", "CPU min", "load / CPUs", "frames"]


def lever_table(cells: dict[tuple[str, str, str], Any], variant: str = "superior"):
    """``(header, rows)`` of every task that has preset runs, with their base labels; ``None`` if none."""
    rows = []
    for task in sorted({t for (t, lab, v) in cells if "@" in lab and v == variant}):
        presets = sorted(lab for (t, lab, v) in cells if t == task and v == variant and "@" in lab)
        bases = sorted({lab.split("@", 1)[0] for lab in presets} & {lab for (t, lab, v) in cells
                                                                    if t == task and v == variant})
        for lab in bases + presets:
            rows.append([task, *_row(lab, cells[(task, lab, variant)].runs)])
    return (["task", *HEADER], rows) if rows else None


FINAL_HEADER = ["task", "label", "heuristic", "seeds", "final actor %", "heuristic % (same episodes)",
                "actor − heuristic (points)", "McNemar p per seed", "seeds above (p < 0.05)", "episodes", "frames"]


def final_table(cells: dict[tuple[str, str, str], Any]):
    """``(header, rows)``: every (task, label, heuristic) whose runs have a final ``eval_run``
    with the heuristic on the same episodes (issue 21's "surpass the heuristic" test): the
    actor's and the heuristic's success over seeds, their difference, each seed's exact McNemar
    p and how many seeds are significantly above their heuristic; ``None`` if no run has one."""
    rows = []
    for (task, lab, var), cell in sorted(cells.items()):
        evals = [e for e in (final_eval(r) for r in cell.runs) if e and "heuristic" in e and "paired" in e]
        if not evals:
            continue
        actor = [e["success"] for e in evals]
        heur = [e["heuristic"]["success"] for e in evals]
        pvals = [paired_p(e, task) for e in evals]
        above = sum(1 for e, p in zip(evals, pvals) if p is not None and p < 0.05 and e["success"] > e["heuristic"]["success"])
        rows.append([
            task, lab, var, f"{len(evals)}/{len(cell.runs)}", _mean(actor, 1, 100.0), _mean(heur, 1, 100.0),
            _mean([a - h for a, h in zip(actor, heur)], 1, 100.0),
            ", ".join(_p(p) for p in pvals), f"{above}/{len(evals)}",
            "/".join(map(str, sorted({e["episodes"] for e in evals}))),
            _mean([r.get("total_frames") for r in cell.runs], 0),
        ])
    return (FINAL_HEADER, rows) if rows else None


def episode_record(evaluation: dict | None) -> tuple[list[bool], list[float]] | None:
    """``(success, start goal distance)`` per episode, in play order, of an ``eval_run`` result
    written with ``outcomes=true`` (its ``outcomes["per_episode"]``); ``None`` for one without.

    Examples:
        >>> episode_record({"outcomes": {"per_episode": {"success": [1, 0], "goal_distance_start": [0.2, 0.3]}}})
        ([True, False], [0.2, 0.3])
        >>> episode_record({"success": 0.5}) is None
        True
    """
    per = ((evaluation or {}).get("outcomes") or {}).get("per_episode") or {}
    if "success" not in per or "goal_distance_start" not in per:
        return None
    return [bool(x) for x in per["success"]], [float(x) for x in per["goal_distance_start"]]


BETWEEN_HEADER = ["task", "heuristic", "seed", "A", "B", "A %", "B %", "both / A only / B only / neither",
                  "McNemar p (A vs B)", "episodes"]


def between_table(cells: dict[tuple[str, str, str], Any]):
    """``(header, rows)``: the final actors of two labels paired on the same episodes. For every
    task, heuristic variant and training seed, each pair of labels whose final ``eval_run`` kept
    its per-episode outcomes (``outcomes=true``, :func:`episode_record`): the episodes each
    solved, and the exact McNemar p of the two actors. Within a group the labels are ordered by
    their successes (A has at least as many as B). A pair whose evaluations did not play the
    same episodes (another evaluation seed or count: an episode starts at another goal distance)
    has a row that says so, with no test. ``None`` when no group has two such labels.

    Examples:
        >>> class Cell: runs = []
        >>> between_table({("FetchStack-v0", "sherpa", "superior"): Cell()}) is None
        True
    """
    groups: dict[tuple[str, str, int], list[tuple[str, dict, tuple[list[bool], list[float]]]]] = defaultdict(list)
    for (task, lab, var), cell in cells.items():
        for run in cell.runs:
            e = final_eval(run)
            record = episode_record(e)
            if record is not None:
                groups[(task, var, int(run["seed"]))].append((lab, e, record))
    rows = []
    for (task, var, seed), items in sorted(groups.items()):
        items.sort(key=lambda it: (-sum(it[2][0]), it[0]))
        for i, (lab_a, ev_a, (win_a, start_a)) in enumerate(items):
            for lab_b, ev_b, (win_b, start_b) in items[i + 1:]:
                head = [task, var, str(seed), lab_a, lab_b, f"{100 * ev_a['success']:.1f}",
                        f"{100 * ev_b['success']:.1f}"]
                if first_other_episode(start_a, start_b) is not None:
                    rows.append([*head, "–", "not the same episodes", f"{len(win_a)}/{len(win_b)}"])
                    continue
                both, only_a, only_b, neither = paired_counts(win_a, win_b)
                rows.append([*head, f"{both} / {only_a} / {only_b} / {neither}",
                             f"{mcnemar_exact(only_a, only_b):.2g}", str(len(win_a))])
    return (BETWEEN_HEADER, rows) if rows else None


SPEED_HEADER = ["task", "label", "heuristic", "seeds", "episodes both solved", "first success step, actor / heuristic",
                "actor sooner / same / later", "solved, then undone by the end (actor / heuristic)"]


def _first_successes(outcomes: dict | None) -> list[int | None] | None:
    """Per episode, the step of the first success of a successful episode (``None`` for a
    failure), from ``outcomes["per_episode"]``; ``None`` when they were not kept."""
    per = (outcomes or {}).get("per_episode") or {}
    if "success" not in per or "steps_to_success" not in per:
        return None
    return [int(t) if s else None for s, t in zip(per["success"], per["steps_to_success"])]


def _undone(outcomes: dict) -> int:
    """Episodes whose success held at some step but not at the last (Fetch episodes go on after
    success, and the episode's success is its last step's): a goal reached, then lost."""
    per = outcomes["per_episode"]
    return sum(int(t) >= 0 and not s for s, t in zip(per["success"], per["steps_to_success"]))


def speed_table(cells: dict[tuple[str, str, str], Any]):
    """``(header, rows)``: how soon the final actor solves the episodes it and its heuristic both
    solved, for every (task, label, heuristic) whose final ``eval_run`` kept both players'
    per-episode outcomes (``outcomes=true``, ``heuristic=true``): the mean step of the first
    success of each (pooled over seeds) and on how many of those episodes the actor got there
    sooner, at the same step, or later. A success rate below the heuristic's can hide an actor
    that is faster where it succeeds, or one that reaches the goal and then loses it before the
    episode ends (the last column, over every episode, summed over seeds). ``None`` if no run has
    them.

    Examples:
        >>> class Cell: runs = []
        >>> speed_table({("FetchStack-v0", "sherpa", "superior"): Cell()}) is None
        True
    """
    rows = []
    for (task, lab, var), cell in sorted(cells.items()):
        pairs, seeds, undone = [], 0, [0, 0]
        for run in cell.runs:
            e = final_eval(run) or {}
            a_out, h_out = e.get("outcomes"), (e.get("heuristic") or {}).get("outcomes")
            actor, heur = _first_successes(a_out), _first_successes(h_out)
            if actor is None or heur is None or len(actor) != len(heur):
                continue
            seeds += 1
            pairs += [(a, h) for a, h in zip(actor, heur) if a is not None and h is not None]
            undone = [undone[0] + _undone(a_out), undone[1] + _undone(h_out)]
        if not seeds:
            continue
        if pairs:
            a, h = np.mean([p[0] for p in pairs]), np.mean([p[1] for p in pairs])
            steps = f"{a:.1f} / {h:.1f}"
            order = (f"{sum(x < y for x, y in pairs)} / {sum(x == y for x, y in pairs)} / "
                     f"{sum(x > y for x, y in pairs)}")
        else:
            steps = order = "–"
        rows.append([task, lab, var, str(seeds), str(len(pairs)), steps, order, f"{undone[0]} / {undone[1]}"])
    return (SPEED_HEADER, rows) if rows else None


MILESTONE_HEADER = ["task", "label", "heuristic", "seeds", "success % (actor / heuristic)",
                    "milestones reached, % of episodes (actor / heuristic)"]


def milestone_table(cells: dict[tuple[str, str, str], Any]):
    """``(header, rows)``: where the final evaluation's episodes stall. For every (task, label,
    heuristic) whose final ``eval_run`` checked the heuristic's milestone conditions, the share of
    episodes in which each milestone held, the actor's beside the heuristic's on the same
    episodes (mean over seeds); ``None`` if no run has them. Seeds whose evaluation checked
    another condition set than the first's (an older file) are left out; the heuristic's side is
    shown only when every seed's evaluation has it. The conditions are mutually exclusive, so
    the shares need not fall from one milestone to the next (:func:`~torchrl_sherpa.evaluation.episode_outcomes`).

    Examples:
        >>> class Cell: runs = []
        >>> milestone_table({("FetchStack-v0", "sherpa", "superior"): Cell()}) is None
        True
    """
    rows = []
    for (task, lab, var), cell in sorted(cells.items()):
        evals = [e for e in (final_eval(r) for r in cell.runs) if e and e.get("milestones_reached")]
        if not evals:
            continue
        k = len(evals[0]["milestones_reached"])
        names = evals[0].get("milestone_names") or [f"C{i + 1}" for i in range(k)]
        evals = [e for e in evals if len(e["milestones_reached"]) == k and (e.get("milestone_names") or names) == names]
        actor = np.mean([e["milestones_reached"] for e in evals], 0) * 100
        paired = all(len((e.get("heuristic") or {}).get("milestones_reached") or ()) == k for e in evals)
        heur = np.mean([e["heuristic"]["milestones_reached"] for e in evals], 0) * 100 if paired else actor
        parts = [f"{n} {a:.0f}" + (f"/{h:.0f}" if paired else "") for n, a, h in zip(names, actor, heur)]
        success = _mean([e["success"] for e in evals], 1, 100.0)
        if paired:
            success += " / " + _mean([e["heuristic"]["success"] for e in evals], 1, 100.0)
        rows.append([task, lab, var, str(len(evals)), success, " · ".join(parts)])
    return (MILESTONE_HEADER, rows) if rows else None


def _milestone_order(names: set[str], run: dict) -> list[str]:
    """``names`` in the heuristic's task order: the final evaluation's ``milestone_names``, else the
    built-in heuristic's ``condition_names`` for the run's task and variant, else sorted."""
    ev = final_eval(run) or {}
    candidates = [ev.get("milestone_names") or ()]
    try:
        from torchrl_sherpa.heuristics import make_heuristic

        candidates.append(make_heuristic(run["task"], run.get("variant", "superior")).condition_names)
    except (KeyError, ValueError, TypeError):
        pass
    for order in candidates:
        if set(order) == names:
            return list(order)
    return sorted(names)


def milestone_curves(run: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The in-run evaluations' milestone shares of one run: ``{name: (frames, share)}``, read from
    the CSV logger's ``scalars/eval/milestone/<name>.csv`` beside the run's summary (written by
    :class:`~torchrl_sherpa.training.hooks.EvalHook` for a heuristic with milestone conditions,
    and kept by ``report.py --archive``), in the heuristic's task order; ``{}`` if there are none.

    Examples:
        >>> milestone_curves({"_path": "/nonexistent", "task": "FetchStack-v0"})
        {}
    """
    curves = {name: read_scalar_csv(*paths) for name, paths in scalar_files(run, "eval/milestone/*.csv").items()}
    curves = {name: c for name, c in curves.items() if c[0].size}
    return {name: curves[name] for name in _milestone_order(set(curves), run)} if curves else {}


def runs_in_progress(root: str | Path) -> list[list[str]]:
    """``[task, label, heuristic, seed, frames of the last checkpoint, run dir]`` of every run
    under ``root`` that has a config and checkpoints but no ``summary.json`` (stopped or still
    running: resume it with ``resume=<run dir>``), or is the copied record of one (its row names
    the original)."""
    from torchrl_sherpa.training.labels import config_label, heuristic_id
    from torchrl_sherpa.training.rundir import RunDir

    rows = []
    for cfg_path in sorted(Path(root).rglob("config.yaml")):
        d = cfg_path.parent
        if ".hydra" in d.parts or (d / "summary.json").is_file():
            continue
        try:
            frames = RunDir(d).last_frames()  # a copied record (``report.py --archive``) keeps the figure
            if frames is None:
                continue
            cfg = RunDir(d).current_config()  # a resume's budget, when one asked for more frames
            where = (RunDir(d).record() or {}).get("copied_from", str(d))  # a record: the run to resume
        except (ValueError, OSError):
            continue
        rows.append([cfg.env.task, config_label(cfg), heuristic_id(cfg.heuristic.variant, cfg.heuristic.get("source")),
                     str(cfg.seed), f"{frames} of {cfg.collector.total_frames}", where])
    return rows
