"""What a resume may change: :data:`RESUME_SAFE_KEYS`, :func:`config_changes` between two
configs, and :func:`refuse_unsafe`, which raises :class:`ResumeRefused` for any other change.

Examples:
    >>> config_changes({"collector": {"total_frames": 100}}, {"collector": {"total_frames": 200}})
    {'collector.total_frames': (100, 200)}
    >>> refuse_unsafe({"collector.total_frames": (100, 200)}, "resume")  # a safe key: no error
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig, OmegaConf

from torchrl_sherpa.checkpoint import CheckpointError

__all__ = ["RESUME_SAFE_KEYS", "ResumeRefused", "config_changes", "refuse_unsafe"]

#: config keys a resume may change (recorded in ``config.resume-<n>.yaml``); any other
#: difference from the run's stored config is refused
RESUME_SAFE_KEYS = (
    "resume", "force", "progress_bar", "device", "collector.total_frames", "eval.every_frames",
    "eval.video_every", "eval.stop_at_success", "eval.heuristic_baseline", "checkpoint.every_frames",
    "checkpoint.keep", "logger.backend", "logger.project", "logger.exp_name", "logger.log_interval",
    "logger.init_timeout", "logger.group", "logger.tags", "logger.job_type",
    # the update's speed options compute the same update (tests/test_compile.py)
    "compile.fused", "compile.update", "compile.mode", "compile.cudagraphs", "compile.warmup", "compile.check_every",
    # where the envs step (a worker or this process), not what is collected or computed
    "collector.asynchronous",
)


def _flat(container: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in container.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def config_changes(old: DictConfig | dict, new: DictConfig | dict, known_only: bool = False) -> dict[str, tuple[Any, Any]]:
    """``{dotted key: (old, new)}`` for every leaf that differs (``hydra`` keys ignored).

    ``known_only``: leave out keys ``old`` lacks (a field added to the schema since ``old`` was
    written takes its default; comparing it would refuse every older run).

    Examples:
        >>> config_changes({"a": {"b": 1, "c": 2}}, {"a": {"b": 1, "c": 3}, "d": 4})
        {'a.c': (2, 3), 'd': (None, 4)}
        >>> config_changes({"a": 1}, {"a": 1, "d": 4}, known_only=True)
        {}
    """
    def plain(c):
        c = OmegaConf.to_container(c, resolve=True) if isinstance(c, DictConfig) else dict(c)
        c.pop("hydra", None)
        return _flat(c)

    a, b = plain(old), plain(new)
    keys = set(a) if known_only else set(a) | set(b)
    return {k: (a.get(k), b.get(k)) for k in sorted(keys) if a.get(k) != b.get(k)}


class ResumeRefused(CheckpointError):
    """A resume that would change what the run is (the message lists each key, old -> new)."""


def refuse_unsafe(changes: dict[str, tuple[Any, Any]], what: str) -> None:
    """Raises :class:`ResumeRefused` listing the ``changes`` outside :data:`RESUME_SAFE_KEYS`."""
    refused = {k: v for k, v in changes.items() if k not in RESUME_SAFE_KEYS}
    if refused:
        listed = "; ".join(f"{k}: {old!r} -> {new!r}" for k, (old, new) in refused.items())
        raise ResumeRefused(f"{what} ({listed}). A resume may change only {', '.join(RESUME_SAFE_KEYS)}; "
                            "start a new run directory for the others.")
