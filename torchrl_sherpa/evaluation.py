"""Evaluation, one path: a policy over whole seeded episodes, and how each episode went (:func:`evaluate`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from torchrl_sherpa.metrics import wilson_interval

__all__ = [
    "Evaluation",
    "check_gamma",
    "evaluate",
    "episode_outcomes",
    "episode_successes",
    "evaluate_outcomes",
    "evaluate_success",
    "first_other_episode",
    "milestone_checks",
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


def _rounds(env: EnvBase, policy, num_episodes: int, max_steps: int, exploration: ExplorationType,
            callback: Callable[[EnvBase, TensorDictBase], None] | None = None):
    """The evaluation rollouts, ``[N, T]`` each: ``ceil(num_episodes / N)`` rounds, each
    resetting all ``N`` envs of ``env`` and playing one episode in each.

    A batched env plays until every env's episode has ended or ``max_steps`` steps: an env whose
    episode ended early (panda-gym ends on success) is not stepped or reset again within the round
    (TorchRL's partial steps, ``break_when_all_done``; its later steps repeat its last one and
    belong to no counted episode). So each env is reset exactly once a round whatever the policy
    does, and a seeded env plays the same episodes for any policy. A single env stops at its
    episode's end, and
    ``callback(env, td)`` (single env only) is called after the reset and after every step,
    before anything is reset: what :func:`~torchrl_sherpa.video.render_episode` renders.
    """
    n = env.batch_size.numel() if env.batch_size else 1
    policy = _on_env_device(policy, env)
    if callback is not None and n != 1:
        raise ValueError(f"evaluate(callback=...) plays a single env; this one has batch size {tuple(env.batch_size)}.")
    with set_exploration_type(exploration):
        for _ in range(max(1, math.ceil(num_episodes / n))):
            if n == 1:
                td = _single_episode(env, policy, max_steps, callback)
            else:
                td = env.rollout(max_steps, policy, break_when_any_done=False, break_when_all_done=True,
                                 auto_reset=True)
            yield td.reshape(-1, td.shape[-1])


def _on_env_device(policy, env: EnvBase):
    """``policy``, or, when its parameters live on another device than ``env`` (a CUDA actor, CPU
    envs), a callable that moves each step's tensordict to the policy's device and back."""
    try:
        device = next(iter(policy.parameters())).device
    except (AttributeError, StopIteration, TypeError):
        return policy
    if env.device is None or device == env.device:
        return policy
    back = env.device
    return lambda td: policy(td.to(device)).to(back)


def _single_episode(env: EnvBase, policy, max_steps: int, callback) -> TensorDictBase:
    """One episode of a single env, step by step up to its end: ``[..., T]``."""
    td = env.reset()
    if callback is not None:
        callback(env, td)
    steps = []
    for _ in range(max_steps):
        td = env.step(policy(td))
        if callback is not None:
            callback(env, td)
        steps.append(td)
        if bool(td.get(("next", "done")).any()):
            break
        td = step_mdp(td)
    return torch.stack(steps, td.ndim)


def check_gamma(gamma, default: str = "") -> None:
    """``gamma`` (the outcomes' discount) is a number in [0, 1]; ``default`` says what a null gives.

    Examples:
        >>> check_gamma(0.95)
        >>> check_gamma(True)
        Traceback (most recent call last):
        ValueError: gamma=True: the outcomes' discount must be a number in [0, 1].
    """
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 <= float(gamma) <= 1.0:
        raise ValueError(f"gamma={gamma!r}: the outcomes' discount must be a number in [0, 1]{default}.")


def milestone_checks(heuristic):
    """``heuristic`` if its milestone conditions can be checked on any policy's episodes (it has
    ``conditions``, ``observation_key``, ``goal_key`` and at least one of ``condition_names``),
    else ``None`` (a user heuristic may be any TensorDict module, with no condition set).

    Examples:
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> milestone_checks(make_heuristic("FetchPush-v4")).condition_names[-1], milestone_checks(object())
        ('block_at_goal', None)
    """
    needs = ("conditions", "observation_key", "goal_key")
    if not all(hasattr(heuristic, k) for k in needs) or not len(getattr(heuristic, "condition_names", ()) or ()):
        return None
    return heuristic


def episode_outcomes(rollout: TensorDictBase, gamma: float, milestones=None) -> TensorDict:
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
        env's reward over the episode's steps, with no bootstrap after a time limit) and
        ``nonfinite_actions`` (steps whose action held a NaN or inf), ``steps_to_success`` (the
        steps until ``is_success`` first held within the episode, ``-1`` if it never did); when the policy is a
        heuristic that writes ``"heuristic_phase"``, ``last_phase`` (its phase on the last step);
        and with ``milestones`` (a :class:`~torchrl_sherpa.heuristics.Heuristic`, of any policy's
        episodes; see :func:`milestone_checks`), ``milestones`` (bool ``[num_envs, K]``: whether its
        milestone condition C_k held on a state the episode reached, ``C_k`` of each step's next
        observation, as the phase rewards test it). The C_k are mutually exclusive (the latest
        stage that holds wins), so a milestone passed on the way to a later one within one step
        does not show: the shares need not fall from one milestone to the next.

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
        >>> out["steps_to_success"].tolist()
        [2]
    """
    check_gamma(gamma)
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
    action = rollout.get("action", None)
    bad = torch.zeros_like(in_episode) if action is None else ~torch.isfinite(action).reshape(*batch, -1).all(-1)
    succ = rollout.get(("next", "is_success")).reshape(*batch).bool() & in_episode
    first = torch.where(succ, steps, torch.full_like(steps, steps.shape[-1])).min(-1).values
    extra = {}
    phase = rollout.get("heuristic_phase", None)
    if phase is not None:  # the heuristic's condition phase on the episode's last step
        extra["last_phase"] = phase.reshape(*batch).gather(-1, last.unsqueeze(-1)).squeeze(-1)
    milestones = milestone_checks(milestones)
    if milestones is not None:
        held = milestones.conditions(rollout.get(("next", milestones.observation_key)),
                                     rollout.get(("next", milestones.goal_key))).bool()
        extra["milestones"] = (held & in_episode.unsqueeze(-1)).any(-2)
    return TensorDict(
        {
            "success": _success_at(rollout, last).bool(),
            "steps": last + 1,
            "goal_distance_start": start,
            "goal_distance_min": closest,
            "goal_distance_end": end,
            "achieved_displacement": moved,
            "discounted_return": ret,
            "nonfinite_actions": (bad & in_episode).sum(-1),
            "steps_to_success": torch.where(succ.any(-1), first + 1, torch.full_like(first, -1)),
            **extra,
        },
        batch_size=batch[:-1],
    )


