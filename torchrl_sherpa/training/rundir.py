"""The run directory and what lives in it: config, checkpoints, summary.

* :class:`RunDir` owns the layout of ``runs/<task>/<label>/<heuristic id>/seed<seed>/``:
  ``config.yaml`` (written once, at the run's start), ``config.resume-<n>.yaml`` (what a resume
  changed), ``checkpoints/ckpt_<frames>/``, ``summary.json``, ``videos/``, ``eval_*.json``.
  Everything that reads or writes those files goes through it (trainer, ``eval_run``,
  ``record``, ``report``).
* :class:`RunSummary` is ``summary.json``, written in one place (:meth:`RunDir.write_summary`).
* :class:`RunState` is the set of a run's stateful parts by name (loss, optimiser, policy, hooks,
  generators, global RNG, replay buffers), saved and restored by one checkpoint, with the run's
  full config inside and checked on resume.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.checkpoint import GlobalRNGState

from torchrl_sherpa.checkpoint import CheckpointError, list_checkpoints, load_checkpoint, save_checkpoint
from torchrl_sherpa.training.summary import RunSummary

__all__ = [
    "RESUME_SAFE_KEYS", "ResumeRefused", "RunDir", "RunDirLocked", "RunState", "RunSummary", "config_changes",
    "refuse_unsafe",
]

log = logging.getLogger(__name__)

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


class RunDirLocked(RuntimeError):
    """Another process runs in this run directory (the message names its pid)."""


class RunDir:
    """One run's directory (see the module doc for its layout).

    Examples:
        >>> import tempfile
        >>> rd = RunDir(tempfile.mkdtemp())
        >>> rd.summary_path.name, rd.latest_checkpoint(), rd.read_summary()
        ('summary.json', None, None)
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    config_path = property(lambda self: self.path / "config.yaml")
    summary_path = property(lambda self: self.path / "summary.json")
    checkpoints_dir = property(lambda self: self.path / "checkpoints")
    videos_dir = property(lambda self: self.path / "videos")

    # -- config ---------------------------------------------------------------------------------
    def read_config(self) -> DictConfig:
        """The run's config as it started (``config.yaml``; fields added to the schema since, at
        their defaults: :func:`~torchrl_sherpa.training.config.with_schema_defaults`)."""
        from torchrl_sherpa.training.config import with_schema_defaults  # config -> methods -> ... is heavier

        if not self.config_path.is_file():
            raise FileNotFoundError(f"{self.path} is not a run directory (no config.yaml).")
        return with_schema_defaults(OmegaConf.load(self.config_path))

    def current_config(self) -> DictConfig:
        """:meth:`read_config` with every ``config.resume-<n>.yaml`` merged in order: what the run
        goes on with (a resume's larger ``collector.total_frames``, for one)."""
        cfg = self.read_config()
        resumes = sorted(self.path.glob("config.resume-*.yaml"), key=lambda p: int(p.stem.rsplit("-", 1)[-1]))
        return OmegaConf.merge(cfg, *[OmegaConf.load(p) for p in resumes]) if resumes else cfg

    def write_config(self, cfg: DictConfig, fresh: bool = False) -> Path:
        """Writes ``config.yaml`` at a run's start (``fresh``: nothing trained yet, so an older
        file is replaced); a resume that changes safe keys appends ``config.resume-<n>.yaml``
        with just those keys (``config.yaml`` of a run that has trained is never overwritten)."""
        self.path.mkdir(parents=True, exist_ok=True)
        if fresh or not self.config_path.is_file():
            for old in self.path.glob("config.resume-*.yaml"):
                old.unlink()
            return _atomic_write(self.config_path, OmegaConf.to_yaml(cfg))
        changes = config_changes(self.read_config(), cfg)
        if not changes:
            return self.config_path
        n = len(list(self.path.glob("config.resume-*.yaml"))) + 1
        amended = OmegaConf.create()
        for key, (_, new) in changes.items():
            OmegaConf.update(amended, key, new, force_add=True)
        return _atomic_write(self.path / f"config.resume-{n}.yaml", OmegaConf.to_yaml(amended))

    # -- lock -----------------------------------------------------------------------------------
    @contextlib.contextmanager
    def lock(self):
        """Holds an advisory lock on the directory (``.lock``, ``fcntl.flock``) while a process
        runs in it; the lock dies with the process. A second process gets :class:`RunDirLocked`
        naming the first one's pid.

        Examples:
            >>> import tempfile
            >>> rd = RunDir(tempfile.mkdtemp())
            >>> with rd.lock():
            ...     pass
        """
        import fcntl

        self.path.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                other = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
                raise RunDirLocked(
                    f"{self.path} is in use by another process (pid {other}): wait for it to finish or stop "
                    "it, or give this run another directory (hydra.run.dir=...)."
                ) from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
            yield self
        finally:
            os.close(fd)  # releases the lock

    # -- checkpoints ----------------------------------------------------------------------------
    def checkpoints(self) -> list[Path]:
        """Complete checkpoints, oldest first."""
        return list_checkpoints(self.checkpoints_dir)

    def latest_checkpoint(self) -> Path | None:
        ckpts = self.checkpoints()
        return ckpts[-1] if ckpts else None

    # -- summary --------------------------------------------------------------------------------
    def read_summary(self) -> RunSummary | None:
        """``summary.json`` (``None`` if the run has not finished); ``ValueError`` if malformed."""
        if not self.summary_path.is_file():
            return None
        return RunSummary.from_dict(json.loads(self.summary_path.read_text()))

    def write_summary(self, summary: RunSummary) -> Path:
        self.path.mkdir(parents=True, exist_ok=True)
        summary.run_dir = str(self.path)
        return _atomic_write(self.summary_path, json.dumps(summary.to_dict(), indent=2))

    def keep_summary_aside(self, frames: int) -> Path:
        """Move ``summary.json`` to ``summary_<frames>frames.json`` (a finished run going on to a
        larger budget reads as in progress until it ends); returns the new path."""
        return self.summary_path.rename(self.path / f"summary_{frames}frames.json")

    def eval_path(self, frames: int, episodes: int, seed: int) -> Path:
        """Where ``eval_run`` writes its JSON for a checkpoint."""
        return self.path / f"eval_{frames}frames_{episodes}ep_seed{seed}.json"


