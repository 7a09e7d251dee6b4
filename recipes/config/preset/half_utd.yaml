# @package _global_
# Lever 5, cheaper updates (a departure from the paper): one gradient step per two env steps
# (optim.utd_ratio 0.5) instead of one per env step: half the updates for the same frames.
preset: half_utd
optim:
  utd_ratio: 0.5