@dataclass
class Evaluation:
    """Per-episode outcomes of one evaluation (:func:`evaluate`), and what follows from them.

    Attributes:
        outcomes: :func:`episode_outcomes` of every episode, round after round (``[episodes]``).
        gamma: the discount of ``outcomes["discounted_return"]``.

    Examples:
        >>> from tensordict import TensorDict
        >>> ev = Evaluation(TensorDict({"success": torch.tensor([True, True, False, True])}, [4]), 1.0)
        >>> ev.episodes, ev.successes, ev.success, [round(x, 3) for x in ev.ci95]
        (4, 3, 0.75, [0.301, 0.954])
    """

    outcomes: TensorDict
    gamma: float

    @property
    def episodes(self) -> int:
        return self.outcomes.numel()

    @property
    def successes(self) -> int:
        return int(self.outcomes["success"].sum())

    @property
    def success(self) -> float:
        """The exact ratio (19/20 == 0.95, not float32's 0.949999988), so thresholds such as
        ``eval.stop_at_success=0.95`` and the heuristic floors compare as written."""
        return self.successes / self.episodes

    @property
    def nonfinite_action_steps(self) -> int:
        """Steps, over all episodes, whose action held a NaN or inf (0 for a sound policy)."""
        bad = self.outcomes.get("nonfinite_actions", None)
        return 0 if bad is None else int(bad.sum())

    @property
    def ci95(self) -> tuple[float, float]:
        """95% Wilson interval of :attr:`success`."""
        return wilson_interval(self.successes, self.episodes)

    @property
    def milestones_reached(self) -> list[float] | None:
        """The share of episodes that reached each milestone C_k (None when not checked)."""
        held = self.outcomes.get("milestones", None)
        return None if held is None else held.double().mean(0).tolist()

    def to_dict(self, outcomes: bool = False) -> dict:
        """``{"episodes", "success", "ci95", "nonfinite_action_steps"}`` (and ``"milestones_reached"``
        when checked), plus ``"outcomes"`` (:func:`summarize_outcomes` with ``gamma`` and the
        per-episode lists in play order) when ``outcomes``."""
        out = {"episodes": self.episodes, "success": self.success, "ci95": list(self.ci95),
               "nonfinite_action_steps": self.nonfinite_action_steps}
        if self.milestones_reached is not None:
            out["milestones_reached"] = self.milestones_reached
        if outcomes:
            out["outcomes"] = {"gamma": float(self.gamma), **summarize_outcomes(self.outcomes),
                               "per_episode": {k: v.tolist() for k, v in self.outcomes.items()}}
        return out


