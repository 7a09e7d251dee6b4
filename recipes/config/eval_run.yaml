run: null          # the run directory (config.yaml, checkpoints/)
checkpoint: null   # a checkpoints/ckpt_* directory; default: the latest
episodes: 500
num_envs: 10
seed: 0            # evaluation env seed: the same episodes as eval_heuristic.py with this seed and num_envs
heuristic: false   # also play the run's heuristic on the same episodes
heuristic_cache: null  # a directory: keep the heuristic's outcomes there and reuse them for the next run of the same task, heuristic, seed, episodes, num_envs and gamma
outcomes: false    # also: steps to success, discounted return, near misses, per-episode figures
gamma: null        # discount of the outcomes' returns; null: the run's optim.gamma
device: cpu        # cpu, cuda, cuda:<n> or auto (cuda when present)
out: null
hydra:
  run:
    dir: runs/.hydra/eval_run
  output_subdir: null
  job:
    chdir: false
