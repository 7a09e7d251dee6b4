"""Evaluation lives in :mod:`torchrl_sherpa.evaluation` (one path for training, baselines,
``eval_run``, ``eval_heuristic``, benchmarks and videos); this module keeps the names it had
here importable."""

from torchrl_sherpa.evaluation import *  # noqa: F401,F403
from torchrl_sherpa.evaluation import __all__ as _moved
from torchrl_sherpa.normalization import fit_obs_norm  # noqa: F401

__all__ = [*_moved, "fit_obs_norm"]
