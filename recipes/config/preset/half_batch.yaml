# @package _global_
# Lever 5, cheaper updates (a departure from the paper): batch 256 instead of 512 (128 rows from
# D_H, 128 from D_RL), nothing else: about half the FLOPs of an update, the same updates per env
# step. `cheap` adds bf16 autocast to this, which is slower than float32 on CPUs without bf16
# matrix units (docs/levers.md).
preset: half_batch
replay_buffer:
  batch_size: 256
