"""How evaluation episodes went (``episode_outcomes``): steps, distances, discounted returns."""

from __future__ import annotations

import pytest
import torch
from mocks import MockGoalEnv, make_mock_env, reach_first
from torchrl.envs import InitTracker, StepCounter, TransformedEnv

from torchrl_sherpa.training.evaluation import (
    episode_outcomes,
    evaluate,
    evaluate_outcomes,
    evaluate_success,
    milestone_checks,
    summarize_outcomes,
)


def _by_hand(rollout, i: int, gamma: float) -> dict:
    """The first episode of env ``i`` of a rollout, walked step by step in plain Python."""
    done = rollout["next", "done"][i].reshape(-1).tolist()
    T = done.index(True) + 1 if True in done else len(done)
    ag, dg = rollout["next", "achieved_goal"][i], rollout["next", "desired_goal"][i]
    dists = [float((ag[t] - dg[t]).norm()) for t in range(T)]
    ret, disc = 0.0, 1.0
    for t in range(T):
        ret += disc * float(rollout["next", "reward"][i, t])
        disc *= gamma
    return {"steps": T, "min": min(dists), "end": dists[-1], "return": ret,
            "moved": float((ag[T - 1] - rollout["achieved_goal"][i, 0]).norm()),
            "start": float((rollout["achieved_goal"][i, 0] - rollout["desired_goal"][i, 0]).norm()),
            "success": bool(rollout["next", "is_success"][i, T - 1])}


@pytest.mark.parametrize("gamma", [0.95, 0.5])
def test_episode_outcomes_match_a_step_by_step_walk(gamma):
    # envs end early at different steps (0 = at the time limit); after an early end the env is
    # reset and plays on: those steps belong to the next episode and must not count
    ends = [3, 0, 7, 0, 1, 12]
    env = make_mock_env((6,), max_steps=15, terminate_at=ends)
    td = env.rollout(15, reach_first(4), break_when_any_done=False, auto_reset=True)
    out = episode_outcomes(td, gamma)
    assert out.batch_size == (6,)
    for i, end in enumerate(ends):
        ref = _by_hand(td, i, gamma)
        assert int(out["steps"][i]) == ref["steps"] == (end or 15)
        assert bool(out["success"][i]) == ref["success"]
        for key, name in [("goal_distance_min", "min"), ("goal_distance_end", "end"), ("discounted_return", "return"),
                          ("achieved_displacement", "moved"), ("goal_distance_start", "start")]:
            assert float(out[key][i]) == pytest.approx(ref[name], abs=1e-5), (i, key)
    # the envs that stand still never move and pay -1 on every step of their episode
    for i in (4, 5):
        assert float(out["achieved_displacement"][i]) == 0.0
        assert float(out["discounted_return"][i]) == pytest.approx(-(1 - gamma ** (ends[i] or 15)) / (1 - gamma), rel=1e-5)
    # the movers reached the goal within the time limit (env 1 and 3) and paid less than standing still
    assert bool(out["success"][1]) and bool(out["success"][3])
    assert float(out["discounted_return"][1]) > -(1 - gamma ** 15) / (1 - gamma)


def test_evaluate_outcomes_plays_the_episodes_evaluate_success_plays():
    policy = reach_first(13)
    rate = evaluate_success(make_mock_env((20,), max_steps=20), policy, 40, 20)
    out = evaluate_outcomes(make_mock_env((20,), max_steps=20), policy, 40, 20, gamma=0.9)
    assert out.batch_size == (40,)
    assert int(out["success"].sum()) / 40 == rate == 26 / 40  # 13 of 20 each round, two rounds
    s = summarize_outcomes(out, near=0.1)
    assert s["episodes"] == 40 and s["success"] == rate and s["failures"] == 14
    assert s["mean_discounted_return"] == pytest.approx(float(out["discounted_return"].double().mean()))
    # the standing envs' closest distance is their start distance: near misses are those that start near
    standing = ~out["success"]
    assert s["near_misses"] == int((out["goal_distance_start"][standing] < 0.1).sum())
    assert s["mean_steps_success"] == 20.0  # the mock does not end on success: every episode runs 20 steps
    # ... and the step of the first success is read apart: the movers get there well before the limit
    first = out["steps_to_success"][out["success"]].double()
    assert s["mean_steps_to_success"] == pytest.approx(float(first.mean())) and s["mean_steps_to_success"] < 20.0


def _ending_on_success(n: int, seed: int = 0) -> TransformedEnv:
    """The mock batch of ``n`` envs, ending an episode on success (as panda-gym does), seeded."""
    env = TransformedEnv(MockGoalEnv((n,), seed=seed, end_on_success=True))
    env.append_transform(InitTracker())
    env.append_transform(StepCounter(max_steps=20))
    return env


