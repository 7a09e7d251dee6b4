# @package _global_
# Lever 1, Monte-Carlo lower bound (a departure from the paper): the TD targets of D_H rows are
# bounded below by the return of their own heuristic segment, y = max(y, G_H)
# (torchrl_sherpa/returns.py), so successful heuristic trajectories carry value from the start.
preset: mcbound
value:
  mc_bound: heuristic
