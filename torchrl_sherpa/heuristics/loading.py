"""Loading user-written heuristics (``path/to/file.py:ClassName`` or ``module:Class``) and checking them."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

__all__ = ["HeuristicValidationError", "build_heuristic", "check_heuristic_source", "load_heuristic", "validate_heuristic"]


class HeuristicValidationError(ValueError):
    """A heuristic that cannot drive the env (each check has its own message)."""


def check_heuristic_source(source: str) -> None:
    """Checks the form of a ``heuristic.source`` without running any of its code: ``where:ClassName``,
    where ``where`` ends in ``.py`` that the file exists, otherwise that its top-level package is
    loaded or can be found on the path (located, not imported), and the module too when its parent
    package is imported already; a missing submodule of a package not yet imported shows when
    :func:`load_heuristic` imports it. Raises ``ValueError`` or ``FileNotFoundError``.

    Examples:
        >>> check_heuristic_source("torchrl_sherpa.heuristics.strategies:ReachHeuristic")
        >>> check_heuristic_source("mine.py")
        Traceback (most recent call last):
        ValueError: heuristic.source must look like 'path/to/file.py:ClassName' or 'module:ClassName', got 'mine.py'.
        >>> check_heuristic_source("no_such_package.heuristics:Mine")
        Traceback (most recent call last):
        ValueError: heuristic.source='no_such_package.heuristics:Mine': no module 'no_such_package' can be imported here; give a file ('path/to/file.py:ClassName') or an installed module.
    """
    where, _, name = source.rpartition(":")
    if not where or not name:
        raise ValueError(f"heuristic.source must look like 'path/to/file.py:ClassName' or 'module:ClassName', got {source!r}.")
    if where.endswith(".py"):
        if not Path(where).expanduser().resolve().is_file():
            raise FileNotFoundError(f"heuristic.source: no file {Path(where).expanduser().resolve()}.")
    else:
        parent = where.rpartition(".")[0]
        # the top package, and the module itself where its parent is imported already (no new code runs)
        for module in (where.split(".")[0],) + ((where,) if parent in sys.modules else ()):
            if not _findable(module):
                raise ValueError(f"heuristic.source={source!r}: no module {module!r} can be imported here; "
                                 "give a file ('path/to/file.py:ClassName') or an installed module.")


def _findable(module: str) -> bool:
    """A module is loaded already (``__main__``, one made at run time) or can be located on the
    path. Nothing new is imported for a top-level module, nor for a submodule whose parent is
    imported already (the only ones this is asked about)."""
    if module in sys.modules:
        return True
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def load_heuristic(source: str, **kwargs) -> TensorDictModuleBase:
    """Instantiates a user heuristic from ``"path/to/file.py:ClassName"`` or ``"package.module:ClassName"``.

    This executes the user's code: it is an explicit opt-in (``heuristic.source=...``).

    Examples:
        >>> h = load_heuristic("torchrl_sherpa.heuristics.strategies:ReachHeuristic", action_dim=4)
        >>> type(h).__name__
        'ReachHeuristic'
    """
    check_heuristic_source(source)
    where, name = source.rsplit(":", 1)
    if where.endswith(".py"):
        path = Path(where).expanduser().resolve()
        mod_name = f"_sherpa_user_heuristic_{path.stem}"
        spec = importlib.util.spec_from_file_location(mod_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[mod_name] = module
        spec.loader.exec_module(module)
    else:
        try:
            module = importlib.import_module(where)
        except ModuleNotFoundError as err:
            if err.name is None or not (where == err.name or where.startswith(err.name + ".")):
                raise  # the user's module imports something missing: its own traceback says what
            raise ValueError(f"heuristic.source={source!r}: no module {err.name!r} can be imported here.") from None
    try:
        cls = getattr(module, name)
    except AttributeError:
        raise ValueError(f"heuristic.source: {where} defines no {name!r}.") from None
    obj = cls(**kwargs)
    if not isinstance(obj, TensorDictModuleBase):
        raise HeuristicValidationError(
            f"{name} must be a tensordict.nn.TensorDictModuleBase (subclass torchrl_sherpa.heuristics.Heuristic)."
        )
    return obj


def validate_heuristic(heuristic, env: EnvBase, batch: int = 16, action_key="action") -> None:
    """Checks a heuristic on a sample batch of real states before training.

    Checks, each with its own error: it runs; it writes ``action_key``; the action has the env's
    action shape for a batch (so it is batched, not per-env Python code); it is finite; it lies
    inside the action bounds; and each row depends on its own state only. Condition sets, when
    present, must be bool ``[B, K]`` with at most one true per row.

    Raises:
        HeuristicValidationError
    """
    states = env.rollout(batch, break_when_any_done=False).reshape(-1)[:batch]
    td = states.select(*heuristic.in_keys, strict=False)
    missing = [k for k in heuristic.in_keys if k not in td.keys(True)]
    if missing:
        raise HeuristicValidationError(f"The heuristic reads {missing}, which the env does not provide (it gives {sorted(map(str, states.keys()))}).")
    try:
        out = heuristic(td.clone())
    except Exception as err:
        raise HeuristicValidationError(f"The heuristic raised {type(err).__name__} on a batch of {batch} states: {err}") from err
    action = out.get(action_key, None) if hasattr(out, "get") else None
    if action is None:
        raise HeuristicValidationError(f"The heuristic wrote no {action_key!r} entry.")
    spec = env.full_action_spec_unbatched[action_key]
    expected = (batch, *spec.shape)
    if tuple(action.shape) != expected:
        raise HeuristicValidationError(
            f"The heuristic's action has shape {tuple(action.shape)} for a batch of {batch}; expected {expected}. "
            "Heuristics must be batched tensor code over the leading dimensions."
        )
    if not bool(torch.isfinite(action).all()):
        raise HeuristicValidationError("The heuristic returned non-finite actions (NaN or inf).")
    low, high = spec.space.low, spec.space.high
    if bool((action < low - 1e-6).any() or (action > high + 1e-6).any()):
        raise HeuristicValidationError(
            f"The heuristic's actions leave the bounds [{low.min().item()}, {high.max().item()}] "
            f"(got min {action.min().item():.3f}, max {action.max().item():.3f}): clamp them."
        )
    single = heuristic(td[:1].clone()).get(action_key)
    if not torch.allclose(single, action[:1], atol=1e-5):
        raise HeuristicValidationError("The heuristic's action for one state changes with the other states of the batch.")
    cond_fn = getattr(heuristic, "conditions", None)
    if callable(cond_fn) and getattr(heuristic, "num_conditions", 0):
        cond = cond_fn(td.get(heuristic.observation_key), td.get(heuristic.goal_key))
        if cond.dtype != torch.bool or tuple(cond.shape) != (batch, heuristic.num_conditions):
            raise HeuristicValidationError(
                f"conditions() must return a bool tensor of shape {(batch, heuristic.num_conditions)}, got {cond.dtype} {tuple(cond.shape)}."
            )
        if bool((cond.sum(-1) > 1).any()):
            raise HeuristicValidationError("conditions() must be mutually exclusive: more than one holds on some state.")


def build_heuristic(
    task: str, variant: str = "superior", source: str | None = None, compile: bool = False, seed: int = 0
) -> TensorDictModuleBase:
    """A task's heuristic: the built-in ``variant``, or user code from ``source`` checked by
    :func:`validate_heuristic` on a probe env of its own.

    The probe env is built and closed here (``make_env(task, seed=seed)``), never the caller's
    env, so that checking a user heuristic consumes no reset of an evaluation env: the same
    seeded env then plays the same episodes for a built-in and a loaded heuristic, and an
    actor and its heuristic pair episode by episode. ``compile=True`` fuses its tensor ops
    (:meth:`~torchrl_sherpa.heuristics.Heuristic.compile_core`).

    Examples:
        >>> h = build_heuristic("FetchReach-v4", source="torchrl_sherpa.heuristics.strategies:ReachHeuristic")
        >>> type(h).__name__
        'ReachHeuristic'
    """
    from torchrl_sherpa.envs import make_env
    from torchrl_sherpa.heuristics.registry import make_heuristic

    if not source:
        heuristic = make_heuristic(task, variant)
    else:
        heuristic = load_heuristic(source)
        probe = make_env(task, seed=int(seed))
        try:
            validate_heuristic(heuristic, probe)
        finally:
            probe.close()
    if compile:
        if not hasattr(heuristic, "compile_core"):
            raise ValueError(
                "heuristic.compile=true needs a torchrl_sherpa.heuristics.Heuristic subclass "
                f"(got {type(heuristic).__name__})."
            )
        heuristic.compile_core()
    return heuristic