@torch.no_grad()
def evaluate(
    env: EnvBase,
    policy,
    num_episodes: int,
    max_steps: int,
    exploration: ExplorationType = ExplorationType.DETERMINISTIC,
    gamma: float = 1.0,
    callback: Callable[[EnvBase, TensorDictBase], None] | None = None,
    milestones=None,
) -> Evaluation:
    """Plays ``policy`` for at least ``num_episodes`` whole episodes of ``env``: the one
    evaluation path (training's eval hook, the heuristic baseline, ``eval_run``,
    ``eval_heuristic``, the benchmarks and the videos all call it).

    ``env`` may be batched (``[N]``): each round resets all envs and plays one episode in each,
    so ``ceil(num_episodes / N) * N`` episodes are played, and the same seeded env plays the same
    episodes for any policy (so two policies pair episode by episode). ``gamma`` discounts the
    outcomes' returns. ``callback(env, td)``: see :func:`_rounds` (single env only).
    ``milestones``: a heuristic whose milestone conditions each episode is checked against
    (:func:`episode_outcomes`; :attr:`Evaluation.milestones_reached`).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> env = make_env("FetchReach-v4", num_envs=2, seed=0)
        >>> ev = evaluate(env, make_heuristic("FetchReach-v4"), 4, 50, ExplorationType.RANDOM, gamma=0.95)
        >>> ev.episodes, ev.success
        (4, 1.0)
    """
    check_gamma(gamma)  # before playing any episode
    rounds = _rounds(env, policy, num_episodes, max_steps, exploration, callback)
    return Evaluation(torch.cat([episode_outcomes(td, gamma, milestones) for td in rounds]), float(gamma))


def evaluate_success(
    env: EnvBase, policy, num_episodes: int, max_steps: int,
    exploration: ExplorationType = ExplorationType.DETERMINISTIC,
) -> float:
    """The success rate of :func:`evaluate` (an exact ratio).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> evaluate_success(make_env("FetchReach-v4", num_envs=2, seed=0), make_heuristic("FetchReach-v4"), 4, 50)
        1.0
    """
    return evaluate(env, policy, num_episodes, max_steps, exploration).success


def evaluate_outcomes(
    env: EnvBase, policy, num_episodes: int, max_steps: int, gamma: float,
    exploration: ExplorationType = ExplorationType.DETERMINISTIC,
) -> TensorDict:
    """The per-episode outcomes of :func:`evaluate` at ``gamma`` (``[episodes]``, round after round)."""
    return evaluate(env, policy, num_episodes, max_steps, exploration, gamma).outcomes


def first_other_episode(starts_a: list[float], starts_b: list[float]) -> int | None:
    """The index of the first episode that two evaluations did not start alike (their
    ``goal_distance_start``), ``None`` when every episode did: the condition for pairing their
    outcomes episode by episode. With different counts, the first unmatched index.

    Examples:
        >>> first_other_episode([0.1, 0.2], [0.1, 0.2]), first_other_episode([0.1, 0.2], [0.1, 0.3])
        (None, 1)
        >>> first_other_episode([0.1, 0.2], [0.1])
        1
    """
    for i, (a, b) in enumerate(zip(starts_a, starts_b)):
        if not math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-7):
            return i
    return None if len(starts_a) == len(starts_b) else min(len(starts_a), len(starts_b))


def summarize_outcomes(outcomes: TensorDictBase, near: float = 0.1) -> dict:
    """Plain-number summary of :func:`episode_outcomes` (for JSON and for reading).

    ``mean_steps_success`` is the mean episode length of the successful episodes; where the
    outcomes have ``steps_to_success``, ``mean_steps_to_success`` is the mean step at which those
    episodes first succeeded (the same on panda-gym, which ends an episode on success; shorter on
    the Fetch tasks, whose episodes run to the time limit).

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

    out = {
        "episodes": n,
        "success": k / n,
        "mean_discounted_return": float(outcomes["discounted_return"].double().mean()),
        "mean_steps_success": mean(outcomes["steps"], succ),  # the successes' episode length
        "failures": n - k,
        "near": float(near),
        "near_misses": int((fail & (outcomes["goal_distance_min"] < near)).sum()),
        "failure_median_goal_distance_min": median(outcomes["goal_distance_min"], fail),
        "failure_median_goal_distance_end": median(outcomes["goal_distance_end"], fail),
        "failure_median_achieved_displacement": median(outcomes["achieved_displacement"], fail),
        "median_goal_distance_start": float(outcomes["goal_distance_start"].double().median()),
    }
    if "steps_to_success" in outcomes.keys():  # where episodes go on after success (Fetch), the first success
        out["mean_steps_to_success"] = mean(outcomes["steps_to_success"], succ)
    if "milestones" in outcomes.keys():  # the share of episodes that reached each milestone
        out["milestones_reached"] = outcomes["milestones"].double().mean(0).tolist()
    return out
