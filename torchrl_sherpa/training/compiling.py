"""The update's speed options: ``torch.compile``, CUDA graphs, and a NaN guard without a host sync.

``compile.fused`` (``auto``, the default) builds SAC's loss as :class:`~torchrl_sherpa.objectives.FusedSACLoss`:
``SACLoss``'s parameters, estimator and arithmetic without its per-update TensorDict plumbing, the
critic ensemble run as one batched matmul a layer. ``auto`` uses it wherever it has a form (the
online SAC methods' twin-critic loss) and TorchRL's loss elsewhere (TD3, REDQ, the IL methods);
``true`` refuses those, ``false`` always builds TorchRL's ``SACLoss``.
``compile.update=true`` runs the loss forward through :func:`torch.compile` (its backward is
compiled with it, by AOTAutograd); Adam stays PyTorch's (fused where the device has it).
``compile.cudagraphs=true`` captures the whole update (forward, backward, Adam step) as one CUDA
graph with :class:`tensordict.nn.CudaGraphModule`, as TorchRL's ``sota-implementations/sac`` does;
off CUDA that module runs the same function eagerly (it warns), so the option runs everywhere.
``compile.check_every=k`` checks the losses for NaN/inf once every k updates from a flag kept on
the device, instead of a ``bool(...)`` host sync before every backward pass; a bad update is then
found after its step, so it needs ``optim.on_nonfinite=raise`` (CUDA graphs imply it too).

None of these changes what an update computes: ``tests/test_compile.py`` checks that a compiled
update gives the eager losses and parameters on a fixed batch. They change only its speed, which
``benchmarks/throughput.py --compile`` measures. On the 2-core AMD EPYC CPU of ``docs/benchmarks.md``,
Inductor's update is slower than eager: its AVX2 kernels that store the boolean ReLU masks saved
for the backward pass take ~9.5 ms per 2x512x256 mask against ~0.3 ms eager (``x <= 0`` alone);
a CUDA device compiles those to Triton and is the target of these options.

Examples:
    >>> from torchrl_sherpa.training import make_config
    >>> cfg = make_config(["env.task=FetchReach-v4", "compile.update=true", "compile.check_every=10"])
    >>> check_compile(cfg)
    >>> cfg.compile["update"], cfg.compile.check_every  # cfg.compile.update: DictConfig's own update()
    (True, 10)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase

__all__ = ["COMPILE_MODES", "CompileConfig", "check_compile", "compiled_loss", "update_function", "with_autocast"]

#: a declared range, as ``config._r`` writes it: checked with every other field's
_AT_LEAST_1 = {"range": (1, None, False)}
#: ``compile.mode``: torch.compile's modes (null: its default)
COMPILE_MODES = (None, "default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")


@dataclass
class CompileConfig:
    """Speed options for the update (the fused loss on where it applies, the others off by default; none
    changes what is computed).

    Examples:
        >>> c = CompileConfig()
        >>> c.fused, c.update, c.cudagraphs, c.check_every  # the defaults: fused loss where it applies
        ('auto', False, False, 1)
    """

    #: auto | true | false: SAC's loss on plain tensors (FusedSACLoss: the critics as one batched matmul a
    #: layer, no TensorDict plumbing; the same losses). auto: wherever it has a form (SAC's twin critics)
    fused: Any = "auto"
    update: bool = False  #: the loss forward (and with it its backward) through torch.compile
    mode: Optional[str] = None  #: torch.compile's mode: null | default | reduce-overhead | max-autotune | max-autotune-no-cudagraphs
    #: forward, backward and Adam step as one CUDA graph (tensordict CudaGraphModule; eager off CUDA)
    cudagraphs: bool = False
    warmup: int = field(default=3, metadata=_AT_LEAST_1)  #: eager updates before the CUDA graph is captured
    #: updates between two NaN/inf checks of the losses (> 1: no host sync per update; needs optim.on_nonfinite=raise)
    check_every: int = field(default=1, metadata=_AT_LEAST_1)


def check_compile(cfg: DictConfig) -> None:
    """Refuses a ``compile`` section that cannot run, naming the field."""
    c = cfg.compile
    if c.fused != "auto" and not isinstance(c.fused, bool):
        raise ValueError(f"compile.fused={c.fused!r}: use auto, true or false.")
    if c.mode not in COMPILE_MODES:
        raise ValueError(f"compile.mode={c.mode!r}: use null or one of {', '.join(COMPILE_MODES[1:])}.")
    if (c.cudagraphs or c.check_every > 1) and cfg.optim.on_nonfinite != "raise":
        what = "compile.cudagraphs=true" if c.cudagraphs else f"compile.check_every={c.check_every}"
        raise ValueError(
            f"{what} finds a NaN/inf loss only after its optimizer step, so it cannot skip that batch: "
            f"optim.on_nonfinite={cfg.optim.on_nonfinite!r} needs compile.cudagraphs=false and compile.check_every=1 "
            "(or use optim.on_nonfinite=raise)."
        )


def compiled_loss(loss_module: torch.nn.Module, mode: str | None = None) -> Callable[[TensorDictBase], TensorDictBase]:
    """``loss_module``'s forward through :func:`torch.compile` (the module itself, and so the run's
    checkpoints, stay as they are)."""
    return torch.compile(loss_module.forward, mode=None if mode == "default" else mode)


def with_autocast(loss_fn: Callable[[TensorDictBase], TensorDictBase], dtype: torch.dtype | None,
                  device_type: str = "cpu") -> Callable[[TensorDictBase], TensorDictBase]:
    """``loss_fn`` computed under :func:`torch.autocast` (``optim.autocast``), or itself if ``dtype`` is None."""
    if dtype is None:
        return loss_fn

    def autocast_loss(batch: TensorDictBase) -> TensorDictBase:
        with torch.autocast(device_type, dtype=dtype):
            return loss_fn(batch)

    return autocast_loss


def update_function(
    loss_fn: Callable[[TensorDictBase], TensorDictBase],
    optimizer: torch.optim.Optimizer,
    terms: Callable[[TensorDictBase], list[str]],
    cudagraphs: bool = False,
    warmup: int = 3,
) -> Callable[[TensorDictBase], TensorDictBase]:
    """One whole update, ``batch -> losses``: forward, the sum of the ``terms(losses)``, backward,
    ``optimizer.step()``, ``zero_grad``. The losses come back detached, with the summed loss as
    ``"_total"`` (the caller checks it for NaN/inf, after the step). ``cudagraphs=True`` wraps it
    in :class:`tensordict.nn.CudaGraphModule` (one CUDA graph after ``warmup`` eager calls)."""

    def update(batch: TensorDictBase) -> TensorDictBase:
        losses = loss_fn(batch)
        total = sum(losses.get(k).float() for k in terms(losses))
        total.backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        out = losses.detach()
        out.set("_total", total.detach())
        return out

    if not cudagraphs:
        return update
    import warnings

    from tensordict.nn import CudaGraphModule

    with warnings.catch_warnings():
        if not torch.cuda.is_available():  # documented: eager off CUDA
            warnings.filterwarnings("ignore", message=".*without CUDA device available.*")
        return CudaGraphModule(update, in_keys=[], out_keys=[], warmup=warmup)
