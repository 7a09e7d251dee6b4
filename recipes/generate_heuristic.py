"""An LLM writes the task's heuristic: ``python recipes/generate_heuristic.py env.task=FetchPush-v4 llm.model=<name>``.

Each round asks the model (any OpenAI-compatible endpoint: ``llm.base_url=`` for a local server;
the key from ``OPENAI_API_KEY``) for a heuristic, runs it in a child process with a time and
memory limit (load, validate, ``episodes`` seeded episodes) and tells the model what went wrong,
until ``target_success`` or ``rounds``. Writes the best answer to ``<out>/<ClassName>.py``
(train with ``heuristic.source=<out>/<ClassName>.py:<ClassName>``) and every round to
``<out>/<task>_<variant>_generation.json``. ``--print-prompt`` prints the task card and the
prompt and exits (to use them by hand). See docs/llm_heuristics.md.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from torchrl_sherpa.heuristics.generation import GenerationError, LLMError, generate_heuristic

PRINT_PROMPT = "--print-prompt" in sys.argv
if PRINT_PROMPT:  # not a Hydra flag: taken out before Hydra parses the command line
    sys.argv.remove("--print-prompt")


@hydra.main(config_path="config", config_name="generate_heuristic", version_base="1.3")
def main(cfg: DictConfig) -> None:
    if PRINT_PROMPT:
        from torchrl_sherpa.heuristics.cards import build_prompt

        try:
            print(build_prompt(cfg.env.task, variant=cfg.variant))
        except ValueError as err:
            print(f"generate_heuristic: {err}", file=sys.stderr)
            sys.exit(2)
        return
    try:
        result = generate_heuristic(
            cfg.env.task, cfg.llm.model, base_url=cfg.llm.base_url, rounds=cfg.rounds, episodes=cfg.episodes,
            out=cfg.out, target_success=cfg.target_success, variant=cfg.variant, seed=cfg.seed,
            timeout=cfg.llm.timeout, trial_timeout=cfg.trial_timeout, memory_mb=cfg.memory_mb,
        )
    except GenerationError as err:
        print(f"generate_heuristic: {err}", file=sys.stderr)
        sys.exit(2)
    except LLMError as err:
        print(f"generate_heuristic: {err}", file=sys.stderr)
        sys.exit(3)
    for r in result["rounds"]:
        got = f"{100 * r['success']:.1f}%" if r["success"] is not None else r["result"].get("stage")
        print(f"round {r['round']}: {r['class_name'] or '-'}: {got}")
    if result["best"] is None:
        print(f"no working heuristic in {len(result['rounds'])} rounds; log: {result['log']}")
        sys.exit(1)
    print(f"best: {result['best']} ({100 * result['success']:.1f}%); log: {result['log']}")
    print(f"train with: python recipes/sherpa_sac.py env.task={cfg.env.task} "
          f"heuristic.source={result['best']}:{result['class_name']}")


if __name__ == "__main__":
    main()
