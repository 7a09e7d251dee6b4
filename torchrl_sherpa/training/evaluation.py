"""Evaluation: success rate of a policy over whole episodes, and how each episode went."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = [
    "episode_outcomes",
    "episode_successes",
    "evaluate_outcomes",
    "evaluate_success",
    "fit_obs_norm",
    "summarize_outcomes",
]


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
    _, last = _first_episode(rollout)
    return _success_at(rollout, last)


def _success_at(rollout: TensorDictBase, last: torch.Tensor) -> torch.Tensor:
    """Per env, ``("next", "is_success")`` at step index ``last``."""
    succ = rollout.get(("next", "is_success")).reshape(*rollout.batch_size)
    return succ.gather(-1, last.unsqueeze(-1)).squeeze(-1)


def _first_episode(rollout: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """``(steps, last)`` of a ``[..., T]`` rollout: the step indices and, per env, the index of
    the first episode's last step (its first ``done``, or ``T - 1``)."""
    done = rollout.get(("next", "done")).reshape(*rollout.batch_size)
    T = done.shape[-1]
    steps = torch.arange(T, device=done.device).expand_as(done)
    return steps, torch.where(done, steps, torch.full_like(steps, T - 1)).min(-1).values


def _rounds(env: EnvBase, policy, num_episodes: int, max_steps: int, exploration: ExplorationType):
    """The evaluation rollouts, ``[N, T]`` each: ``ceil(num_episodes / N)`` rounds, each
    resetting all ``N`` envs of ``env`` and playing one episode in each."""
    n = env.batch_size.numel() if env.batch_size else 1
    with set_exploration_type(exploration):
        for _ in range(max(1, math.ceil(num_episodes / n))):
            td = env.rollout(max_steps, policy, break_when_any_done=False, auto_reset=True)
            yield td.reshape(-1, td.shape[-1]) if td.ndim > 1 else td.unsqueeze(0)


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
    wins = torch.cat([episode_successes(td) for td in _rounds(env, policy, num_episodes, max_steps, exploration)])
    # the exact ratio (19/20 == 0.95), not a float32 mean (0.949999988), so that thresholds such
    # as eval.stop_at_success=0.95 and the heuristic floors compare as written
    return int(wins.sum().item()) / wins.numel()


def _check_gamma(gamma) -> None:
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 <= float(gamma) <= 1.0:
        raise ValueError(f"gamma must be a number in [0, 1], got {gamma!r}.")


def episode_outcomes(rollout: TensorDictBase, gamma: float) -> TensorDict:
    """How the first episode of each env in a ``[num_envs, T]`` rollout went.

    The episode is the env's first one (up to its first ``done``, or the whole rollout), as in
    :func:`episode_successes`. Distances are Euclidean norms of ``achieved_goal - desired_goal``
    (the whole goal vector: for the multi-object tasks, all objects at once).

    Returns:
        A ``TensorDict`` of batch ``[num_envs]``: ``success`` (bool, :func:`episode_successes`),
        ``steps`` (int64, the episode's length), ``goal_distance_start`` (before the first action),
        ``goal_distance_min`` (closest over the episode's steps), ``goal_distance_end`` (after its
        last step), ``achieved_displacement`` (how far the achieved goal moved from start to end:
        for the push tasks, the object) and ``discounted_return`` (``sum_t gamma^t r_t`` of the
        env's reward over the episode's steps, with no bootstrap after a time limit).

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({
        ...     "achieved_goal": torch.tensor([[[0.0], [1.0], [2.0]]]), "desired_goal": torch.full((1, 3, 1), 2.0),
        ...     "next": {"achieved_goal": torch.tensor([[[1.0], [2.0], [2.0]]]), "desired_goal": torch.full((1, 3, 1), 2.0),
        ...              "reward": torch.tensor([[[-1.0], [0.0], [0.0]]]), "is_success": torch.tensor([[[False], [True], [True]]]),
        ...              "done": torch.tensor([[[False], [True], [False]]])}}, [1, 3])
        >>> out = episode_outcomes(td, gamma=0.5)
        >>> out["success"].tolist(), out["steps"].tolist(), out["goal_distance_start"].tolist(), out["discounted_return"].tolist()
        ([True], [2], [2.0], [-1.0])
    """
    _check_gamma(gamma)
    if rollout.ndim == 1:
        rollout = rollout.unsqueeze(0)
    batch = rollout.batch_size
    steps, last = _first_episode(rollout)
    in_episode = steps <= last.unsqueeze(-1)
    dist_next = (rollout.get(("next", "achieved_goal")) - rollout.get(("next", "desired_goal"))).norm(dim=-1)
    start = (rollout.get("achieved_goal")[..., 0, :] - rollout.get("desired_goal")[..., 0, :]).norm(dim=-1)
    end = dist_next.gather(-1, last.unsqueeze(-1)).squeeze(-1)
    closest = torch.where(in_episode, dist_next, torch.full_like(dist_next, float("inf"))).min(-1).values
    achieved_next = rollout.get(("next", "achieved_goal"))
    index = last.view(*last.shape, 1, 1).expand(*last.shape, 1, achieved_next.shape[-1])
    moved = (achieved_next.gather(-2, index).squeeze(-2) - rollout.get("achieved_goal")[..., 0, :]).norm(dim=-1)
    reward = rollout.get(("next", "reward")).reshape(*batch).to(dist_next.dtype)
    discount = torch.pow(torch.as_tensor(float(gamma), dtype=reward.dtype, device=reward.device), steps.to(reward.dtype))
    ret = (reward * discount * in_episode).sum(-1)
    return TensorDict(
        {
            "success": _success_at(rollout, last).bool(),
            "steps": last + 1,
            "goal_distance_start": start,
            "goal_distance_min": closest,
            "goal_distance_end": end,
            "achieved_displacement": moved,
            "discounted_return": ret,
        },
        batch_size=batch[:-1],
    )


