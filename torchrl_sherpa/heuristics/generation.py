"""From a task description to a working heuristic: an LLM generation loop with feedback.

Each round asks an OpenAI-compatible chat endpoint (hosted, or a local vLLM / Ollama /
llama.cpp server through ``base_url``) for a heuristic, extracts the code, runs it in a child
process with a time and memory limit (:func:`~torchrl_sherpa.heuristics.trial.run_trial`:
load, validate, play seeded episodes), and answers the model with what went wrong — the
traceback, the validation error, or the success rate with a short failure summary — until the
success reaches ``target_success`` or ``rounds`` are spent. The best answer is written as it was
written (its class name kept) to ``<out>/<ClassName>.py``, loadable with
``heuristic.source=<out>/<ClassName>.py:<ClassName>``, and every round goes to a JSON log.
Generated code never runs in this process.

Examples:
    >>> extract_code("Here:\\n```python\\nclass A(Heuristic):\\n    pass\\n```")
    'class A(Heuristic):\\n    pass\\n'
    >>> heuristic_class("import torch\\nclass Mine(Heuristic):\\n    pass\\n")
    'Mine'
"""

from __future__ import annotations

import ast
import json
import logging
import os
import re
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from torchrl_sherpa.heuristics.cards import CARDS, build_prompt
from torchrl_sherpa.heuristics.trial import run_trial

__all__ = ["GenerationError", "LLMError", "extract_code", "feedback", "generate_heuristic", "heuristic_class"]

log = logging.getLogger(__name__)

_BLOCK = re.compile(r"```(?:python|py)?[ \t]*\n(.*?)```", re.S)


class GenerationError(ValueError):
    """A generation request that cannot run as asked (the message names the fix)."""


class LLMError(RuntimeError):
    """The model's endpoint failed (timeout, HTTP error, unreachable); no file is left as best."""


def extract_code(answer: str) -> str | None:
    """The first fenced code block of ``answer`` that defines a class (else the first block)."""
    blocks = _BLOCK.findall(answer or "")
    with_class = [b for b in blocks if re.search(r"^\s*class\s+\w+", b, re.M)]
    return (with_class or blocks or [None])[0]


def heuristic_class(code: str) -> str | None:
    """The name of the first class in ``code`` that subclasses ``Heuristic``/``RuleHeuristic``.

    Raises:
        SyntaxError: ``code`` does not parse (the message gives the line).
    """
    for node in ast.parse(code).body:
        if isinstance(node, ast.ClassDef):
            bases = {getattr(b, "id", getattr(b, "attr", None)) for b in node.bases}
            if bases & {"Heuristic", "RuleHeuristic"}:
                return node.name
    return None


def feedback(result: dict, target: float, reference: float | None = None) -> str:
    """What to tell the model about one trial (``reference``: the success the inferior variant must stay below)."""
    stage = result.get("stage")
    if stage == "ok":
        pct = 100 * result["success"]
        o = result["outcomes"]
        parts = [f"It ran: {pct:.1f}% success over {result['episodes']} episodes."]
        if result.get("nonfinite_action_steps"):
            parts.append(f"It returned NaN/inf actions on {result['nonfinite_action_steps']} steps.")
        if o["failures"]:
            parts.append(
                f"Of the {o['failures']} failures, {o['near_misses']} came within {o['near']} m of the goal; the "
                f"median closest goal distance was {o['failure_median_goal_distance_min']:.3f} m and the median "
                f"final one {o['failure_median_goal_distance_end']:.3f} m.")
        stalls = result.get("failed_episodes_last_phase")
        if stalls:
            parts.append("Failed episodes ended in the condition phase: "
                         + ", ".join(f"{k} ({v})" for k, v in stalls.items()) + ".")
        if reference is not None:
            parts.append(f"It must be clearly worse than the reference heuristic ({100 * reference:.1f}%): "
                         "simplify it further." if result["success"] >= reference else "")
        else:
            parts.append(f"Improve it to reach {100 * target:.0f}%." if result["success"] < target else "")
        return " ".join(p for p in parts if p) + " Answer with the whole corrected class in one ```python block."
    what = {"no_code": "Your answer had no ```python code block.",
            "no_class": "Your code defines no class that subclasses Heuristic.",
            "syntax": "Your code does not parse."}.get(stage, f"The heuristic failed at the {stage} stage.")
    msg = f"{what} {result.get('error', '')}: {result.get('message', '')}".strip()
    if result.get("traceback"):
        msg += f"\nTraceback (last lines):\n{result['traceback'][-1200:]}"
    return msg + "\nFix it and answer with the whole class in one ```python block."


@dataclass
class Round:
    """One round of the loop, as the log keeps it."""

    round: int
    prompt: str
    answer: str | None = None
    class_name: str | None = None
    result: dict = field(default_factory=dict)
    success: float | None = None
    ci95: list | None = None
    feedback: str | None = None
    seconds: float = 0.0


def _client(base_url: str | None, api_key: str | None, timeout: float):
    try:
        from openai import OpenAI
    except ImportError:
        raise GenerationError("generate_heuristic needs the openai client: pip install openai "
                              "(or pip install -e '.[llm]').") from None
    key = api_key or os.environ.get("OPENAI_API_KEY")
    if not key and not base_url:
        raise GenerationError("No API key and no llm.base_url: set OPENAI_API_KEY for a hosted model, or give "
                              "llm.base_url=http://host:port/v1 for a local OpenAI-compatible server.")
    # a local server usually takes any key; the key is never written to the config or the logs
    return OpenAI(base_url=base_url, api_key=key or "not-needed", timeout=timeout, max_retries=0)


