"""Gymnasium ids of the long-horizon Fetch tasks (registered on ``import torchrl_sherpa``).

Registration only records entry-point strings: MuJoCo and gymnasium-robotics are imported when
an env is first made, not when the package is imported.
"""

from __future__ import annotations

__all__ = ["LONG_HORIZON_TASKS", "register_long_horizon_envs"]

#: gymnasium id -> (entry point, episode length)
LONG_HORIZON_TASKS: dict[str, tuple[str, int]] = {
    "FetchStack-v0": ("torchrl_sherpa.envs.long_horizon:FetchStackEnv", 100),
    "FetchClean-v0": ("torchrl_sherpa.envs.long_horizon:FetchCleanEnv", 150),
    "FetchBoxPlace-v0": ("torchrl_sherpa.envs.long_horizon:FetchBoxPlaceEnv", 100),
}


def register_long_horizon_envs() -> None:
    """Registers ``FetchStack-v0``, ``FetchClean-v0`` and ``FetchBoxPlace-v0`` (idempotent).

    Examples:
        >>> import gymnasium as gym
        >>> register_long_horizon_envs()
        >>> gym.spec("FetchClean-v0").max_episode_steps
        150
    """
    import gymnasium as gym

    for env_id, (entry_point, steps) in LONG_HORIZON_TASKS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, max_episode_steps=steps)
