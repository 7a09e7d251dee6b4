# @package _global_
# Lever 1a, n-step returns (a departure from the paper): 3-step TD targets for every row, cut
# where its segment (the relay's switch) or its episode ends, so value moves three steps per
# update along both the heuristic's and the actor's segments.
preset: nstep
value:
  n_step: 3
