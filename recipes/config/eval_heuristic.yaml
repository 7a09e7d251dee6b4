env:
  task: FetchPush-v4
heuristic:
  variant: superior
  source: null
episodes: 500
num_envs: 10
seed: 0
out: null
hydra:
  run:
    dir: runs/heuristics/.hydra/${env.task}_${heuristic.variant}
  output_subdir: null
  job:
    chdir: false
