# @package _global_
# SAC + HER (her.ratio, her.strategy); Polyak targets (optim.tau).
method: sac_her
