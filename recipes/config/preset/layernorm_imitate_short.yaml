# @package _global_
# +preset=layernorm_imitate with a shorter pull (a departure from the paper, whose SHERPA has no
# behaviour cloning): LayerNorm critics and the unfiltered imitation term, its weight falling
# linearly from 1 to 0 over the first 10,000 env steps instead of 25,000. Why: with 25,000 the
# run kept imitate's early lead (75% in-run at 15,000) but ended at 82.6% against layernorm's
# ~91% at 50,000 on PandaPush-v3 (docs/results/layernorm_imitate/), so the pull seemed to hold
# the actor at the heuristic for too long.
preset: layernorm_imitate_short
network:
  critic_layer_norm: true
bc:
  weight: 1.0
  q_filter: false
  decay_frames: 10000
