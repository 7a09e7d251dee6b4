"""Resuming a run: which checkpoint, and with which config.

* :func:`resume_point` finds the checkpoint to continue: the newest that loads (a truncated or
  garbage newest one is passed over with a warning naming the bad file), or the one named by
  ``resume=<run>/checkpoints/ckpt_<frames>``.
* :func:`resume_config` rebuilds the run's config from the checkpoint and applies only what the
  user gave on the command line: a key of
  :data:`~torchrl_sherpa.training.rundir.RESUME_SAFE_KEYS` is applied (and recorded by
  :meth:`~torchrl_sherpa.training.RunDir.write_config`); any other key whose value differs is
  refused, listing each with its old and new value. ``resume=<run dir>`` alone continues the run
  exactly as it was configured.
* :func:`fresh_start` refuses a start without ``resume`` where a run's checkpoints are, or,
  with ``force=true``, clears the earlier run's outputs.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Sequence

from omegaconf import DictConfig, OmegaConf

from torchrl_sherpa.checkpoint import CheckpointError, verify_checkpoint
from torchrl_sherpa.training.labels import resumed_run_path
from torchrl_sherpa.training.rundir import ResumeRefused, RunDir, refuse_unsafe

__all__ = ["ResumeRefused", "extends_finished_run", "fresh_start", "override_keys", "resume_config", "resume_point", "resume_target"]

log = logging.getLogger(__name__)


def resume_target(resume: str | None, run_dir: str | Path) -> tuple[RunDir, Path | None]:
    """``(run directory, explicit checkpoint or None)`` for a ``resume=`` value.

    ``None``/``"auto"``: ``run_dir`` itself; a run directory: that one; a ``ckpt_*`` directory
    (``<run>/checkpoints/ckpt_<frames>``): its run and that checkpoint.
    """
    path = resumed_run_path(resume)
    if path is None:
        return RunDir(run_dir), None
    return RunDir(path), (Path(resume) if path != Path(resume) else None)


def resume_point(rundir: RunDir, resume: str | None, explicit: Path | None = None) -> tuple[Path | None, dict | None]:
    """``(checkpoint, its state)`` to continue from, or ``(None, None)`` for a fresh start.

    Tries the checkpoints newest first and takes the first whose files all load
    (:func:`~torchrl_sherpa.checkpoint.verify_checkpoint`); each one passed over is named in a
    warning. ``explicit`` must load. ``resume=auto`` with nothing to resume starts afresh;
    ``resume=<dir>`` with nothing loadable is an error.
    """
    if not resume:
        return None, None
    if explicit is not None:
        return explicit, verify_checkpoint(explicit)
    ckpts = rundir.checkpoints()
    errors = []
    for ckpt in reversed(ckpts):
        try:
            state = verify_checkpoint(ckpt)
        except CheckpointError as err:
            log.warning("passing over checkpoint %s: %s", ckpt, err)
            errors.append(f"{ckpt.name}: {err}")
            continue
        if errors:
            log.warning("resuming from the older checkpoint %s", ckpt)
        return ckpt, state
    if resume == "auto" and not ckpts:
        return None, None  # nothing to resume: a fresh start
    detail = f" None of them loads: {'; '.join(errors)}" if errors else ""
    raise CheckpointError(f"resume={resume}: no usable checkpoint under {rundir.checkpoints_dir}.{detail}")


def extends_finished_run(cfg: DictConfig, finished_frames: int, overrides: Sequence[str] | None) -> int | None:
    """The larger budget a ``resume=`` asks of a run that already finished ``finished_frames``
    env steps, or ``None`` (the run is complete: return its summary).

    Only an explicit ``resume`` with a ``collector.total_frames`` above the finished budget goes
    on: given on the command line (``overrides``), or, for a library call without a list, read
    from ``cfg``. A sweep run again with the same budget still skips its finished runs.

    Examples:
        >>> cfg = OmegaConf.create({"resume": "runs/r", "collector": {"total_frames": 50000}})
        >>> extends_finished_run(cfg, 20000, ["resume=runs/r", "collector.total_frames=50000"])
        50000
        >>> extends_finished_run(cfg, 20000, ["resume=runs/r"]) is None   # no new budget given
        True
        >>> extends_finished_run(cfg, 50000, None) is None                # not above the finished one
        True
    """
    if not cfg.get("resume"):
        return None
    if overrides is None:
        frames = cfg.collector.total_frames
    else:
        frames = override_keys(overrides).get("collector.total_frames")
    if frames is None or int(frames) <= int(finished_frames):
        return None
    return int(frames)


def override_keys(overrides: Sequence[str]) -> dict[str, Any]:
    """``{dotted key: value}`` of Hydra command-line overrides (``hydra.*`` and ``resume`` left
    out; a config-group override such as ``method=herpa`` gives its key, ``method``).

    Examples:
        >>> override_keys(["collector.total_frames=2000", "+x.y=[1,2]", "hydra.run.dir=/r", "resume=/r"])
        {'collector.total_frames': 2000, 'x.y': [1, 2]}
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    out = {}
    for ov in OverridesParser.create().parse_overrides(list(overrides)):
        key = ov.key_or_group.split("@")[0]
        if key.startswith("hydra") or key == "resume" or ov.is_delete():
            continue
        out[key] = ov.value()
    return out


