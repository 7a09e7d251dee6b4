"""``summary.json``: what a finished run measured (:class:`RunSummary`); written and read only
through :class:`~torchrl_sherpa.training.rundir.RunDir`."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from torchrl_sherpa.metrics import auc

__all__ = ["RunSummary"]


@dataclass
class RunSummary:
    """``summary.json``: what a finished run measured.

    Percentages are in % (``max_success``, ``final_success``, ``auc`` (eq. 12),
    ``heuristic_success``); ``eval_curve`` holds success rates in [0, 1]. A run's AUC is over
    ``[0, collector.total_frames]``, the budget, also when ``eval.stop_at_success`` ended it
    sooner (the curve holds its last value), so runs of one budget compare; ``total_frames`` is
    what the run collected. ``variant`` is the
    heuristic id (:func:`~torchrl_sherpa.training.labels.heuristic_id`).

    Examples:
        >>> s = RunSummary.from_curve(task="FetchReach-v4", method="sherpa", label="sherpa", variant="superior",
        ...                           seed=0, frames=[0, 100, 200], success=[0.0, 0.5, 1.0])
        >>> s.max_success, s.final_success, s.auc
        (100.0, 100.0, 50.0)
        >>> RunSummary.from_dict(s.to_dict()) == s
        True
    """

    task: str
    method: str
    label: str
    variant: str
    seed: int
    eval_curve: dict
    max_success: float
    final_success: float
    auc: float
    total_frames: int = 0
    heuristic_source: str | None = None
    num_segments: int | None = None
    #: the relay's switch horizon h (``relay.switch_horizon``, as measured when ``auto``); ``None``:
    #: the paper's U(1, l-1), a method without a relay, or a run older than the field
    switch_horizon: int | None = None
    phase_reward: bool = False
    stopped_at_success: int | None = None
    heuristic_success: float | None = None
    norm_frames: int = 0
    resumed_from: str | None = None
    updates: int = 0
    skipped_updates: int = 0
    buffer_sizes: dict | None = None
    #: the frame from which more than 1% of the critics' values on the update batches lay more than half
    #: the return range's width past it for 10,000 frames or more (:class:`~torchrl_sherpa.training.observers.CriticRange`):
    #: a likely diverged critic; ``None``: never, a method it does not measure, or a run older than the field
    critic_outside_frame: int | None = None
    wall_time_s: float = 0.0
    #: CPU seconds of the training process (all its threads; not a multi-process collector's
    #: workers), summed over a resumed run's legs: unlike ``wall_time_s`` it does not grow when
    #: other processes take turns on the cores (it still grows when they slow this one's memory
    #: and SMT siblings); ``None`` in older runs and in runs resumed from a checkpoint without it
    cpu_time_s: float | None = None
    eval_time_s: float = 0.0
    checkpoint_time_s: float = 0.0
    #: the mean 1-minute load average at the evaluations (≈ busy processes: runs sharing the cores)
    load_avg: float | None = None
    host_cpus: int = 0
    run_dir: str = ""

    @classmethod
    def from_curve(cls, frames: list[int], success: list[float], t_max: int | None = None, **kw) -> "RunSummary":
        """A summary from an eval curve: Max, final and AUC over ``[0, t_max]`` (default: the last frame)."""
        frames, success = [int(f) for f in frames], [float(s) for s in success]
        kw.setdefault("total_frames", int(t_max if t_max is not None else (frames[-1] if frames else 0)))
        nan = float("nan")
        return cls(
            eval_curve={"frames": frames, "success": success},
            max_success=100.0 * max(success) if success else nan,
            final_success=100.0 * success[-1] if success else nan,
            auc=auc(frames, success, t_max=t_max) if success else nan,
            **kw,
        )

    def to_dict(self) -> dict:
        return asdict(self)

    def headline(self) -> str:
        """The one line a recipe prints at the end: the run's label (its preset, segments and
        phase rewards with it), task, seed, Max, AUC and the in-run heuristic.

        Examples:
            >>> RunSummary.from_curve(task="PandaPush-v3", method="sherpa", label="sherpa@fast", variant="superior",
            ...                       seed=1, frames=[0, 100], success=[0.0, 0.5]).headline()
            'sherpa@fast on PandaPush-v3 (seed 1): max success 50.0%, AUC 25.0%, heuristic n/a after 100 frames'
        """
        h = "n/a" if self.heuristic_success is None else f"{self.heuristic_success:.1f}%"
        return (f"{self.label or self.method} on {self.task} (seed {self.seed}): max success {self.max_success:.1f}%, "
                f"AUC {self.auc:.1f}%, heuristic {h} after {self.total_frames} frames")

    @classmethod
    def from_dict(cls, data: Any) -> "RunSummary":
        """Reads a summary dict; raises ``ValueError`` naming what is missing or malformed."""
        if not isinstance(data, dict):
            raise ValueError(f"a summary must be a JSON object, got {type(data).__name__}.")
        known = {f.name for f in fields(cls)}
        missing = [k for k in ("task", "method", "seed", "eval_curve") if k not in data]
        if missing:
            raise ValueError(f"summary lacks {', '.join(missing)}.")
        curve = data["eval_curve"]
        if not (isinstance(curve, dict) and isinstance(curve.get("frames"), list)
                and isinstance(curve.get("success"), list) and len(curve["frames"]) == len(curve["success"])):
            raise ValueError("summary's eval_curve must hold equal-length 'frames' and 'success' lists.")
        kw = {k: v for k, v in data.items() if k in known}
        kw.setdefault("label", data["method"])
        kw.setdefault("variant", "superior")
        for k in ("max_success", "final_success", "auc"):
            kw.setdefault(k, float("nan"))
        return cls(**kw)
