# @package _global_
# The "learn faster" preset (a departure from the paper): the levers that won the screening of
# docs/results/levers.md, combined. Provisional until the confirmation runs.
preset: fast
relay:
  switch_horizon: auto
value:
  mc_bound: heuristic
