# @package _global_
# The "learn faster" preset (a departure from the paper), provisional: handover horizon +
# Monte-Carlo bound, the first two levers screened. Measured at 20k env steps on PandaPush-v3
# (one seed) it is not ahead of method=sherpa (47.4% vs 49.4% on 500 episodes,
# docs/results/levers/): no lever has won yet, so this is a candidate, not a result.
preset: fast
relay:
  switch_horizon: auto
value:
  mc_bound: heuristic
