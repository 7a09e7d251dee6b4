"""Run labels and heuristic ids: the one grammar that run directories, sweeps and reports share.

A run's **label** is its method, then ``+pr`` with phase rewards, then ``-seg<n>`` for a relay
with other than two segments (methods that have segments only), then ``@<preset>`` for a run of
a preset (``+preset=<name>``, ``recipes/config/preset/``: options beyond the paper). Its **heuristic id** is the
heuristic variant (``superior``, ``inferior``) or, for user code (``heuristic.source=``),
``user-<ClassName>-<8 hex digits of the source's hash>``. The run directory is
``runs/<task>/<label>/<heuristic id>/seed<seed>``.

Examples:
    >>> run_label("sherpa", True, 2), run_label("sherpa", False, 5), run_label("sac_her", True)
    ('sherpa+pr', 'sherpa-seg5', 'sac_her+pr')
    >>> run_label("sherpa", False, 2, preset="fast")
    'sherpa@fast'
    >>> parse_method_label("sherpa+pr-seg5")
    {'method': 'sherpa', 'phase_reward': True, 'num_segments': 5, 'preset': None}
    >>> split_segments("sherpa+pr-seg3"), split_segments("herpa")
    (('sherpa+pr', 3), ('herpa', 2))
    >>> heuristic_id("inferior"), heuristic_id("superior", "torchrl_sherpa.heuristics:ReachHeuristic")
    ('inferior', 'user-ReachHeuristic-474cb183')
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Sequence

from omegaconf import OmegaConf

from torchrl_sherpa.training.methods import METHODS, method_names

__all__ = [
    "DEFAULT_SEGMENTS", "LabelError", "config_label", "heuristic_id", "parse_method_label", "register_resolvers", "resumed_run_path",
    "run_dir_for", "run_label", "split_segments",
]

DEFAULT_SEGMENTS = 2
_LABEL = re.compile(r"^(?P<method>[a-z][a-z0-9_]*)(?P<pr>\+pr)?(?:-seg(?P<n>[0-9]+))?(?:@(?P<preset>[a-z][a-z0-9_]*))?$")
_SEG = re.compile(r"^(?P<base>.+)-seg(?P<n>[0-9]+)(?P<preset>@[a-z][a-z0-9_]*)?$")


class LabelError(ValueError):
    """A method label that names no run; the message names the fix."""


def run_label(method: str, phase_reward: bool = False, num_segments: int = DEFAULT_SEGMENTS,
              preset: str | None = None) -> str:
    """The name a run's method goes by in run directories and reports (see the module doc).

    A method that takes no phase rewards (the heuristic: it does not learn) never gets ``+pr``;
    only a method with segments (SHERPA) gets ``-seg<n>``; a preset adds ``@<preset>``.
    """
    spec = METHODS.get(str(method))
    label = str(method)
    if phase_reward and (spec is None or spec.phase_rewards):
        label += "+pr"
    if spec is not None and spec.segments and int(num_segments) != DEFAULT_SEGMENTS:
        label += f"-seg{int(num_segments)}"
    if preset is not None and str(preset).lower() not in ("", "none", "null"):
        label += f"@{preset}"
    return label


def config_label(cfg) -> str:
    """:func:`run_label` of a run config (its method, phase rewards, segments and preset)."""
    return run_label(cfg.method, bool(cfg.get("phase_reward", False)), cfg.relay.num_segments, cfg.get("preset"))


def parse_method_label(label: str, known: Sequence[str] | None = None) -> dict:
    """Splits a method label into ``method``, ``phase_reward`` and ``num_segments``.

    The label must be exactly what :func:`run_label` names that run (so ``sherpa-seg2`` is
    written ``sherpa``), so that run directories and reports show the label asked for.

    Raises:
        LabelError: unknown method, or a label that is not the canonical name of its run.
    """
    known = tuple(known) if known is not None else method_names()
    m = _LABEL.match(str(label))
    if m is None or m["method"] not in known:
        raise LabelError(
            f"Unknown method label {label!r}. A label is a method ({', '.join(known)}), then "
            "'+pr' for phase rewards, then '-seg<n>' for a SHERPA relay with n segments, "
            "then '@<preset>' for a preset of recipes/config/preset/, "
            "e.g. sherpa, sherpa+pr, sherpa-seg5, sherpa+pr-seg3, sherpa@fast."
        )
    parsed = {"method": m["method"], "phase_reward": bool(m["pr"]),
              "num_segments": int(m["n"]) if m["n"] else DEFAULT_SEGMENTS, "preset": m["preset"]}
    canonical = run_label(parsed["method"], parsed["phase_reward"], parsed["num_segments"], parsed["preset"])
    if canonical != label:
        raise LabelError(
            f"Method label {label!r} names the run {canonical!r} (segments exist only for sherpa, "
            f"the default is {DEFAULT_SEGMENTS}, the heuristic takes no phase rewards): write {canonical!r}."
        )
    return parsed


def split_segments(label: str) -> tuple[str, int]:
    """``(label without -seg<n>, n)``; ``n`` is the default 2 when the label has none."""
    m = _SEG.match(str(label))
    return (m["base"] + (m["preset"] or ""), int(m["n"])) if m else (str(label), DEFAULT_SEGMENTS)


def heuristic_id(variant: str, source: str | None = None) -> str:
    """The variant, or ``user-<ClassName>-<hash>`` for a user heuristic (see the module doc).

    The hash is of the source with its file path made absolute, so the same file named from
    two working directories is one heuristic, and two files with the same class are two.
    """
    if not source or str(source).lower() in ("none", "null"):
        return str(variant)
    where, _, name = str(source).rpartition(":")
    if where.endswith(".py"):
        where = str(Path(where).expanduser().resolve())
    digest = hashlib.sha1(f"{where}:{name}".encode()).hexdigest()[:8]
    return f"user-{re.sub(r'[^A-Za-z0-9_]', '_', name) or 'heuristic'}-{digest}"


def resumed_run_path(resume: str | None) -> Path | None:
    """The run directory a ``resume=`` value names: ``None`` for no value or ``"auto"`` (the
    configured directory), the run of a ``<run>/checkpoints/ckpt_<frames>`` directory, else the
    value itself.

    Examples:
        >>> resumed_run_path("auto") is None, resumed_run_path("runs/r/checkpoints/ckpt_000000001000").as_posix()
        (True, 'runs/r')
    """
    if not resume or resume == "auto":
        return None
    path = Path(resume)
    if path.name.startswith("ckpt_") and path.parent.name == "checkpoints":
        return path.parent.parent
    return path


def register_resolvers() -> None:
    """Registers ``${run_label:method,phase_reward,num_segments}``, ``${heuristic_id:variant,source}``
    and ``${run_dir:resume,default}`` with OmegaConf (idempotent), for ``hydra.run.dir``, and
    ``${hydra_subdir:resume,output_dir}`` for ``hydra.output_subdir`` (:func:`hydra_subdir`: a
    resumed or relaunched job keeps its Hydra record in ``.hydra/resume-<n>/``, so the start's
    ``.hydra/`` stays as it was)."""
    if not OmegaConf.has_resolver("run_label"):
        OmegaConf.register_new_resolver(
            "run_label", lambda m, pr, n, p=None: run_label(m, str(pr).lower() == "true", int(n), p)
        )
    if not OmegaConf.has_resolver("heuristic_id"):
        OmegaConf.register_new_resolver("heuristic_id", lambda v, s=None: heuristic_id(v, s))
    if not OmegaConf.has_resolver("run_dir"):
        OmegaConf.register_new_resolver("run_dir", run_dir_for)
    if not OmegaConf.has_resolver("hydra_subdir"):
        OmegaConf.register_new_resolver("hydra_subdir", hydra_subdir)


_SUBDIRS: dict[str, str] = {}


def hydra_subdir(resume: str | None, output_dir: str | None = None) -> str:
    """``${hydra_subdir:${resume},${hydra.runtime.output_dir}}``: where Hydra keeps a job's
    record. ``.hydra`` for a run's start; ``.hydra/resume-<n>`` (the next free ``n``) for a
    ``resume=<run dir>``, and for any job in a directory that already holds a run's
    ``config.yaml`` (``resume=auto``, which a sweep passes, or a relaunch), so that no later job
    overwrites the start's ``.hydra/`` or an earlier resume's record. The answer is kept per
    directory: Hydra reads the value more than once in a job.

    Examples:
        >>> import tempfile
        >>> d = tempfile.mkdtemp()
        >>> hydra_subdir(None, d), hydra_subdir("auto", d)
        ('.hydra', '.hydra')
        >>> _ = (Path(d) / "config.yaml").write_text("seed: 0")
        >>> _SUBDIRS.clear(); hydra_subdir("auto", d), hydra_subdir("auto", d)
        ('.hydra/resume-1', '.hydra/resume-1')
    """
    resumed = resumed_run_path(resume) is not None
    if output_dir is None:
        return ".hydra/resume" if resumed else ".hydra"
    if not resumed and not (Path(output_dir) / "config.yaml").is_file():
        return ".hydra"
    if output_dir not in _SUBDIRS:
        taken = {p.name for p in (Path(output_dir) / ".hydra").glob("resume*")}
        _SUBDIRS[output_dir] = f".hydra/resume-{next(n for n in range(1, len(taken) + 2) if f'resume-{n}' not in taken)}"
    return _SUBDIRS[output_dir]


def run_dir_for(resume: str | None, default: str) -> str:
    """``${run_dir:${resume},<default>}``: the directory a run works in. ``resume=<run dir>``
    (or one of its checkpoints) names it; without ``resume`` or with ``resume=auto`` it is
    ``default``, the label path. So Hydra's log and ``.hydra/`` of a resumed run go to that run,
    not to the label path of the command line's defaults.

    Examples:
        >>> run_dir_for(None, "runs/FetchReach-v4/sherpa/superior/seed0")
        'runs/FetchReach-v4/sherpa/superior/seed0'
        >>> run_dir_for("/r/PandaPush-v3/sherpa/superior/seed1/checkpoints/ckpt_000000040000", "runs/x")
        '/r/PandaPush-v3/sherpa/superior/seed1'
    """
    path = resumed_run_path(resume)
    return str(default) if path is None else str(path)
