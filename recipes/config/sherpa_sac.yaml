# SHERPA on SAC (paper §III-B). Every choice the paper leaves open is a field here; see
# docs/choices in README.md for why each default is what it is.
# sherpa | herpa (step-wise injection) | rlingua (decaying injection + imitation, HER)
# | sac_her | td3_her | heuristic (no learning); see torchrl_sherpa/training/methods.py
method: sherpa
seed: 0
device: cpu
progress_bar: true
resume: null   # auto (latest checkpoint of this run directory, if any) | <run dir>
force: false   # rerun even if the run directory already holds summary.json

env:
  task: FetchPush-v4
  num_envs: 1
  parallel: false
  # true: training episodes of tasks that end on success (panda-gym) go on to the step limit,
  # so the reward pays for keeping the object at the goal (as Fetch does); evaluation is unchanged
  continue_on_success: false

heuristic:
  variant: superior        # superior | inferior (paper §IV-C-3)
  source: null             # or path/to/file.py:ClassName, module:ClassName (user code, checked first)
  compile: false           # fuse the heuristic's tensor ops with torch.compile (large batches)

# SHERPA+PR: add the heuristic's phase rewards (eq. 9-11) to the training reward
phase_reward: false

relay:
  num_segments: 2

herpa:
  prob: 0.5   # per-step probability that the heuristic acts (method=herpa)

# RLingua (Chen et al., RA-L 2024): the heuristic acts with a probability that decays linearly
# from prob_start to prob_end over the first decay_fraction of collector.total_frames; the
# actor loss gains imitation_weight * mean ||mu(s) - a_H||^2 over heuristic, non-relabelled rows
rlingua:
  base: td3              # td3 (RLingua's own) | sac
  prob_start: 1.0
  prob_end: 0.0
  decay_fraction: 0.5
  imitation_weight: 1.0

# Hindsight Experience Replay (rlingua, sac_her, td3_her): ratio 0.8 = k=4 future goals
her:
  ratio: 0.8
  strategy: future       # future | final | episode | random

td3:
  exploration_noise: 0.1   # std of the Gaussian action noise while collecting
  policy_noise: 0.2        # target policy smoothing
  noise_clip: 0.5
  policy_delay: 2          # actor (and imitation) updates every 2nd gradient step

collector:
  total_frames: 50_000
  frames_per_batch: 10
  # stored transitions before the first update (the policy acts from the start, so every
  # frame carries its true relay_source; see SourceSplitReplayBuffer)
  learning_starts: 1_000

replay_buffer:
  size: 1_000_000
  batch_size: 512
  store: loss   # loss: keep only what the loss reads (+ relay_source) | all: every collected entry (D_H / D_RL only)

optim:
  lr: 1.0e-3
  alpha_lr: 1.0e-3
  alpha_init: 1.0
  gamma: 0.95
  utd_ratio: 1.0
  # auto: hard for sherpa/herpa (paper §V: "critical"), soft for rlingua/sac_her/td3_her
  target_update: auto      # auto | hard | soft
  hard_update_interval: 128  # gradient steps
  tau: 0.05                # soft updates only (the HER-known-good 0.05)
  on_nonfinite: raise      # raise | skip
  fused: auto              # auto | true | false: PyTorch's fused Adam kernel (auto: where the device has it)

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
  # stop (complete, summary.json written) at the first evaluation with success >= this rate in
  # [0, 1]; null = run all collector.total_frames. The summary's AUC then covers the frames run.
  stop_at_success: null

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
