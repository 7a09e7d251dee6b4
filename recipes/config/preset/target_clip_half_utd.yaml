# @package _global_
# TD targets clamped to the range every return lies in, [reward_floor, reward_ceiling] / (1 - gamma)
# ([-20, 0] at gamma 0.95 with Fetch's and Panda's -1/0 rewards; the ceiling +1 with phase rewards),
# with one update per two env steps, to pair with the long-horizon runs (a departure from the paper:
# a guard against a critic that leaves those values, as sherpa-seg5@half_utd seed 1 did on FetchStack).
preset: target_clip_half_utd
value:
  target_clip: true
optim:
  utd_ratio: 0.5
