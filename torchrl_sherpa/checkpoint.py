"""Atomic checkpoints: state dicts in one file, replay storages dumped beside it."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import torch

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint", "list_checkpoints", "FORMAT_VERSION"]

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
    """Writes the *filled* rows of a replay buffer with its writer, sampler and RNG state.

    TorchRL's ``rb.dumps`` memory-maps the whole preallocated storage, i.e. every one of a
    1,000,000-row buffer's rows even when it holds 200 (hundreds of MB per checkpoint); only
    the stored rows are written here, in storage order, so a reload puts each row back at its
    index.
    """
    path.mkdir()
    n = len(rb)
    rng = getattr(rb, "_rng", None)
    torch.save(
        {
            "rows": n,
            "data": rb.storage[:n].clone() if n else None,
            "writer": rb._writer.state_dict(),
            "sampler": rb._sampler.state_dict(),
            "rng": rng.get_state() if isinstance(rng, torch.Generator) else None,
        },
        path / "buffer.pt",
    )


def _load_buffer(rb, path: Path) -> None:
    """Inverse of :func:`_dump_buffer` (the buffer must be built with the same capacity)."""
    state = torch.load(path / "buffer.pt", map_location="cpu", weights_only=False)
    rb.empty()
    if state["rows"]:
        rb.extend(state["data"])
    rb._writer.load_state_dict(state["writer"])
    rb._sampler.load_state_dict(state["sampler"])
    rng = getattr(rb, "_rng", None)
    if state["rng"] is not None and isinstance(rng, torch.Generator):
        rng.set_state(state["rng"])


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
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    payload = dict(state)
    payload["format_version"] = FORMAT_VERSION
    # an empty buffer (D_H of a run whose episodes were all actor-led so far, a HER buffer
    # before its first finished episode) has nothing to dump: recorded by name
    empty = [name for name, rb in (buffers or {}).items() if len(rb) == 0]
    payload["empty_buffers"] = empty
    torch.save(payload, tmp / "state.pt")
    for name, rb in (buffers or {}).items():
        if name not in empty:
            _dump_buffer(rb, tmp / name)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    for old in list_checkpoints(root)[: -max(int(keep), 1)]:
        shutil.rmtree(old, ignore_errors=True)
    return final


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
            "Resume from an earlier checkpoint or delete this one."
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
