# @package _global_
# An ablation of the paper's own choice, not a lever (a departure from the paper): SHERPA with the
# HER baselines' target update, a soft (Polyak) step of optim.tau = 0.05 after every gradient step,
# instead of the hard copy every 128 gradient steps that §V calls "critical to performance". With
# one gradient step per two env steps (+preset=half_utd) so that it pairs with the long-horizon
# runs of sherpa@half_utd (docs/results/long_horizon/): label sherpa@soft_target_half_utd.
preset: soft_target_half_utd
optim:
  target_update: soft
  utd_ratio: 0.5
