"""make_env on the real suites (MuJoCo Fetch, PyBullet Panda)."""

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_sherpa.envs import POLICY_OBS_KEY, TASKS, make_env, task_spec

OBS_DIMS = {
    "FetchReach-v4": (10, 3), "FetchPush-v4": (25, 3), "FetchPickAndPlace-v4": (25, 3),
    "FetchSlide-v4": (25, 3), "PandaReach-v3": (6, 3), "PandaPush-v3": (18, 3),
    "PandaPickAndPlace-v3": (19, 3), "PandaStack-v3": (31, 6),
    "FetchStack-v0": (40, 6), "FetchClean-v0": (55, 9), "FetchBoxPlace-v0": (43, 3),
}


@pytest.mark.parametrize("task", sorted(TASKS))
def test_layout_of_every_task(task):
    env = make_env(task, seed=0)
    obs_dim, goal_dim = OBS_DIMS[task]
    td = env.rollout(3, break_when_any_done=False)
    assert td.shape == (3,)
    assert td["observation"].shape[-1] == obs_dim and td["observation"].dtype == torch.float32
    assert td["desired_goal"].shape[-1] == goal_dim and td["achieved_goal"].shape[-1] == goal_dim
    assert torch.equal(td[POLICY_OBS_KEY], torch.cat([td["observation"], td["desired_goal"]], -1))
    assert td["next", "is_success"].dtype == torch.bool and td["next", "is_success"].shape[-1] == 1
    assert td["is_init"][0].item()
    if not td["next", "done"][:2].any():  # (a Panda episode can end on success at once)
        assert not td["is_init"][1].item()
        assert td["next", "step_count"].flatten().tolist() == [1, 2, 3]
    assert set(td["next", "reward"].flatten().tolist()) <= {-1.0, 0.0}  # sparse reward kept
    env.close()


@pytest.mark.parametrize("task", ["FetchReach-v4", "PandaPush-v3"])
def test_specs_and_truncation(task):
    env = make_env(task, num_envs=2, seed=0)
    check_env_specs(env)
    steps = task_spec(task).max_episode_steps
    td = env.rollout(steps + 5, break_when_any_done=False)
    # truncated exactly when the episode length is reached (Panda may also terminate earlier,
    # on success, and then restarts its count)
    at_limit = td["next", "step_count"] == steps
    assert torch.equal(td["next", "truncated"], at_limit)
    assert bool((td["next", "done"] >= at_limit).all())
    assert bool(at_limit.any()) or bool(td["next", "terminated"].any())
    env.close()


def test_parallel_batched_env():
    env = make_env("FetchReach-v4", num_envs=2, parallel=True, seed=0)
    try:
        td = env.rollout(5)
        assert td.batch_size == (2, 5)
        assert not torch.equal(td["desired_goal"][0, 0], td["desired_goal"][1, 0])
    finally:
        env.close()


def _goals(task, seed, resets=4, num_envs=1):
    env = make_env(task, seed=seed, num_envs=num_envs)
    try:
        return torch.stack([env.reset()["desired_goal"] for _ in range(resets)])
    finally:
        env.close()


@pytest.mark.parametrize("task", ["FetchPush-v4", "PandaPush-v3", "FetchStack-v0"])
def test_seeded_resets_are_reproducible(task):
    # every reset, not only the first: panda-gym re-seeds itself from OS entropy on unseeded
    # resets, which SeedChain prevents
    a, b, c = _goals(task, 3), _goals(task, 3), _goals(task, 4)
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert len({tuple(g.tolist()) for g in a}) == a.shape[0]  # episodes differ from each other


def test_seeded_batched_panda_envs_are_reproducible_and_distinct():
    a, b = _goals("PandaReach-v3", 0, resets=2, num_envs=2), _goals("PandaReach-v3", 0, resets=2, num_envs=2)
    assert torch.equal(a, b)
    assert not torch.equal(a[:, 0], a[:, 1])


def test_success_flag_follows_the_env():
    from torchrl_sherpa.heuristics import make_heuristic

    env = make_env("PandaReach-v3", seed=0)
    td = env.rollout(50, make_heuristic("PandaReach-v3"))
    assert bool(td["next", "is_success"].any())  # the reach heuristic gets there


