# A run of recipes/sherpa_sac.py. Every field, its type, default and reason is in the typed
# schema torchrl_sherpa/training/config.py (SherpaConfig); `python recipes/sherpa_sac.py --cfg job`
# prints the composed config. Hydra refuses a wrong type or an unknown key, naming the field.
# method=<name> picks recipes/config/method/<name>.yaml (one per entry of the method registry,
# torchrl_sherpa/training/methods.py).
defaults:
  - sherpa_sac_schema
  - method: sherpa
  - _self_

hydra:
  run:
    # resume=<run dir> works in that run (its log and .hydra/ too); otherwise the label path
    dir: ${run_dir:${resume},'runs/${env.task}/${run_label:${method},${phase_reward},${relay.num_segments},${preset}}/${heuristic_id:${heuristic.variant},${heuristic.source}}/seed${seed}'}
  # .hydra at a run's start; .hydra/resume-<n> for a resume or a relaunch in a run's directory
  output_subdir: ${hydra_subdir:${resume},${hydra.runtime.output_dir}}
  sweep:
    dir: runs
    subdir: ${env.task}/${run_label:${method},${phase_reward},${relay.num_segments},${preset}}/${heuristic_id:${heuristic.variant},${heuristic.source}}/seed${seed}
  job:
    chdir: false
