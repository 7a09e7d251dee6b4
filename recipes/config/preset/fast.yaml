# @package _global_
# The "learn faster" preset (a departure from the paper): RLPD's LayerNorm in the critics, the
# best row at 50,000 env steps on PandaPush-v3 (500 paired episodes, docs/results/fast/): 91.2 /
# 90.6% on 2 seeds against the heuristic's 94.2% (McNemar p = 0.096 / 0.044), where HER inside
# the split (+preset=her, this preset until 2026-12-18) ended at 83.0 / 81.4%, both together
# (+preset=her_layernorm) at 88.8% and unfiltered imitation (+preset=imitate) at 80.0%. At
# 20,000 steps they are level (docs/results/levers/). On FetchPush-v4 at 40,000: 67.0% (one seed).
preset: fast
network:
  critic_layer_norm: true
