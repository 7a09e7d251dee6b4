# @package _global_
# Lever 6, a running input normaliser (DDPG+HER's; a departure from the paper's reading here, which
# fits the normaliser on 10 episodes before training and freezes it): every collected batch is
# merged into the statistics. On PandaPush-v3 the frozen fit clips 8.9% of the heuristic's rows
# (the block's rotation, vertical and angular velocity), on FetchPush-v4 0.1% (benchmarks/norm_coverage.py).
preset: running_norm
network:
  obs_norm_running: true
