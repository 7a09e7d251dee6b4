# @package _global_
# HERPA: the heuristic acts with probability herpa.prob at every step; D_H / D_RL split; SAC.
method: herpa
