"""Evaluation: success rate of a policy over whole episodes."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["episode_successes", "evaluate_success", "fit_obs_norm"]


def episode_successes(rollout: TensorDictBase) -> torch.Tensor:
    """Success of the first episode of each env in a ``[num_envs, T]`` rollout.

    An episode's success is the env's ``is_success`` on its last step (the first ``done``);
    an episode that has not ended within the rollout counts by its last recorded step.

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"next": {"done": torch.tensor([[[False], [True]], [[False], [False]]]),
        ...                           "is_success": torch.tensor([[[True], [False]], [[False], [True]]])}}, [2, 2])
        >>> episode_successes(td).tolist()
        [False, True]
    """
    if rollout.ndim == 1:
        rollout = rollout.unsqueeze(0)
    done = rollout.get(("next", "done")).reshape(*rollout.batch_size)
    succ = rollout.get(("next", "is_success")).reshape(*rollout.batch_size)
    T = done.shape[-1]
    steps = torch.arange(T, device=done.device).expand_as(done)
    last = torch.where(done, steps, torch.full_like(steps, T - 1)).min(-1).values
    return succ.gather(-1, last.unsqueeze(-1)).squeeze(-1)


@torch.no_grad()
def evaluate_success(
    env: EnvBase,
    policy,
    num_episodes: int,
    max_steps: int,
    exploration: ExplorationType = ExplorationType.DETERMINISTIC,
) -> float:
    """Success rate of ``policy`` over at least ``num_episodes`` whole episodes of ``env``.

    ``env`` may be batched (``[N]``): each round resets all envs and plays one episode in each,
    so ``ceil(num_episodes / N) * N`` episodes are played.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> env = make_env("FetchReach-v4", num_envs=2, seed=0)
        >>> evaluate_success(env, make_heuristic("FetchReach-v4"), 4, 50)
        1.0
    """
    n = env.batch_size.numel() if env.batch_size else 1
    rounds = max(1, math.ceil(num_episodes / n))
    successes = []
    with set_exploration_type(exploration):
        for _ in range(rounds):
            td = env.rollout(max_steps, policy, break_when_any_done=False, auto_reset=True)
            successes.append(episode_successes(td).reshape(-1).float())
    wins = torch.cat(successes)
    # the exact ratio (19/20 == 0.95), not a float32 mean (0.949999988), so that thresholds such
    # as eval.stop_at_success=0.95 and the heuristic floors compare as written
    return int(wins.sum().item()) / wins.numel()


@torch.no_grad()
def fit_obs_norm(
    norms,
    env: EnvBase,
    heuristic,
    episodes: int,
    max_steps: int,
    seed: int,
    key="observation_goal",
    heuristic_prob: float = 0.5,
) -> int:
    """Fits running normalisers on ``episodes`` episodes before training (they stay frozen after).

    Each step, the heuristic acts with probability ``heuristic_prob`` (1/2) and a uniformly
    random action otherwise (:class:`~torchrl_sherpa.relay.StepwiseInjectionPolicy`), so the
    statistics cover both the states the heuristic visits and those a fresh actor reaches
    (``heuristic_prob=0`` for the baselines that never see the heuristic). Returns the env
    steps used.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> from torchrl_sherpa.normalization import RunningNorm
        >>> norm = RunningNorm(13)
        >>> fit_obs_norm([norm], make_env("FetchReach-v4"), make_heuristic("FetchReach-v4"), 2, 50, 0)
        100
    """
    from torchrl.envs.utils import RandomPolicy

    from torchrl_sherpa.relay import StepwiseInjectionPolicy

    if episodes < 1:
        return 0
    n = env.batch_size.numel() if env.batch_size else 1
    random_actor = _AsModule(RandomPolicy(env.full_action_spec), heuristic.in_keys)
    mix = StepwiseInjectionPolicy(random_actor, heuristic, float(heuristic_prob), generator=torch.Generator().manual_seed(seed + 7))
    frames = 0
    data = []
    for _ in range(max(1, math.ceil(episodes / n))):
        td = env.rollout(max_steps, mix, break_when_any_done=False)
        obs = td.get(key)
        data.append(obs.reshape(-1, obs.shape[-1]))
        frames += td.numel()
    obs = torch.cat(data)
    for norm in norms:
        norm.update(obs)
    return frames


class _AsModule(torch.nn.Module):
    """Gives a plain callable policy the ``in_keys``/``out_keys`` the mixing policies read."""

    def __init__(self, policy, in_keys):
        super().__init__()
        self.policy = policy
        self.in_keys = list(in_keys)
        self.out_keys = ["action"]

    def forward(self, td):
        return self.policy(td)
