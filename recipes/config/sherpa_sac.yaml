# SHERPA on SAC (paper §III-B). Every choice the paper leaves open is a field here; see
# docs/choices in README.md for why each default is what it is.
method: sherpa   # sherpa | herpa (step-wise injection) | heuristic (no learning)
seed: 0
device: cpu
progress_bar: true
resume: null   # auto (latest checkpoint of this run directory, if any) | <run dir>
force: false   # rerun even if the run directory already holds summary.json

env:
  task: FetchPush-v4
  num_envs: 1
  parallel: false

heuristic:
  variant: superior        # superior | inferior (paper §IV-C-3)
  source: null             # or path/to/file.py:ClassName, module:ClassName (user code, checked first)

# SHERPA+PR: add the heuristic's phase rewards (eq. 9-11) to the training reward
phase_reward: false

relay:
  num_segments: 2

herpa:
  prob: 0.5   # per-step probability that the heuristic acts (method=herpa)

collector:
  total_frames: 50_000
  frames_per_batch: 10
  # stored transitions before the first update (the policy acts from the start, so every
  # frame carries its true relay_source; see SourceSplitReplayBuffer)
  learning_starts: 1_000

replay_buffer:
  size: 1_000_000
  batch_size: 512

optim:
  lr: 1.0e-3
  alpha_lr: 1.0e-3
  alpha_init: 1.0
  gamma: 0.95
  utd_ratio: 1.0
  target_update: hard      # hard | soft
  hard_update_interval: 128  # gradient steps (paper §V: "critical")
  tau: 0.005               # soft updates only
  on_nonfinite: raise      # raise | skip

network:
  hidden: [256, 256, 256]
  activation: relu
  obs_norm: true
  obs_norm_episodes: 10   # episodes (heuristic + random actions) that fit the frozen input normaliser

eval:
  every_frames: 2_500
  episodes: 20
  num_envs: 5
  heuristic_baseline: true   # also evaluate the heuristic alone once, for the summary
  video_every: 0             # an eval episode as GIF in videos/ (and to W&B) every N evaluations; 0 = off

checkpoint:
  every_frames: 10_000
  keep: 2

logger:
  backend: csv            # csv | wandb | tensorboard | none
  project: torchrl_sherpa
  exp_name: null
  log_interval: 1_000     # frames between two scalar logs of the losses

hydra:
  run:
    dir: runs/${env.task}/${run_label:${method},${phase_reward},${relay.num_segments}}/${heuristic.variant}/seed${seed}
  sweep:
    dir: runs
    subdir: ${env.task}/${run_label:${method},${phase_reward},${relay.num_segments}}/${heuristic.variant}/seed${seed}
  job:
    chdir: false
