method: sherpa
preset: half_utd
seed: 1
device: cpu
progress_bar: false
resume: auto
force: false
phase_reward: false
env:
  task: FetchStack-v0
  num_envs: 1
  parallel: false
  continue_on_success: false
heuristic:
  variant: superior
  source: null
  compile: false
relay:
  num_segments: 10
  switch_horizon: null
  horizon_episodes: 10
value:
  mc_bound: 'off'
  reward_floor: -1.0
  n_step: 1
  n_step_rows: all
  target_clip: false
  reward_ceiling: 0.0
bc:
  weight: 0.0
  q_filter: true
  decay_frames: 0
herpa:
  prob: 0.5
rlingua:
  base: td3
  prob_start: 1.0
  prob_end: 0.0
  decay_fraction: 0.5
  imitation_weight: 1.0
her:
  ratio: 0.8
  strategy: future
  split_relabel: 'off'
td3:
  exploration_noise: 0.1
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 2
collector:
  total_frames: 200000
  frames_per_batch: 10
  learning_starts: 1000
  asynchronous: false
replay_buffer:
  size: 1000000
  batch_size: 512
  store: loss
  device: cpu
optim:
  lr: 0.001
  alpha_lr: 0.001
  alpha_init: 1.0
  gamma: 0.95
  utd_ratio: 0.5
  target_update: auto
  hard_update_interval: 128
  tau: 0.05
  on_nonfinite: raise
  max_skipped: 0.5
  skip_window: 100
  fused: auto
  autocast: 'off'
compile:
  fused: auto
  update: false
  mode: null
  cudagraphs: false
  warmup: 3
  check_every: 1
network:
  hidden:
  - 256
  - 256
  - 256
  activation: relu
  obs_norm: true
  obs_norm_episodes: 10
  obs_norm_running: false
  critic_layer_norm: false
  num_critics: 2
  critic_subset: 2
eval:
  every_frames: 2500
  episodes: 20
  num_envs: 5
  heuristic_baseline: true
  video_every: 0
  stop_at_success: null
checkpoint:
  every_frames: 10000
  keep: 2
logger:
  backend: csv
  project: torchrl_sherpa
  exp_name: null
  group: null
  tags: []
  job_type: train
  log_interval: 1000
  init_timeout: 20.0
demos:
  path: null
  episodes: 500
  max_tries: null
  random_episodes: 500
il:
  hidden:
  - 256
  - 256
  lr: null
  actor_lr: null
  gp_lambda: 10.0
  gp_target: 1.0
  airl_logp_clip: null
  chi2_alpha: 0.5
  iq_temperature: 0.01
  valuedice_alpha: 0.1
  demodice_alpha: 0.05
