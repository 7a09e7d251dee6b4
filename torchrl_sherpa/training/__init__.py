"""Assembly: factories, evaluation and the Trainer-based SHERPA run."""

from torchrl_sherpa.training.evaluation import (
    episode_outcomes,
    episode_successes,
    evaluate_outcomes,
    evaluate_success,
    summarize_outcomes,
)
from torchrl_sherpa.training.factories import (
    make_collector,
    make_logger,
    make_optimizer,
    make_qvalue,
    make_sac_actor,
    make_sac_loss,
    make_target_updater,
)
from torchrl_sherpa.training.run_eval import evaluate_run, load_actor
from torchrl_sherpa.training.trainer import (
    EvalHook,
    GuardedOptimizationStepper,
    NonFiniteLossError,
    SherpaRun,
    TrainingInterrupted,
    build_run,
    register_resolvers,
    restore_run,
    run_label,
    train,
    validate_config,
)

__all__ = [
    "EvalHook",
    "GuardedOptimizationStepper",
    "NonFiniteLossError",
    "SherpaRun",
    "TrainingInterrupted",
    "restore_run",
    "build_run",
    "register_resolvers",
    "run_label",
    "episode_outcomes",
    "episode_successes",
    "evaluate_outcomes",
    "evaluate_run",
    "evaluate_success",
    "load_actor",
    "make_collector",
    "make_logger",
    "make_optimizer",
    "make_qvalue",
    "make_sac_actor",
    "make_sac_loss",
    "make_target_updater",
    "summarize_outcomes",
    "train",
    "validate_config",
]