@pytest.mark.parametrize("bad", ["FetchFly-v0", "fetchreach-v4", ""])
def test_unknown_task_names_the_known_ones(bad):
    with pytest.raises(ValueError, match="FetchReach-v4"):
        make_env(bad)


def test_bad_num_envs():
    with pytest.raises(ValueError, match="num_envs"):
        make_env("FetchReach-v4", num_envs=0)


def _first_true(flags):
    """Index of the first True along the time dim of ``[T]`` flags, or ``None``."""
    idx = torch.nonzero(flags).flatten()
    return None if idx.numel() == 0 else int(idx[0])


def test_continue_on_success_keeps_episodes_going_and_other_ends_kept():
    from torchrl.envs import InitTracker, StepCounter, TransformedEnv

    from mocks import MockGoalEnv, reach_first
    from torchrl_sherpa.envs import ContinueOnSuccess

    def rollout(cont):
        # env 0 goes to its goal and stays; env 1 stands still and is ended at step 7 (no success)
        env = TransformedEnv(MockGoalEnv((2,), terminate_at=[0, 7], end_on_success=True))
        if cont:
            env.append_transform(ContinueOnSuccess())
        env.append_transform(InitTracker())
        env.append_transform(StepCounter(max_steps=20))
        env.set_seed(0)
        return env.rollout(20, reach_first(1), break_when_any_done=False)

    plain, cont = rollout(False), rollout(True)
    for ro in (plain, cont):  # the same dynamics up to the first end, so the same first success
        assert not bool(ro["next", "is_success"][1, :7].any())  # env 1 never gets there by itself
    first_success = _first_true(plain["next", "is_success"][0].flatten())
    assert first_success is not None and first_success < 6
    # the task's rule: env 0's episode ends on its first success
    assert _first_true(plain["next", "done"][0].flatten()) == first_success
    assert bool(plain["next", "terminated"][0, first_success])
    # continued: env 0 succeeds on every later step and its episode ends only at the step limit
    done0 = cont["next", "done"][0].flatten()
    assert torch.nonzero(done0).flatten().tolist() == [19]
    assert bool(cont["next", "is_success"][0, first_success:].all())
    assert not bool(cont["next", "terminated"][0].any()) and bool(cont["next", "truncated"][0, 19])
    # a termination that is not a success is kept: env 1 still ends at step 7 (index 6), then
    # again 7 steps after its reset
    assert torch.nonzero(cont["next", "done"][1].flatten()).flatten().tolist() == [6, 13]
    assert bool(cont["next", "terminated"][1, 6])
    # the reward is left alone
    assert torch.equal(cont["next", "reward"][0, first_success:], torch.zeros(20 - first_success, 1))
    # and the transform refuses to guess when the success entry is missing
    env = TransformedEnv(MockGoalEnv((2,), end_on_success=True), ContinueOnSuccess(success_key="solved"))
    td = env.reset().set("action", torch.zeros(2, 3))
    with pytest.raises(KeyError, match="solved"):
        env.step(td)


def test_continue_on_success_on_panda_runs_to_the_step_limit():
    from torchrl_sherpa.heuristics import make_heuristic

    heuristic = make_heuristic("PandaReach-v3")
    for cont in (False, True):
        env = make_env("PandaReach-v3", num_envs=2, seed=0, continue_on_success=cont)
        ro = env.rollout(100, heuristic, break_when_any_done=False)
        env.close()
        succ, done = ro["next", "is_success"].squeeze(-1), ro["next", "done"].squeeze(-1)
        for i in range(2):
            first = _first_true(succ[i])
            assert first is not None and first < 49  # the reach heuristic gets there in time
            if cont:
                assert torch.nonzero(done[i]).flatten().tolist() == [49, 99]
                assert not bool(ro["next", "terminated"][i].any())
            else:  # panda-gym's own rule: the episode ends on its first success
                assert _first_true(done[i]) == first
    # Fetch never ends on success: the option changes nothing there
    a = make_env("FetchReach-v4", seed=0, continue_on_success=True).rollout(10, break_when_any_done=False)
    assert not bool(a["next", "done"].any())
    with pytest.raises(TypeError, match="continue_on_success"):
        make_env("FetchReach-v4", continue_on_success="yes")


def test_transforms_docstring_examples():
    import doctest

    from torchrl_sherpa.envs import transforms

    result = doctest.testmod(transforms, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0, result
