# @package _global_
# Levers 2a + 5 combined (a departure from the paper): RLPD's critic LayerNorm (+preset=layernorm,
# the best row at 50k env steps, docs/results/fast/) with one gradient step per two env steps
# (+preset=half_utd, which lost nothing per env step at 20k on PandaPush-v3 with 0.61x the CPU
# minutes, docs/results/cheap/).
preset: layernorm_half_utd
network:
  critic_layer_norm: true
optim:
  utd_ratio: 0.5
