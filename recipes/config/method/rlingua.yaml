# @package _global_
# RLingua: step-wise injection decaying rlingua.prob_start -> prob_end over the first
# rlingua.decay_fraction of the frames; one HER buffer (her.*); TD3 (rlingua.base=sac for SAC)
# plus rlingua.imitation_weight * ||mu(s) - a_H||^2 on heuristic rows; Polyak targets.
method: rlingua
