# recipes/collect_demos.py: heuristic demonstrations for the IL methods (method=bc|gail|...).
env:
  task: FetchPush-v4
heuristic:
  variant: superior
  source: null
episodes: 500  # successful episodes to keep (paper §IV-B-3: 500)
max_tries: null  # episodes played at most (null: 10 x episodes)
random_episodes: 500  # random-action episodes for the suboptimal part (DemoDICE)
num_envs: 10
seed: 0
out: null  # the directory to write (required; refused if it already holds demonstrations)
hydra:
  run:
    dir: runs/demos/.hydra/${env.task}_${heuristic.variant}
  output_subdir: null
  job:
    chdir: false
