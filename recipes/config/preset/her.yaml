# @package _global_
# Lever 3, hindsight relabelling inside SHERPA (a departure from the paper): every finished
# episode's actor rows are stored with 4 future-goal copies beside them (HER's ratio 0.8), in
# D_RL; D_H and the B/2 + B/2 split are unchanged.
preset: her
her:
  split_relabel: actor
