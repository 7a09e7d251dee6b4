# @package _global_
# Lever 5, cheaper updates (a departure from the paper): batch 256 instead of 512 and the loss
# forward in bfloat16 (torch.autocast): fewer FLOPs per update, the same updates per env step.
preset: cheap
replay_buffer:
  batch_size: 256
optim:
  autocast: bf16
