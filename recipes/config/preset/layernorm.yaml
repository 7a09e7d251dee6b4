# @package _global_
# Lever 2a, RLPD's critic LayerNorm (a departure from the paper): a LayerNorm after each hidden
# layer of the critics, which bounds their extrapolation on out-of-distribution actions.
preset: layernorm
network:
  critic_layer_norm: true
