# @package _global_
# The "learn faster" preset (a departure from the paper): RLPD's LayerNorm in the critics, the
# best row at 50,000 env steps on PandaPush-v3 (500 episodes, docs/results/fast/): 91.2 / 90.6% on
# 2 seeds against the heuristic's 94.2% (not paired: two-sided Fisher p = 0.088 / 0.042; see that
# README's correction; on paired episodes seed 0 of the inferior variant is at 77.0% against
# 85.8% at 50,000 and 90.8% at 100,000, docs/results/surpass_long/), where HER inside
# the split (+preset=her, this preset until 2026-12-18) ended at 83.0 / 81.4%, both together
# (+preset=her_layernorm) at 88.8% and unfiltered imitation (+preset=imitate) at 80.0%. At
# 20,000 steps they are level (docs/results/levers/). On FetchPush-v4 at 40,000: 67.0% (one seed).
preset: fast
network:
  critic_layer_norm: true
