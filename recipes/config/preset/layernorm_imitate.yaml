# @package _global_
# Lever 2 + 6b with a schedule (a departure from the paper, whose SHERPA has no behaviour
# cloning): the critics' LayerNorm of +preset=layernorm (= fast) and the unfiltered imitation
# term of +preset=imitate, its weight falling linearly from 1 to 0 over the first 25,000 env
# steps. Why: on PandaPush-v3 imitate was the fastest row early (65% at 10,000 steps, layernorm
# 45%) but plateaued at 80.0% by 50,000, where layernorm alone ended at 91.2 / 90.6%
# (docs/results/fast/): the pull helps early and holds the actor at the heuristic later.
preset: layernorm_imitate
network:
  critic_layer_norm: true
bc:
  weight: 1.0
  q_filter: false
  decay_frames: 25000
