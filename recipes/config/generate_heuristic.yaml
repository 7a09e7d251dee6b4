# python recipes/generate_heuristic.py env.task=FetchPush-v4 llm.model=<name> [llm.base_url=http://host:port/v1]
# The API key comes from OPENAI_API_KEY (never from this file, never written to the logs).
env:
  task: FetchPush-v4
llm:
  model: ???           # the model name the endpoint serves
  base_url: null       # an OpenAI-compatible endpoint (local vLLM / Ollama / llama.cpp server); null: OpenAI's
  timeout: 120         # seconds to wait for one answer
variant: superior      # superior | inferior (a deliberately simplified version, checked to do worse)
rounds: 5
episodes: 100          # seeded episodes per candidate
seed: 0
target_success: 0.9    # stop at the first candidate this good
trial_timeout: 300     # seconds one candidate may take to load, validate and play (child process)
memory_mb: 8192        # address-space limit of that child process
out: heuristics
defaults:
  - override hydra/job_logging: stdout   # no log file: the round log is <out>/<task>_<variant>_generation.json
  - _self_
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
