"""Environments: :func:`make_env` for every built-in task."""

from torchrl_sherpa.envs.make import (
    POLICY_OBS_KEY,
    TASKS,
    IsSuccessReader,
    SeedChain,
    TaskSpec,
    make_env,
    make_gym_env,
    task_spec,
)
from torchrl_sherpa.envs.transforms import ContinueOnSuccess

__all__ = ["ContinueOnSuccess", "POLICY_OBS_KEY", "TASKS", "IsSuccessReader", "SeedChain", "TaskSpec", "make_env", "make_gym_env", "task_spec"]