def _ask(client, model: str, messages: list[dict]) -> str:
    import openai

    try:
        reply = client.chat.completions.create(model=model, messages=messages)
    except openai.APITimeoutError as err:
        raise LLMError(f"The model endpoint did not answer in time ({err}); raise llm.timeout or check the server.") from None
    except openai.APIStatusError as err:
        raise LLMError(f"The model endpoint answered HTTP {err.status_code}: {str(err)[:300]}") from None
    except openai.APIError as err:
        raise LLMError(f"The model endpoint failed: {type(err).__name__}: {str(err)[:300]}") from None
    return reply.choices[0].message.content or ""


def _writable(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise GenerationError(f"out={out} is not writable ({err.strerror or err}).") from None


def _atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def generate_heuristic(
    task: str,
    model: str,
    *,
    base_url: str | None = None,
    api_key: str | None = None,
    rounds: int = 5,
    episodes: int = 100,
    out: str | os.PathLike = "heuristics",
    target_success: float = 0.9,
    variant: str = "superior",
    seed: int = 0,
    timeout: float = 120.0,
    trial_timeout: float = 300.0,
    memory_mb: int = 8192,
    client: Any = None,
) -> dict:
    """Runs the loop of the module doc; returns ``{"best": path or None, "success", "log": path, "rounds": [...]}``.

    ``variant="inferior"`` asks for a deliberately simplified version of the task's built-in
    heuristic and keeps only answers that do worse than it on the same episodes.

    Raises:
        GenerationError: unknown task, ``rounds < 1``, no key and no base URL, unwritable ``out``.
        LLMError: the endpoint timed out or failed (the log so far is written; no best file).
    """
    if task not in CARDS:
        raise GenerationError(f"Unknown task {task!r}. Tasks with a card: {', '.join(sorted(CARDS))}.")
    if int(rounds) < 1:
        raise GenerationError(f"rounds={rounds}: give at least 1 round.")
    if variant not in ("superior", "inferior"):
        raise GenerationError(f"variant={variant!r}: use superior or inferior.")
    out = Path(out)
    _writable(out)
    client = client if client is not None else _client(base_url, api_key, timeout)
    reference = None
    ref_code = None
    if variant == "inferior":
        import inspect

        from torchrl_sherpa.heuristics.registry import make_heuristic

        ref_code = inspect.getsource(type(make_heuristic(task)))
        ref = run_trial("builtin:superior", task, episodes, seed, trial_timeout, memory_mb)
        reference = ref["success"]
    prompt = build_prompt(task, variant=variant, reference=ref_code)
    messages = [{"role": "user", "content": prompt}]
    log_path = out / f"{task}_{variant}_generation.json"
    history: list[Round] = []
    best: tuple[float, str, str] | None = None  # (success, class name, code)

    def write_log(status: str) -> None:
        _atomic(log_path, json.dumps({"task": task, "model": model, "base_url": base_url, "variant": variant,
                                      "target_success": target_success, "episodes": episodes, "seed": seed,
                                      "reference_success": reference, "status": status,
                                      "rounds": [asdict(r) for r in history]}, indent=2))

    for i in range(int(rounds)):
        t0 = time.perf_counter()
        rnd = Round(round=i, prompt=messages[-1]["content"])
        history.append(rnd)
        try:
            rnd.answer = _ask(client, model, messages)
        except LLMError:
            write_log("endpoint failed")
            raise
        code = extract_code(rnd.answer)
        try:
            rnd.class_name = heuristic_class(code) if code else None
            if code is None:
                rnd.result = {"stage": "no_code"}
            elif rnd.class_name is None:
                rnd.result = {"stage": "no_class"}
        except SyntaxError as err:
            rnd.result = {"stage": "syntax", "error": "SyntaxError", "message": f"{err.msg} (line {err.lineno})"}
        if not rnd.result:
            cand = out / f".round{i}_{rnd.class_name}.py"
            cand.write_text(code)
            try:
                rnd.result = run_trial(f"{cand}:{rnd.class_name}", task, episodes, seed, trial_timeout, memory_mb)
            finally:
                cand.unlink(missing_ok=True)
        ok = rnd.result.get("stage") == "ok"
        if ok:
            rnd.success, rnd.ci95 = rnd.result["success"], rnd.result["ci95"]
            good = reference is None or rnd.success < reference
            if good and (best is None or rnd.success > best[0]):
                if best is not None and best[1] != rnd.class_name:
                    (out / f"{best[1]}.py").unlink(missing_ok=True)  # one best file, the current one
                best = (rnd.success, rnd.class_name, code)
                _atomic(out / f"{rnd.class_name}.py", code)
        rnd.feedback = feedback(rnd.result, target_success, reference)
        rnd.seconds = time.perf_counter() - t0
        log.info("round %d: %s%s", i, rnd.result.get("stage"), f", success {rnd.success:.3f}" if ok else "")
        done = ok and best is not None and best[1] == rnd.class_name and (
            reference is not None or rnd.success >= target_success)
        write_log("done" if done else "running")
        if done:
            break
        messages += [{"role": "assistant", "content": rnd.answer}, {"role": "user", "content": rnd.feedback}]
    write_log("done" if best is not None else "no working heuristic")
    return {"best": None if best is None else str(out / f"{best[1]}.py"), "class_name": None if best is None else best[1],
            "success": None if best is None else best[0], "log": str(log_path), "rounds": [asdict(r) for r in history]}
