# @package _global_
# Levers 3 + 2a combined (a departure from the paper): hindsight relabelling of the actor's rows
# inside the D_H/D_RL split (+preset=her) and RLPD's critic LayerNorm (+preset=layernorm), the two
# best single levers of the PandaPush-v3 screen (docs/results/levers/).
preset: her_layernorm
her:
  split_relabel: actor
network:
  critic_layer_norm: true
