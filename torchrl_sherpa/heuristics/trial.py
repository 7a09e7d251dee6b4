"""One trial of a candidate heuristic, meant to run in a child process with limits.

``python -m torchrl_sherpa.heuristics.trial --source file.py:Class --task T --episodes N --seed S
--out result.json`` loads the candidate, validates it on a probe env
(:func:`~torchrl_sherpa.heuristics.validate_heuristic`), plays ``N`` seeded episodes through the
one evaluation path and writes what happened as JSON: ``stage`` (``load``, ``validate``,
``evaluate`` or ``ok``), the error and traceback of a failing stage, else the success rate with
its interval, how the failures went (closest goal distance, near misses) and in which condition
phase the failed episodes ended. ``--source builtin:<variant>`` measures the task's own
heuristic. :func:`run_trial` starts it with a time and an address-space limit.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import traceback
from collections import Counter
from pathlib import Path

__all__ = ["run_trial", "trial"]


def trial(source: str, task: str, episodes: int, seed: int = 0) -> dict:
    """Loads, validates and plays ``source`` in this process (see the module doc)."""
    from torchrl.envs.utils import ExplorationType

    from torchrl_sherpa.envs import make_env, task_spec
    from torchrl_sherpa.evaluation import evaluate
    from torchrl_sherpa.heuristics.loading import load_heuristic, validate_heuristic
    from torchrl_sherpa.heuristics.registry import make_heuristic

    def failed(stage: str, err: BaseException) -> dict:
        tb = traceback.format_exception(type(err), err, err.__traceback__)
        return {"stage": stage, "error": type(err).__name__, "message": str(err), "traceback": "".join(tb[-6:])}

    try:
        if source.startswith("builtin:"):
            heuristic = make_heuristic(task, source.split(":", 1)[1])
        else:
            heuristic = load_heuristic(source)
    except BaseException as err:  # noqa: BLE001 - anything the candidate does is reported
        return failed("load", err)
    if not source.startswith("builtin:"):
        try:
            probe = make_env(task, seed=seed)
            try:
                validate_heuristic(heuristic, probe)
            finally:
                probe.close()
        except BaseException as err:  # noqa: BLE001
            return failed("validate", err)
    try:
        n_envs = max(1, min(10, episodes))
        env = make_env(task, num_envs=n_envs, seed=seed)
        try:
            played = evaluate(env, heuristic, episodes, task_spec(task).max_episode_steps, ExplorationType.RANDOM)
        finally:
            env.close()
    except BaseException as err:  # noqa: BLE001
        return failed("evaluate", err)
    out = {"stage": "ok", **played.to_dict(outcomes=True)}
    per = out["outcomes"].pop("per_episode")
    names = tuple(getattr(heuristic, "condition_names", ()))
    if "last_phase" in per:
        stalls = Counter(p for p, ok in zip(per["last_phase"], per["success"]) if not ok)
        out["failed_episodes_last_phase"] = {
            (names[p] if 0 <= p < len(names) else "none holds"): n for p, n in sorted(stalls.items())}
    return out


def run_trial(source: str, task: str, episodes: int, seed: int = 0, timeout: float = 300.0,
              memory_mb: int = 8192) -> dict:
    """:func:`trial` in a child process limited to ``timeout`` seconds of wall time and
    ``memory_mb`` MiB of address space (``RLIMIT_AS``), whose environment holds no variable
    named like a credential (``*KEY*``, ``*TOKEN*``, ``*SECRET*``, ``*PASSWORD*``); a child killed
    at the limit, or dead otherwise, gives ``stage`` ``"timeout"`` or ``"crash"`` with what it
    printed last.

    What the limits protect against, and what not: ``docs/llm_heuristics.md``.
    """
    with tempfile.TemporaryDirectory() as tmp:
        result = Path(tmp) / "result.json"
        cmd = [sys.executable, "-m", "torchrl_sherpa.heuristics.trial", "--source", source, "--task", task,
               "--episodes", str(int(episodes)), "--seed", str(int(seed)), "--out", str(result)]

        def limits() -> None:  # in the child, before it runs anything
            import resource

            cap = int(memory_mb) * 2**20
            resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

        # the candidate gets no credentials from this process's environment (the model's key among them)
        env = {k: v for k, v in os.environ.items() if not re.search(r"KEY|TOKEN|SECRET|PASSWORD", k)}
        env.update(OMP_NUM_THREADS="1", WANDB_MODE="disabled")
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, preexec_fn=limits,
                                  env=env, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired as err:
            tail = (err.stderr or b"")[-1500:]
            return {"stage": "timeout", "error": "TimeoutExpired",
                    "message": f"the trial did not finish within {timeout:g} s (an endless loop, or far too slow)",
                    "traceback": tail.decode(errors="replace") if isinstance(tail, bytes) else tail}
        if result.is_file():
            return json.loads(result.read_text())
        return {"stage": "crash", "error": f"exit status {proc.returncode}",
                "message": "the trial process died (out of memory, a crash in native code, or sys.exit)",
                "traceback": proc.stderr[-1500:]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--source", required=True)
    p.add_argument("--task", required=True)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    Path(a.out).write_text(json.dumps(trial(a.source, a.task, a.episodes, a.seed), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
