"""What one checkpoint holds: :class:`RunState`, a run's stateful parts by name (loss, optimiser,
policy, hooks, generators, global RNG, replay buffers), saved and restored together, with the run's
full config inside and checked on resume (:func:`~torchrl_sherpa.training.rundir.refuse_unsafe`).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.checkpoint import GlobalRNGState

from torchrl_sherpa.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_sherpa.training.rundir import config_changes, refuse_unsafe

__all__ = ["RunState"]

log = logging.getLogger(__name__)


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


class _GlobalRNG(GlobalRNGState):
    """TorchRL's process-global RNG state, restorable where the checkpoint's accelerator is
    absent (``device`` is a key a resume may change): a CUDA run resumed on a CPU machine goes on
    without the CUDA generators' state, with a warning, where TorchRL's raises."""

    def load_state_dict(self, state_dict) -> None:
        state = dict(state_dict)
        if "torch_cuda" in state and not torch.cuda.is_available():
            del state["torch_cuda"]
            log.warning("the checkpoint holds CUDA RNG state, but CUDA is not available here: the CPU, numpy "
                        "and Python RNGs are restored, the CUDA ones are not")
        super().load_state_dict(state)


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
    #: parts a checkpoint written before they were saved may lack: restored where present, left
    #: as built (with a note in the log) where not
    optional: tuple[str, ...] = ()

    def _all_parts(self) -> dict[str, Any]:
        parts = dict(self.parts)
        parts.update({k: _Attr(obj, *names) for k, (obj, *names) in self.attrs.items()})
        parts["generators"] = _Generators(self.generators)
        parts["global_rng"] = _GlobalRNG()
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
        missing = [k for k in parts if k not in state["parts"] and k not in self.optional]
        if missing:
            raise CheckpointError(f"Checkpoint {checkpoint} lacks the state of {', '.join(missing)}.")
        for k, p in parts.items():
            if k in state["parts"]:
                p.load_state_dict(state["parts"][k])
            else:
                log.info("checkpoint %s predates saving %s: it goes on as built", checkpoint, k)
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