@torch.no_grad()
def evaluate_outcomes(
    env: EnvBase,
    policy,
    num_episodes: int,
    max_steps: int,
    gamma: float,
    exploration: ExplorationType = ExplorationType.DETERMINISTIC,
) -> TensorDict:
    """:func:`episode_outcomes` of ``policy`` over the episodes :func:`evaluate_success` plays.

    The same rounds as :func:`evaluate_success` (each resets all envs of a batched ``env``), so
    on the same seeded env ``outcomes["success"].float().mean()`` is its success rate.

    Returns:
        A ``TensorDict`` of batch ``[ceil(num_episodes / N) * N]``, round after round.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> env = make_env("FetchReach-v4", num_envs=2, seed=0)
        >>> out = evaluate_outcomes(env, make_heuristic("FetchReach-v4"), 4, 50, gamma=0.95)
        >>> out.batch_size, bool(out["success"].all())
        (torch.Size([4]), True)
    """
    _check_gamma(gamma)  # before playing any episode
    return torch.cat([episode_outcomes(td, gamma) for td in _rounds(env, policy, num_episodes, max_steps, exploration)])


def evaluate(
    env: EnvBase, policy, num_episodes: int, max_steps: int, exploration: ExplorationType, gamma: float | None = None,
) -> tuple[float, TensorDict | None]:
    """``(success rate, outcomes)``: :func:`evaluate_success` when ``gamma`` is None (outcomes
    None), else :func:`evaluate_outcomes` at that ``gamma`` and its exact success ratio."""
    if gamma is None:
        return evaluate_success(env, policy, num_episodes, max_steps, exploration), None
    outcomes = evaluate_outcomes(env, policy, num_episodes, max_steps, gamma, exploration)
    return int(outcomes["success"].sum()) / outcomes.numel(), outcomes


def summarize_outcomes(outcomes: TensorDictBase, near: float = 0.1) -> dict:
    """Plain-number summary of :func:`episode_outcomes` (for JSON and for reading).

    ``near``: a failure whose closest goal distance came under it is a *near miss* (0.1 m: twice
    the 5 cm success radius of the Fetch and Panda push and pick tasks).

    Examples:
        >>> from tensordict import TensorDict
        >>> out = TensorDict({"success": torch.tensor([True, False]), "steps": torch.tensor([10, 50]),
        ...     "goal_distance_start": torch.tensor([0.2, 0.2]), "goal_distance_min": torch.tensor([0.01, 0.06]),
        ...     "goal_distance_end": torch.tensor([0.01, 0.3]), "achieved_displacement": torch.tensor([0.2, 0.5]),
        ...     "discounted_return": torch.tensor([-5.0, -10.0])}, [2])
        >>> s = summarize_outcomes(out)
        >>> s["success"], s["mean_steps_success"], s["failures"], s["near_misses"], s["mean_discounted_return"]
        (0.5, 10.0, 1, 1, -7.5)
    """
    succ = outcomes["success"].bool()
    fail = ~succ
    n, k = succ.numel(), int(succ.sum())

    def mean(x, mask):
        return float(x[mask].double().mean()) if bool(mask.any()) else None

    def median(x, mask):
        return float(x[mask].double().median()) if bool(mask.any()) else None

    return {
        "episodes": n,
        "success": k / n,
        "mean_discounted_return": float(outcomes["discounted_return"].double().mean()),
        "mean_steps_success": mean(outcomes["steps"], succ),
        "failures": n - k,
        "near": float(near),
        "near_misses": int((fail & (outcomes["goal_distance_min"] < near)).sum()),
        "failure_median_goal_distance_min": median(outcomes["goal_distance_min"], fail),
        "failure_median_goal_distance_end": median(outcomes["goal_distance_end"], fail),
        "failure_median_achieved_displacement": median(outcomes["achieved_displacement"], fail),
        "median_goal_distance_start": float(outcomes["goal_distance_start"].double().median()),
    }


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
