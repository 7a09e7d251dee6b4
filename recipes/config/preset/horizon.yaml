# @package _global_
# Lever 4, handover coverage (a departure from the paper): draw the relay's switch point from
# U(1, h-1) with h the heuristic's median steps to success, measured on relay.horizon_episodes
# episodes before training, instead of U(1, l-1). Heuristic-first episodes then hand over unless
# the heuristic succeeds before t_s (PandaStack-v3, h = 46: 76% of its successful episodes hand over,
# against 38% with U(1, 99)).
preset: horizon
relay:
  switch_horizon: auto
