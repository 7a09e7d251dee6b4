"""SHERPA on SAC: ``python recipes/sherpa_sac.py env.task=FetchPush-v4 seed=0``.

Hydra reads ``recipes/config/sherpa_sac.yaml``; any field can be overridden on the command
line (``collector.total_frames=20000 logger.backend=wandb relay.num_segments=3``). The run
directory (``runs/<task>/<label>/<heuristic>/seed<seed>``, label = method, ``+pr`` with phase
rewards, ``-seg<n>`` for a non-default segment count) receives the logs, checkpoints and
``summary.json``; its path is printed at the end. ``resume=<run dir>`` alone continues a run as
it was configured (``collector.total_frames=...`` and the other safe keys may be added). Exit
status: 0 done, 2 refused with one line saying why (a config value out of its range or choices,
a locked directory, an unusable checkpoint), 130/143 stopped by SIGINT/SIGTERM after writing a
checkpoint.
"""

from __future__ import annotations

import signal
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_sherpa.checkpoint import CheckpointError
from torchrl_sherpa.training import ConfigError, TrainingInterrupted, register_resolvers, train
from torchrl_sherpa.training.rundir import RunDirLocked
from torchrl_sherpa.training.summary import RunSummary

register_resolvers()  # ${run_label:...} in the run directory, before Hydra composes


@hydra.main(config_path="config", config_name="sherpa_sac", version_base="1.3")
def main(cfg: DictConfig) -> None:
    hydra_cfg = HydraConfig.get()
    try:
        summary = train(cfg, hydra_cfg.runtime.output_dir, overrides=list(hydra_cfg.overrides.task))
    except TrainingInterrupted as stop:
        for sig in (signal.SIGINT, signal.SIGTERM):  # the checkpoint is written: exit, whatever comes now
            signal.signal(sig, signal.SIG_IGN)
        print(stop, file=sys.stderr)
        sys.exit(128 + stop.signum)  # 130 for SIGINT, 143 for SIGTERM
    except KeyboardInterrupt:
        print("Interrupted before training started: nothing was trained, so there is nothing to resume.",
              file=sys.stderr)
        sys.exit(130)
    except (ConfigError, RunDirLocked, CheckpointError) as err:
        print(f"sherpa_sac: {err}", file=sys.stderr)
        sys.exit(2)
    print(RunSummary.from_dict(summary).headline())
    print(f"run directory: {summary['run_dir']}")


if __name__ == "__main__":
    main()
