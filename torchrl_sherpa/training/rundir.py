"""The run directory and what lives in it: config, checkpoints, summary.

* :class:`RunDir` owns the layout of ``runs/<task>/<label>/<heuristic id>/seed<seed>/``:
  ``config.yaml`` (written once, at the run's start), ``config.resume-<n>.yaml`` (what a resume
  changed), ``checkpoints/ckpt_<frames>/``, ``summary.json``, ``videos/``, ``eval_*.json``.
  Everything that reads or writes those files goes through it (trainer, ``eval_run``,
  ``record``, ``report``).
* :class:`RunSummary` is ``summary.json``, written in one place (:meth:`RunDir.write_summary`).
* What a checkpoint holds is :class:`~torchrl_sherpa.training.state.RunState`'s; what a resume may
  change, :mod:`~torchrl_sherpa.training.configdiff`'s (re-exported here).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_sherpa.checkpoint import list_checkpoints
from torchrl_sherpa.training.configdiff import RESUME_SAFE_KEYS, ResumeRefused, config_changes, refuse_unsafe
from torchrl_sherpa.training.summary import RunSummary

__all__ = [
    "RECORD_PATTERNS", "RESUME_SAFE_KEYS", "ResumeRefused", "RunDir", "RunDirLocked", "RunSummary",
    "archive_runs", "config_changes", "refuse_unsafe",
]

#: a run's record: what :meth:`RunDir.copy_record` copies (relative globs; checkpoints, videos,
#: W&B folders and the lock stay behind)
RECORD_PATTERNS = (
    "config.yaml", "config.resume-*.yaml", "summary.json", "summary_*frames.json", "eval_*.json", ".hydra/**/*.yaml",
    "*.log", "*/scalars/**/*.csv",
)
#: the patterns whose files ``max_bytes`` may leave out (the report reads none of them; the
#: in-run milestone figure reads ``scalars/eval/milestone/*.csv`` and draws what is there)
_CAPPED = ("*.log", "*/scalars/**/*.csv")
#: written by :meth:`RunDir.copy_record` into the copy: where it came from, when, the last checkpoint
RECORD_FILE = "record.json"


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
        # against what the run goes on with now: a later resume that sets a key back is recorded too
        changes = config_changes(self.current_config(), cfg)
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

    def clear_outputs(self) -> list[str]:
        """Removes what a run wrote here (checkpoints, summaries, evaluations, resume configs,
        logged CSV scalars), for ``force=true``, which starts the run over; the Hydra folder and
        the text log stay. Returns what kinds it removed.

        Examples:
            >>> import tempfile
            >>> rd = RunDir(tempfile.mkdtemp())
            >>> (rd.path / "exp/scalars").mkdir(parents=True)
            >>> _ = (rd.path / "summary.json").write_text("{}")
            >>> rd.clear_outputs(), sorted(p.name for p in rd.path.iterdir())
            (['summaries', 'scalars'], ['exp'])
        """
        removed = []
        if self.checkpoints_dir.is_dir():
            shutil.rmtree(self.checkpoints_dir)
            removed.append("checkpoints")
        for kind, pattern in (("summaries", "summary*.json"), ("evaluations", "eval_*.json"),
                              ("resume configs", "config.resume-*.yaml")):
            files = list(self.path.glob(pattern))
            for f in files:
                f.unlink()
            if files:
                removed.append(kind)
        scalars = [d for d in self.path.glob("*/scalars") if d.is_dir()]
        for d in scalars:
            shutil.rmtree(d)
        if scalars:
            removed.append("scalars")
        return removed

    def set_aside_newer(self, frames: int) -> list[str]:
        """Moves the checkpoints newer than ``frames`` into ``checkpoints/set_aside/`` (a resume
        from an older checkpoint starts another timeline: ``resume=auto`` must not go back to the
        abandoned one later); returns their names.

        Examples:
            >>> import tempfile
            >>> rd = RunDir(tempfile.mkdtemp())
            >>> for f in (100, 200, 300):
            ...     (rd.checkpoints_dir / f"ckpt_{f:012d}").mkdir(parents=True)
            ...     _ = (rd.checkpoints_dir / f"ckpt_{f:012d}" / "state.pt").write_bytes(b"")
            >>> rd.set_aside_newer(100), [c.name for c in rd.checkpoints()]
            (['ckpt_000000000200', 'ckpt_000000000300'], ['ckpt_000000000100'])
        """
        newer = [c for c in self.checkpoints() if int(c.name.split("_")[-1]) > int(frames)]
        aside = self.checkpoints_dir / "set_aside"
        for c in newer:
            aside.mkdir(exist_ok=True)
            target = aside / c.name
            if target.exists():
                shutil.rmtree(target)
            os.replace(c, target)
        return [c.name for c in newer]

    def keep_summary_aside(self, frames: int) -> Path:
        """Move ``summary.json`` to ``summary_<frames>frames.json`` (a finished run going on to a
        larger budget reads as in progress until it ends); returns the new path."""
        return self.summary_path.rename(self.path / f"summary_{frames}frames.json")

    def last_frames(self) -> int | None:
        """Frames of the last checkpoint, or of the last one the original had when this is a
        copied record (:meth:`copy_record`); ``None`` if neither."""
        ckpt = self.latest_checkpoint()
        if ckpt is not None:
            return int(ckpt.name.split("_")[-1])
        record = self.record()
        return None if record is None else record.get("last_checkpoint_frames")

    def copy_record(self, dest: str | os.PathLike, max_bytes: int = 5_000_000) -> dict:
        """Copies the run's record (:data:`RECORD_PATTERNS`: configs, summaries, ``eval_*.json``,
        logs, CSV scalars) into ``dest``, with ``record.json`` saying where it came from, the
        last checkpoint's frames and each summary's modification time, so ``report.py``
        regenerates its tables from the copy after the run directory is gone.

        Logs and CSV scalars over ``max_bytes`` are left out and named in ``record.json``; what
        the report reads is always copied. A ``dest`` that holds an earlier record of this run is
        replaced whole (a run taken on to a larger budget, an evaluation deleted); one that holds
        anything else is refused. Returns the record.

        Examples:
            >>> import tempfile
            >>> src, dst = Path(tempfile.mkdtemp()), Path(tempfile.mkdtemp()) / "copy"
            >>> _ = (src / "config.yaml").write_text("seed: 0\\n")
            >>> rec = RunDir(src).copy_record(dst)
            >>> rec["files"], rec["last_checkpoint_frames"], (dst / "config.yaml").is_file()
            (['config.yaml'], None, True)
        """
        import datetime
        import shutil

        if not self.config_path.is_file():
            raise FileNotFoundError(f"{self.path} is not a run directory (no config.yaml).")
        # a record of a record names the run it all came from
        dest, source = Path(dest), (self.record() or {}).get("copied_from", str(self.path.resolve()))
        if dest.resolve() == self.path.resolve():
            raise ValueError(f"copy_record: dest {dest} is the run directory itself.")
        if dest.exists() and any(dest.iterdir()):
            old = dest / RECORD_FILE
            copied_from = json.loads(old.read_text()).get("copied_from") if old.is_file() else None
            if copied_from != source:
                raise ValueError(f"copy_record: {dest} already holds "
                                 + (f"the record of another run ({copied_from})" if copied_from else "files that are not a run record")
                                 + f", not of {source}: archive to another place.")
        tmp = dest.with_name(dest.name + ".record-tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        files, left_out, mtimes = [], [], {}
        kept_mtimes = (self.record() or {}).get("mtimes") or {}  # a record's own, from its original
        for pattern in RECORD_PATTERNS:
            for src in sorted(self.path.glob(pattern)):
                rel = src.relative_to(self.path).as_posix()
                if not src.is_file() or rel == RECORD_FILE:
                    continue
                size = src.stat().st_size
                if size > max_bytes and pattern in _CAPPED:
                    left_out.append(f"{rel} ({size} bytes > max_bytes={max_bytes})")
                    continue
                (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, tmp / rel)
                files.append(rel)
                if rel.startswith("summary"):
                    mtimes[rel] = kept_mtimes.get(rel, src.stat().st_mtime)  # git keeps no mtimes: the report's tie-break reads these
        record = {"copied_from": source,
                  "copied_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                  "last_checkpoint_frames": self.last_frames(), "files": files, "left_out": left_out,
                  "mtimes": mtimes}
        try:
            tmp.mkdir(parents=True, exist_ok=True)
            _atomic_write(tmp / RECORD_FILE, json.dumps(record, indent=2))
            shutil.rmtree(dest, ignore_errors=True)
            os.replace(tmp, dest)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)  # no half copy left where a report would find it
        return record

    def record(self) -> dict | None:
        """``record.json`` of a copied record (:meth:`copy_record`), or ``None``."""
        path = self.path / RECORD_FILE
        return json.loads(path.read_text()) if path.is_file() else None

    def eval_path(self, frames: int, episodes: int, seed: int, num_envs: int = 10) -> Path:
        """Where ``eval_run`` writes its JSON for a checkpoint. The episodes a seed gives depend on
        the number of evaluation envs too, so another ``num_envs`` than the default 10 is in the
        name (``..._seed0_20envs.json``), and such a file never replaces the default one.

        Examples:
            >>> RunDir("r").eval_path(100, 500, 0).name, RunDir("r").eval_path(100, 500, 0, 20).name
            ('eval_100frames_500ep_seed0.json', 'eval_100frames_500ep_seed0_20envs.json')
        """
        envs = "" if num_envs == 10 else f"_{num_envs}envs"
        return self.path / f"eval_{frames}frames_{episodes}ep_seed{seed}{envs}.json"

    def write_eval(self, result: dict, out: str | os.PathLike | None = None) -> Path:
        """Writes an ``eval_run`` result (atomically) to ``out`` or :meth:`eval_path`, and returns
        where. A file there that holds what ``result`` lacks (the heuristic's play, the paired
        counts or the per-episode outcomes a report's tables read) is kept: the result goes beside
        it with the time in its name (``eval_..._seed0.20261225T150102.json``, which reports do
        not read), so a quick re-check never overwrites a full evaluation.

        Examples:
            >>> import tempfile
            >>> rd = RunDir(tempfile.mkdtemp())
            >>> full = {"frames": 100, "episodes": 4, "seed": 0, "success": 0.5, "outcomes": {}}
            >>> rd.write_eval(full).name
            'eval_100frames_4ep_seed0.json'
            >>> quick = {k: v for k, v in full.items() if k != "outcomes"}
            >>> rd.write_eval(quick).name == "eval_100frames_4ep_seed0.json"  # the full one is kept
            False
            >>> json.loads(rd.eval_path(100, 4, 0).read_text())["outcomes"]
            {}
        """
        path = Path(out) if out else self.eval_path(result["frames"], result["episodes"], result["seed"],
                                                     result.get("num_envs", 10))
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_file():
            try:
                old = json.loads(path.read_text())
            except (OSError, ValueError):
                old = {}  # unreadable: nothing to keep
            lost = [k for k in ("heuristic", "paired", "outcomes") if k in old and k not in result]
            if lost:
                stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
                path = path.with_name(f"{path.stem}.{stamp}.json")
        return _atomic_write(path, json.dumps(result, indent=2))


def archive_runs(root: str | os.PathLike, dest: str | os.PathLike, max_bytes: int = 5_000_000) -> list[dict]:
    """:meth:`RunDir.copy_record` of every run under ``root`` (each ``config.yaml`` outside a
    ``.hydra`` folder) into the same relative place under ``dest``: a runs tree of records that
    ``recipes/report.py`` reads like the original. Returns the records, in path order.

    Examples:
        >>> import tempfile
        >>> root, dest = Path(tempfile.mkdtemp()), Path(tempfile.mkdtemp())
        >>> run = root / "FetchPush-v4" / "sherpa" / "superior" / "seed0"
        >>> run.mkdir(parents=True)
        >>> _ = (run / "config.yaml").write_text("seed: 0\\n")
        >>> [r["files"] for r in archive_runs(root, dest)], (dest / "FetchPush-v4/sherpa/superior/seed0").is_dir()
        ([['config.yaml']], True)
    """
    root, dest = Path(root), Path(dest)
    if not root.is_dir():
        raise FileNotFoundError(f"archive_runs: {root} is not a directory.")
    if dest.resolve() == root.resolve():
        raise ValueError(f"archive_runs: dest {dest} is the runs tree itself.")
    if dest.resolve() in root.resolve().parents:
        raise ValueError(f"archive_runs: the runs tree {root} lies inside dest {dest}: archive to another place.")
    records = []  # a dest inside root: the copies already there are not copied again
    for cfg in sorted(root.rglob("config.yaml")):
        run = cfg.parent
        if ".hydra" in run.parts or dest.resolve() in (run.resolve(), *run.resolve().parents):
            continue
        records.append(RunDir(run).copy_record(dest / run.relative_to(root), max_bytes=max_bytes))
    return records


def _atomic_write(path: Path, text: str) -> Path:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path
