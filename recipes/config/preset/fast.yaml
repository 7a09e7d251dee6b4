# @package _global_
# The "learn faster" preset (a departure from the paper): hindsight relabelling of the actor's
# rows inside the D_H/D_RL split, the one lever of the screen that separated from method=sherpa
# (PandaPush-v3, 20k env steps, 500 paired episodes: 63.8 / 65.6% on seeds 0 / 1 against
# sherpa's 49.4 / 38.6%; docs/results/levers/). For now the same as +preset=her: no second lever has
# won to combine with it (horizon, mcbound and nstep were level with sherpa; layernorm, redq
# and cheap are unscreened). Until 2026-12-18 it was horizon + mcbound (47.4%).
preset: fast
her:
  split_relabel: actor