def _atomic_write(path: Path, text: str) -> Path:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


class ResumeRefused(CheckpointError):
    """A resume that would change what the run is (the message lists each key, old -> new)."""


def refuse_unsafe(changes: dict[str, tuple[Any, Any]], what: str) -> None:
    """Raises :class:`ResumeRefused` listing the ``changes`` outside :data:`RESUME_SAFE_KEYS`."""
    refused = {k: v for k, v in changes.items() if k not in RESUME_SAFE_KEYS}
    if refused:
        listed = "; ".join(f"{k}: {old!r} -> {new!r}" for k, (old, new) in refused.items())
        raise ResumeRefused(f"{what} ({listed}). A resume may change only {', '.join(RESUME_SAFE_KEYS)}; "
                            "start a new run directory for the others.")


class _Attr:
    """``state_dict`` / ``load_state_dict`` over plain attributes of an object (counters)."""

    def __init__(self, obj: Any, *names: str) -> None:
        self.obj, self.names = obj, names

    def state_dict(self) -> dict:
        return {n: getattr(self.obj, n) for n in self.names if hasattr(self.obj, n)}

    def load_state_dict(self, state: dict) -> None:
        for n, v in state.items():
            setattr(self.obj, n, v)


class _Generators:
    """The run's own ``torch.Generator`` objects, restored in place (the replay buffers share theirs)."""

    def __init__(self, generators: dict[str, torch.Generator]) -> None:
        self.generators = generators

    def state_dict(self) -> dict:
        return {k: g.get_state() for k, g in self.generators.items()}

    def load_state_dict(self, state: dict) -> None:
        for k, s in state.items():
            self.generators[k].set_state(s)


