# @package _global_
# Levers 4 + 5 combined (a departure from the paper): +preset=horizon's switch point from
# U(1, h-1), h the heuristic's median steps to success, with +preset=half_utd's one gradient step
# per two env steps, so that it pairs with the long-horizon sherpa@half_utd runs
# (docs/results/long_horizon/). On PandaStack-v3, whose episodes end at success, 62% of the
# heuristic-first episodes that succeed never hand over to the actor with U(1, 99) (its median
# is 41 steps; with the measured h = 46, 24%); this asks whether handing over in most of them lets
# SHERPA learn the stack.
preset: horizon_half_utd
relay:
  switch_horizon: auto
optim:
  utd_ratio: 0.5
