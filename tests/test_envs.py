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
