# @package _global_
# Lever 2b, RLPD's critic ensemble (a departure from the paper): LayerNorm critics, five of them
# (RLPD uses ten; five keeps an update ~2x SAC's here), TorchRL's REDQLoss: the target takes the
# min over a random pair, the actor the ensemble's mean.
preset: redq
network:
  critic_layer_norm: true
  num_critics: 5
  critic_subset: 2
