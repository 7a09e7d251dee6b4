hydra:
  run:
    dir: ${run_dir:${resume},'runs/${env.task}/${run_label:${method},${phase_reward},${relay.num_segments},${preset}}/${heuristic_id:${heuristic.variant},${heuristic.source}}/seed${seed}'}
  sweep:
    dir: /work/bench_runs/s47/pstack_herpa_s1
    subdir: ${env.task}/${run_label:${method},${phase_reward},${relay.num_segments},${preset}}/${heuristic_id:${heuristic.variant},${heuristic.source}}/seed${seed}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: ${hydra.job.name}
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      $APP_CONFIG_GROUPS


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath:
  - file:///work/bench_runs/s47/pstack_herpa_s1/.method_labels
  callbacks: {}
  output_subdir: ${hydra_subdir:${resume}}
  overrides:
    hydra:
    - hydra.sweep.dir=/work/bench_runs/s47/pstack_herpa_s1
    - hydra.searchpath=[file:///work/bench_runs/s47/pstack_herpa_s1/.method_labels]
    - hydra.mode=MULTIRUN
    task:
    - env.task=PandaStack-v3
    - +method_label=herpa@half_utd
    - seed=1
    - resume=auto
    - collector.total_frames=200000
    - progress_bar=False
  job:
    name: sherpa_sac
    chdir: false
    override_dirname: +method_label=herpa@half_utd,collector.total_frames=200000,env.task=PandaStack-v3,progress_bar=False,resume=auto,seed=1
    id: '0'
    num: 0
    config_name: sherpa_sac
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys: []
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/bench_runs/s47/code
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/bench_runs/s47/code/recipes/config
      schema: file
      provider: main
    - path: /work/bench_runs/s47/pstack_herpa_s1/.method_labels
      schema: file
      provider: hydra.searchpath in command-line
    - path: ''
      schema: structured
      provider: schema
    output_dir: /work/bench_runs/s47/pstack_herpa_s1/PandaStack-v3/herpa@half_utd/superior/seed1
    choices:
      method_label: herpa@half_utd
      preset: half_utd
      method: herpa
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: basic
      hydra/output: default
  verbose: false
