"""Assembly: config, method registry, hooks, run directory, and the Trainer-based run.

Floors, imports pointing down: ``trainer`` (build and run) → ``hooks``, ``signals``, ``state`` → ``rundir``,
``methods``, ``config``, ``labels``, ``factories`` → the components (``relay``, ``replay``,
``her``, ``heuristics``, ``envs``, ``evaluation``, ``video``, ``checkpoint``, ``metrics``).
"""

from torchrl_sherpa.evaluation import (
    Evaluation,
    episode_outcomes,
    episode_successes,
    evaluate,
    evaluate_outcomes,
    evaluate_success,
    summarize_outcomes,
)
from torchrl_sherpa.training.config import SherpaConfig, make_config
from torchrl_sherpa.training.factories import (
    make_collector,
    make_logger,
    make_optimizer,
    make_qvalue,
    make_sac_actor,
    make_sac_loss,
    make_target_updater,
)
from torchrl_sherpa.training.hooks import (
    CheckpointHook,
    EvalHook,
    GuardedOptimizationStepper,
    NonFiniteLossError,
    ScheduleStep,
)
from torchrl_sherpa.training.observers import TrainMetrics, VideoHook
from torchrl_sherpa.training.labels import heuristic_id, parse_method_label, register_resolvers, run_label
from torchrl_sherpa.training.methods import (
    METHODS,
    BuildContext,
    Method,
    MethodParts,
    build_method,
    get_method,
    method_names,
    register_method,
)
from torchrl_sherpa.training.recording import record_run
from torchrl_sherpa.training.run_eval import evaluate_heuristic, evaluate_run, load_actor
from torchrl_sherpa.training.rundir import RunDir, RunSummary
from torchrl_sherpa.training.state import RunState
from torchrl_sherpa.training.trainer import (
    SherpaRun,
    TrainingInterrupted,
    build_run,
    restore_run,
    task_heuristic,
    train,
)
from torchrl_sherpa.training.validation import ConfigError, validate_config

__all__ = [
    "METHODS", "BuildContext", "CheckpointHook", "ConfigError", "EvalHook", "Evaluation", "GuardedOptimizationStepper",
    "Method", "MethodParts", "NonFiniteLossError", "RunDir", "RunState", "RunSummary", "ScheduleStep",
    "SherpaConfig", "SherpaRun", "TrainMetrics", "TrainingInterrupted", "VideoHook", "build_method", "build_run",
    "episode_outcomes", "episode_successes", "evaluate", "evaluate_heuristic", "evaluate_outcomes",
    "evaluate_run", "evaluate_success", "get_method", "heuristic_id", "load_actor", "make_collector",
    "make_config", "make_logger", "make_optimizer", "make_qvalue", "make_sac_actor", "make_sac_loss",
    "make_target_updater", "method_names", "parse_method_label", "record_run", "register_method",
    "register_resolvers", "restore_run", "run_label", "summarize_outcomes", "task_heuristic", "train",
    "validate_config",
]