@dataclass
class RunState:
    """A run's stateful parts, by name; :meth:`save` writes them all, :meth:`restore` reads them.

    Each part has ``state_dict`` / ``load_state_dict``; ``attrs`` adds plain counters of an
    object (``{"target_updater": (updater, "counter")}``), ``generators`` the run's
    ``torch.Generator`` objects, and the process-global RNGs (TorchRL's ``GlobalRNGState``)
    travel too. ``buffers`` are dumped beside the state file as their filled rows
    (:func:`~torchrl_sherpa.checkpoint.save_checkpoint`). The run's full config goes in as
    ``"config"`` and :meth:`check_config` compares it on resume.

    Examples:
        >>> import tempfile
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"env": {"task": "T"}, "method": "m", "seed": 0})
        >>> lin = torch.nn.Linear(2, 1)
        >>> st = RunState(cfg, parts={"net": lin})
        >>> path = st.save(tempfile.mkdtemp(), frames=10)
        >>> st.restore(path)["frames"]
        10
    """

    cfg: DictConfig
    parts: dict[str, Any] = field(default_factory=dict)
    attrs: dict[str, tuple] = field(default_factory=dict)
    generators: dict[str, torch.Generator] = field(default_factory=dict)
    buffers: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def _all_parts(self) -> dict[str, Any]:
        parts = dict(self.parts)
        parts.update({k: _Attr(obj, *names) for k, (obj, *names) in self.attrs.items()})
        parts["generators"] = _Generators(self.generators)
        parts["global_rng"] = GlobalRNGState()
        return parts

    def state_dict(self, frames: int) -> dict[str, Any]:
        return {
            "task": self.cfg.env.task, "method": self.cfg.method, "seed": int(self.cfg.seed), "frames": int(frames),
            "config": OmegaConf.to_container(self.cfg, resolve=True),
            "parts": {k: p.state_dict() for k, p in self._all_parts().items()},
            **{k: v() if callable(v) else v for k, v in self.meta.items()},  # a callable: read at save time
        }

    def save(self, checkpoints_dir: str | os.PathLike, frames: int, keep: int = 2) -> Path:
        return save_checkpoint(checkpoints_dir, frames, self.state_dict(frames), buffers=self.buffers, keep=keep)

    def check_config(self, state: dict, where: Any) -> dict[str, tuple[Any, Any]]:
        """Refuses a checkpoint of another run; returns the safe changes (:data:`RESUME_SAFE_KEYS`)."""
        for key, want in (("task", self.cfg.env.task), ("method", self.cfg.method)):
            if state.get(key) != want:
                raise CheckpointError(
                    f"Checkpoint {where} is from {key}={state.get(key)!r}, but this run has {key}={want!r}: "
                    "resume with the config it was written with, or start a new run directory."
                )
        if "config" not in state:  # written before checkpoints held their config
            log.warning("checkpoint %s holds no config: only its task and method were checked", where)
            return {}
        changes = config_changes(state["config"], self.cfg, known_only=True)
        refuse_unsafe(changes, f"Checkpoint {where} was written with another config")
        return changes

    def restore(self, checkpoint: str | os.PathLike) -> dict[str, Any]:
        """Loads a checkpoint into the parts (and the buffers); returns the raw state."""
        state = load_checkpoint(checkpoint, buffers=self.buffers)
        self.check_config(state, checkpoint)
        parts = self._all_parts()
        if "parts" not in state:
            state["parts"] = _legacy_parts(state)
        missing = [k for k in parts if k not in state["parts"]]
        if missing:
            raise CheckpointError(f"Checkpoint {checkpoint} lacks the state of {', '.join(missing)}.")
        for k, p in parts.items():
            p.load_state_dict(state["parts"][k])
        return state


def _legacy_parts(state: dict) -> dict:
    """The parts of a checkpoint written before :class:`RunState` (same format version, flat keys)."""
    rng = state.get("rng", {})
    counter = state.get("target_updater_counter")
    return {
        "loss": state["loss"], "policy": state["policy"], "optimizer": state["optimizer"],
        "stepper": state["stepper"], "eval": state["eval"], "replay": {"routed_frames": state["routed_frames"]},
        "target_updater": {} if counter is None else {"counter": counter}, "generators": {},
        "global_rng": {"python": rng["python"], "numpy": rng["numpy"], "torch_cpu": rng["torch"]},
    }