def resume_config(stored: dict | DictConfig, cfg: DictConfig, overrides: Sequence[str] | None) -> DictConfig:
    """The config to resume with: the checkpoint's ``stored`` config, plus the safe keys the user
    gave (``overrides``; ``None``: compare every key of ``cfg``, as a library call gives no list).

    Raises:
        ResumeRefused: an override (or, without a list, any key of ``cfg``) outside
            :data:`~torchrl_sherpa.training.rundir.RESUME_SAFE_KEYS` differs from the stored value.

    Examples:
        >>> stored = {"seed": 0, "collector": {"total_frames": 100}, "resume": None}
        >>> new = OmegaConf.create({"seed": 0, "collector": {"total_frames": 200}, "resume": "r"})
        >>> cfg = resume_config(stored, new, ["collector.total_frames=200", "resume=r"])
        >>> cfg.collector.total_frames, cfg.resume
        (200, 'r')
    """
    from torchrl_sherpa.training.config import with_schema_defaults
    from torchrl_sherpa.training.rundir import config_changes

    # fields added since the run was written take their defaults (known_only below skips them)
    base = with_schema_defaults(stored)
    keys = None if overrides is None else override_keys(overrides)
    missing = object()
    if keys is None or any(OmegaConf.select(cfg, k, default=missing) is missing for k in keys):
        # no list, or a config-group override (``+method_label=...``) whose keys are not its
        # name: compare every key
        given = {k: new for k, (_, new) in config_changes(base, cfg, known_only=True).items()}
    else:
        given = {k: OmegaConf.select(cfg, k) for k in keys}
    given["resume"] = cfg.get("resume")
    changes = {k: (OmegaConf.select(base, k, default=None), new) for k, new in given.items()}
    changes = {k: (old, new) for k, (old, new) in changes.items() if old != new}
    refuse_unsafe(changes, "This run was configured otherwise")
    for key, (_, new) in changes.items():
        OmegaConf.update(base, key, new, force_add=True)
    return base


def fresh_start(cfg: DictConfig, rundir: RunDir) -> None:
    """A start without ``resume`` in a directory that holds a run's checkpoints: refused, unless
    ``force=true`` (which starts it over: it removes the earlier run's checkpoints, summaries,
    evaluations and logged scalars, so that none of them is read as the new run's), so that no
    trained state is lost by accident."""
    ckpts = rundir.checkpoints()
    if cfg.get("force", False):
        removed = rundir.clear_outputs()
        if removed:
            log.warning("force=true: removed the earlier run's %s in %s", ", ".join(removed), rundir.path)
        return
    if ckpts:
        raise CheckpointError(
            f"{rundir.path} holds a run ({len(ckpts)} checkpoint(s), the newest {ckpts[-1].name}): "
            f"continue it with resume={rundir.path} (or resume=auto), or start it over with force=true "
            "(which removes its checkpoints, summaries, evaluations and logged scalars)."
        )
