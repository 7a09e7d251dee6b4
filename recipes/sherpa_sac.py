"""SHERPA on SAC: ``python recipes/sherpa_sac.py env.task=FetchPush-v4 seed=0``.

Hydra reads ``recipes/config/sherpa_sac.yaml``; any field can be overridden on the command
line (``collector.total_frames=20000 logger.backend=wandb relay.num_segments=3``). The run
directory (``runs/<task>/<label>/<variant>/seed<seed>``, label = method, ``+pr`` with phase
rewards, ``-seg<n>`` for a non-default segment count) receives the logs, checkpoints and
``summary.json``; its path is printed at the end.
"""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_sherpa.training import TrainingInterrupted, register_resolvers, train

register_resolvers()  # ${run_label:...} in the run directory, before Hydra composes


@hydra.main(config_path="config", config_name="sherpa_sac", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = HydraConfig.get().runtime.output_dir
    try:
        summary = train(cfg, run_dir)
    except TrainingInterrupted as stop:
        print(stop, file=sys.stderr)
        sys.exit(130)
    h = summary.get("heuristic_success")
    print(
        f"{summary['method']} on {summary['task']} (seed {summary['seed']}): "
        f"max success {summary['max_success']:.1f}%, AUC {summary['auc']:.1f}%, "
        f"heuristic {'n/a' if h is None else f'{h:.1f}%'} after {summary['total_frames']} frames"
    )
    print(f"run directory: {summary['run_dir']}")


if __name__ == "__main__":
    main()
