"""Measuring a heuristic alone: :func:`~torchrl_sherpa.training.run_eval.evaluate_heuristic`
(this module keeps the names it had importable; the interval lives in :mod:`torchrl_sherpa.metrics`)."""

from torchrl_sherpa.metrics import wilson_interval  # noqa: F401
from torchrl_sherpa.training.run_eval import evaluate_heuristic  # noqa: F401

__all__ = ["evaluate_heuristic", "wilson_interval"]
