# @package _global_
# TD3 + HER (td3.*, her.*); Polyak targets (optim.tau).
method: td3_her
