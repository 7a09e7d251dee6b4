"""Atomic checkpoints: state dicts in one file, replay storages dumped beside it."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import torch

__all__ = [
    "CheckpointError", "FORMAT_VERSION", "list_checkpoints", "load_checkpoint", "remove_partial", "save_checkpoint",
    "verify_checkpoint",
]

#: bumped whenever the checkpoint layout changes incompatibly
FORMAT_VERSION = 2  # 2: replay buffers as their filled rows (buffer.pt), not rb.dumps


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used (truncated, from another task or version)."""


def _ckpt_dir(root: Path, frames: int) -> Path:
    return root / f"ckpt_{frames:012d}"


def list_checkpoints(root: str | os.PathLike) -> list[Path]:
    """Complete checkpoints under ``root``, oldest first."""
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(p for p in root.glob("ckpt_*") if (p / "state.pt").is_file() and not p.name.endswith(".tmp"))


def _dump_buffer(rb, path: Path) -> None:
    """Writes the *filled* rows of a replay buffer with its writer and sampler state.

    TorchRL's ``rb.dumps`` memory-maps the whole preallocated storage, i.e. every one of a
    1,000,000-row buffer's rows even when it holds 200 (hundreds of MB per checkpoint); only
    the stored rows are written here, in storage order, so a reload puts each row back at its
    index. The buffer's ``torch.Generator`` is not written: it is the caller's (a run saves its
    generators once, :class:`~torchrl_sherpa.training.RunState`, since D_H and D_RL share one).
    """
    path.mkdir()
    n = len(rb)
    torch.save(
        {
            "rows": n,
            "data": rb.storage[:n].clone() if n else None,
            "writer": rb.writer.state_dict(),
            "sampler": rb.sampler.state_dict(),
        },
        path / "buffer.pt",
    )


def _load_buffer(rb, path: Path) -> None:
    """Inverse of :func:`_dump_buffer` (the buffer must be built with the same capacity)."""
    state = torch.load(path / "buffer.pt", map_location="cpu", weights_only=False)
    rb.empty()
    if state["rows"]:
        rb.extend(state["data"])
    rb.writer.load_state_dict(state["writer"])
    rb.sampler.load_state_dict(state["sampler"])


def save_checkpoint(
    root: str | os.PathLike,
    frames: int,
    state: dict[str, Any],
    buffers: dict[str, Any] | None = None,
    keep: int = 2,
) -> Path:
    """Writes ``state`` (``torch.save``) and the filled rows of each replay buffer atomically.

    Everything goes to a temporary folder that is renamed into place once complete, so a
    crash mid-write leaves the previous checkpoints intact. Only the last ``keep`` are kept.

    Examples:
        >>> import tempfile
        >>> d = tempfile.mkdtemp()
        >>> p = save_checkpoint(d, 10, {"x": torch.ones(1)})
        >>> load_checkpoint(p)["x"]
        tensor([1.])
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    final = _ckpt_dir(root, int(frames))
    tmp = final.with_name(final.name + ".tmp")
    payload = dict(state)
    payload["format_version"] = FORMAT_VERSION
    # an empty buffer (D_H of a run whose episodes were all actor-led so far, a HER buffer
    # before its first finished episode) has nothing to dump: recorded by name
    empty = [name for name, rb in (buffers or {}).items() if len(rb) == 0]
    payload["empty_buffers"] = empty
    try:
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        torch.save(payload, tmp / "state.pt")
        for name, rb in (buffers or {}).items():
            if name not in empty:
                _dump_buffer(rb, tmp / name)
    except (OSError, RuntimeError) as err:
        # torch.save reports a full disk as a RuntimeError from its zip writer
        shutil.rmtree(tmp, ignore_errors=True)
        free = shutil.disk_usage(root).free
        raise CheckpointError(
            f"Could not write the checkpoint at frame {frames} to {root} ({type(err).__name__}: "
            f"{str(err).splitlines()[0] if str(err) else err!r}; {free / 2**20:.0f} MiB free on that disk). "
            "The partial files were removed and the older checkpoints are kept."
        ) from err
    if final.exists():  # the same frame again (a run's closing save): the old one goes only once the new is in
        old = final.with_name(f"replaced_{final.name}")  # no ckpt_* name: never listed, never loaded
        shutil.rmtree(old, ignore_errors=True)
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, final)
    for old in list_checkpoints(root)[: -max(int(keep), 1)]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def remove_partial(root: str | os.PathLike) -> list[Path]:
    """Removes the ``ckpt_*.tmp`` folders a crash mid-write left under ``root``; returns them."""
    root = Path(root)
    gone = sorted(root.glob("ckpt_*.tmp")) if root.is_dir() else []
    for p in gone:
        shutil.rmtree(p, ignore_errors=True)
    return gone


def verify_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Reads a checkpoint's state and opens each of its buffer files (memory-mapped, so without
    reading the rows): a truncated or garbage file raises :class:`CheckpointError` naming it.
    Returns the state (:func:`load_checkpoint` without buffers)."""
    path = Path(path)
    state = load_checkpoint(path)
    empty = set(state.get("empty_buffers", ()))
    for sub in sorted(p for p in path.iterdir() if p.is_dir()):
        if sub.name in empty:
            continue
        file = sub / "buffer.pt"
        try:
            torch.load(file, map_location="cpu", weights_only=False, mmap=True)
        except Exception as err:
            raise CheckpointError(f"Replay buffer file {file} is unreadable ({type(err).__name__}: {err}).") from err
    return state


def load_checkpoint(path: str | os.PathLike, buffers: dict[str, Any] | None = None) -> dict[str, Any]:
    """Reads a checkpoint written by :func:`save_checkpoint`; loads the buffers in place.

    Raises:
        CheckpointError: when the file is missing, truncated or of another format version.
    """
    path = Path(path)
    file = path / "state.pt"
    if not file.is_file():
        raise CheckpointError(f"No checkpoint at {path} (missing {file.name}).")
    try:
        state = torch.load(file, map_location="cpu", weights_only=False)
    except Exception as err:
        raise CheckpointError(
            f"Checkpoint {file} is unreadable ({type(err).__name__}: {err}); it may be truncated. "
            "resume=<run dir> passes over it to the newest checkpoint that loads; "
            "resume=<run dir>/checkpoints/ckpt_<frames> picks one."
        ) from err
    version = state.get("format_version") if isinstance(state, dict) else None
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"Checkpoint {file} has format version {version!r}; this torchrl_sherpa reads version "
            f"{FORMAT_VERSION}."
        )
    empty = set(state.get("empty_buffers", ()))
    for name, rb in (buffers or {}).items():
        if name in empty:
            rb.empty()
            continue
        try:
            _load_buffer(rb, path / name)
        except Exception as err:
            raise CheckpointError(f"Replay buffer {name!r} in {path} could not be loaded: {err}") from err
    return state