def test_a_batched_evaluation_plays_the_same_episodes_for_any_policy_when_episodes_end_early():
    # env 0 reaches its goal within a few steps and its episode ends there; a standing policy never
    # ends one. Resetting the finished env mid-round would draw its next goal from the batch's
    # generator, so from the second round on the two policies would play other episodes: their
    # paired comparison (McNemar) needs the same goals, round after round
    def played(policy):
        return evaluate_outcomes(_ending_on_success(2), policy, 8, 20, gamma=1.0)

    moving, standing = played(reach_first(1)), played(reach_first(0))
    assert bool(moving["success"][::2].all()) and int(moving["steps"][0]) < 20  # env 0 ended early, each round
    assert not bool(standing["success"].any())
    assert torch.equal(moving["goal_distance_start"], standing["goal_distance_start"])
    assert len(set(moving["goal_distance_start"].tolist())) == 8  # four rounds of new goals, not one replayed


class _TwoMilestones:
    """Milestones of the mock: "moved" (off the start, not at the goal) and "at_goal" (exclusive)."""

    observation_key, goal_key = "observation", "desired_goal"
    condition_names = ("moved", "at_goal")

    def conditions(self, observation, goal):
        at_goal = (observation[..., :3] - goal).norm(dim=-1) < 0.05
        moved = (observation[..., :3].norm(dim=-1) > 0.01) & ~at_goal
        return torch.stack([moved, at_goal], -1)


def test_milestones_are_checked_on_the_states_each_first_episode_reached():
    # envs 0-3 move to the goal, 4-5 stand still; env 0 ends after one step and env 2 after 2, then
    # they are reset and play on: what they reach afterwards must not count
    ends = [1, 0, 2, 0, 3, 0]
    td = make_mock_env((6,), max_steps=15, terminate_at=ends).rollout(15, reach_first(4), break_when_any_done=False,
                                                                      auto_reset=True)
    m = _TwoMilestones()
    out = episode_outcomes(td, 0.9, milestones=m)
    assert out["milestones"].shape == (6, 2) and out["milestones"].dtype == torch.bool
    for i, end in enumerate(ends):
        T = end or 15
        held = m.conditions(td["next", "observation"][i, :T], td["next", "desired_goal"][i, :T])
        assert out["milestones"][i].tolist() == held.any(0).tolist(), i
    assert out["milestones"][[1, 3]].all()  # the movers with the whole time passed both milestones
    assert not out["milestones"][[4, 5]].any()  # standing still reaches neither
    assert not bool(out["milestones"][0, 1])  # one step of 0.05 does not reach a goal ~0.17 away
    shares = summarize_outcomes(out)["milestones_reached"]
    assert shares == pytest.approx(out["milestones"].double().mean(0).tolist())
    played = evaluate(make_mock_env((6,), max_steps=15, terminate_at=ends), reach_first(4), 6, 15, milestones=m)
    assert played.milestones_reached == shares and played.to_dict()["milestones_reached"] == shares
    plain = evaluate(make_mock_env((6,), max_steps=15), reach_first(4), 6, 15)
    assert plain.milestones_reached is None and "milestones_reached" not in plain.to_dict()


class _NoConditionSet(_TwoMilestones):
    condition_names = ()


def test_a_heuristic_without_a_condition_set_is_played_with_no_milestones():
    # a user heuristic may be any TensorDict module: no conditions(), or an empty condition set
    assert milestone_checks(reach_first(2)) is None and milestone_checks(_NoConditionSet()) is None
    assert milestone_checks(_TwoMilestones()) is not None
    for h in (reach_first(2), _NoConditionSet()):
        played = evaluate(make_mock_env((2,), max_steps=5), reach_first(2), 2, 5, milestones=h)
        assert played.milestones_reached is None and "milestones" not in played.outcomes.keys()


def test_outcomes_refuse_a_discount_outside_0_1():
    td = make_mock_env((2,), max_steps=3).rollout(3, reach_first(2), break_when_any_done=False)
    for bad in (1.5, -0.1, True, "0.9"):
        with pytest.raises(ValueError, match="gamma"):
            episode_outcomes(td, bad)
    with pytest.raises(ValueError, match="gamma"):  # refused before any episode is played
        evaluate_outcomes(make_mock_env((2,), max_steps=3), reach_first(2), 2, 3, gamma=2.0)


def test_docstring_examples():
    import doctest

    from torchrl_sherpa import evaluation

    result = doctest.testmod(evaluation, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0, result
