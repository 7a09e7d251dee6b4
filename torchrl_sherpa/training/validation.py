"""Checks of a run's config values, before anything is built: each refusal names the field, the
value and what is allowed (types and unknown keys are the schema's job, :mod:`.config`).

Examples:
    >>> from torchrl_sherpa.training.config import make_config
    >>> validate_config(make_config(["env.task=FetchReach-v4"]))  # a good config passes silently
"""

from __future__ import annotations

from dataclasses import fields, is_dataclass

from omegaconf import DictConfig

from torchrl_sherpa.envs import task_spec
from torchrl_sherpa.heuristics import make_heuristic
from torchrl_sherpa.heuristics.loading import check_heuristic_source
from torchrl_sherpa.training.compiling import check_compile
from torchrl_sherpa.training.config import SherpaConfig, make_config
from torchrl_sherpa.training.levers import check_levers
from torchrl_sherpa.training.loggers import LOGGER_BACKENDS
from torchrl_sherpa.training.methods import get_method, split_replay

__all__ = ["LOGGER_BACKENDS", "ConfigError", "check_device", "check_ranges", "check_stop_at", "validate_config"]

def check_ranges(cfg: DictConfig, schema: type = None, prefix: str = "") -> None:
    """Checks every field with a declared range (:func:`~torchrl_sherpa.training.config._r`); the
    error names the field, the value and the allowed range.

    Examples:
        >>> check_ranges(make_config(["optim.gamma=1.5"]))
        Traceback (most recent call last):
        ...
        ValueError: optim.gamma=1.5 is out of range: it must be in [0, 1].
    """
    for f in fields(schema or SherpaConfig):
        value = cfg.get(f.name)
        section = _section(f)
        if section is not None:
            check_ranges(value, section, f"{prefix}{f.name}.")
            continue
        rng = f.metadata.get("range")
        if rng is None or value is None:
            continue
        lo, hi, above = rng
        low_ok = lo is None or (value > lo if above else value >= lo)
        if isinstance(value, bool) or not low_ok or (hi is not None and value > hi):
            if hi is None:
                allowed = f"> {lo}" if above else f">= {lo}"
            else:
                allowed = f"in {'(' if above else '['}{lo}, {hi}]"
            raise ValueError(f"{prefix}{f.name}={value!r} is out of range: it must be {allowed}.")


def _section(f) -> type | None:
    """The dataclass of a section field (its ``default_factory``), else None."""
    factory = f.default_factory
    return factory if isinstance(factory, type) and is_dataclass(factory) else None


def check_stop_at(stop_at) -> None:
    """``eval.stop_at_success``: null or a success rate in [0, 1] (a bool is refused)."""
    if stop_at is not None and (isinstance(stop_at, bool) or not 0.0 <= float(stop_at) <= 1.0):
        raise ValueError(f"eval.stop_at_success={stop_at!r}: use a success rate in [0, 1] or null.")


def check_device(device: str, field: str = "device") -> None:
    """``device`` (the config field ``field``): ``cpu``, ``auto``, or a CUDA device this machine has."""
    import torch

    if device in ("cpu", "auto"):
        return
    try:
        dev = torch.device(device)
    except RuntimeError as err:
        raise ValueError(f"{field}={device!r} is no device ({err}); use cpu, cuda, cuda:<n> or auto.") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"{field}={device!r}: CUDA is not available here (torch {torch.__version__}, "
                         f"torch.cuda.is_available() is False); use {field}=cpu or {field}=auto.")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ValueError(f"{field}={device!r}: this machine has {torch.cuda.device_count()} CUDA device(s).")
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"{field}={device!r}: use cpu, cuda, cuda:<n> or auto.")



class ConfigError(ValueError):
    """A config value that :func:`validate_config` refuses; the message names the field, the value
    and what is allowed. A ``ValueError``, so ``except ValueError`` still catches it; the recipes
    print it as one line and exit with status 2.

    Examples:
        >>> try:
        ...     validate_config(make_config(["relay.num_segments=0"]))
        ... except ConfigError as err:
        ...     print(err)
        relay.num_segments=0 is out of range: it must be >= 1.
    """


def validate_config(cfg: DictConfig) -> None:
    """Refuses a bad config before anything is built, with a message that names the field.

    Types and keys are the schema's job; this checks values: the task, the method and its own
    checks (:attr:`~torchrl_sherpa.training.methods.Method.validate`), choices, ranges and
    divisibility. Raises :class:`ConfigError` (a ``ValueError``).
    """
    try:
        _check_values(cfg)
    except ConfigError:
        raise
    except ValueError as err:  # every check below states its field in a ValueError
        raise ConfigError(str(err)) from err


def _check_values(cfg: DictConfig) -> None:
    spec = task_spec(cfg.env.task)  # ValueError naming known tasks
    method = get_method(cfg.method)  # ValueError naming known methods
    check_ranges(cfg)
    check_device(cfg.device)
    check_device(cfg.replay_buffer.device, "replay_buffer.device")
    check_compile(cfg)
    if any(int(h) < 1 for h in cfg.network.hidden):
        raise ValueError(f"network.hidden={list(cfg.network.hidden)}: every layer needs >= 1 unit.")
    if cfg.replay_buffer.batch_size > cfg.replay_buffer.size:
        raise ValueError(f"replay_buffer.batch_size={cfg.replay_buffer.batch_size} is larger than "
                         f"replay_buffer.size={cfg.replay_buffer.size}: it could only sample with replacement.")
    if not cfg.heuristic.get("source"):
        make_heuristic(cfg.env.task, cfg.heuristic.variant)  # ValueError naming tasks / variants
    else:  # its form and file; its code runs (and is validated on a probe env) when the run builds it
        try:
            check_heuristic_source(str(cfg.heuristic.source))
        except FileNotFoundError as err:
            raise ValueError(str(err)) from None
    if cfg.logger.backend not in LOGGER_BACKENDS:
        raise ValueError(f"logger.backend={cfg.logger.backend!r}: use one of {', '.join(LOGGER_BACKENDS)}.")
    for name, value, allowed in (
        ("optim.target_update", cfg.optim.target_update, ("auto", "hard", "soft")),
        ("optim.on_nonfinite", cfg.optim.on_nonfinite, ("raise", "skip")),
    ):
        if value not in allowed:
            raise ValueError(f"{name}={value!r}: use one of {', '.join(allowed)}.")
    if cfg.optim.fused != "auto" and not isinstance(cfg.optim.fused, bool):
        raise ValueError(f"optim.fused={cfg.optim.fused!r}: use auto, true or false.")
    n = cfg.relay.num_segments
    if isinstance(n, bool) or not isinstance(n, int) or n < 1 or n > spec.max_episode_steps:
        raise ValueError(
            f"relay.num_segments={n!r} is impossible for {cfg.env.task}: it must be an integer in "
            f"[1, {spec.max_episode_steps}] (episodes have {spec.max_episode_steps} steps)."
        )
    if cfg.collector.frames_per_batch % cfg.env.num_envs:
        raise ValueError(
            f"collector.frames_per_batch={cfg.collector.frames_per_batch} must be a positive multiple of "
            f"env.num_envs={cfg.env.num_envs}."
        )
    if cfg.collector.total_frames < cfg.collector.frames_per_batch:
        raise ValueError("collector.total_frames must be >= collector.frames_per_batch.")
    if method.learns:
        method.check(cfg)
        check_levers(cfg, method, split=method.replay is split_replay)

