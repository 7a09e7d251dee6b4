# @package _global_
# The "learn faster" preset (a departure from the paper): RLPD's LayerNorm in the critics, the
# best row at 50,000 env steps on PandaPush-v3 (500 paired episodes, docs/results/fast/): 91.2%
# against the heuristic's 94.2% (McNemar p = 0.096, one seed; the second is in progress), where
# HER inside the split (+preset=her, this preset until 2026-12-18) ended at 83.0 / 81.4% and
# both together (+preset=her_layernorm) at 88.8%. At 20,000 steps the three are level
# (68.8 ± 5.9, 64.7 ± 1.3, 61.2 ± 2.8% against sherpa's 44.0 ± 7.6; docs/results/levers/).
preset: fast
network:
  critic_layer_norm: true
