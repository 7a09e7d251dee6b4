# @package _global_
# DemoDICE (Table I, IL), offline: demonstrations plus a union dataset of the failed heuristic and
# demos.random_episodes random-action episodes; discriminator, nu(s), weighted BC (il.demodice_alpha).
method: demodice
