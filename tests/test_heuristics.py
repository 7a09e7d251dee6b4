"""Heuristics: batched tensor code, condition sets, and success floors on the real envs."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType

from torchrl_sherpa.envs import make_env, task_spec
from torchrl_sherpa.heuristics import HEURISTICS, exclusive, make_heuristic
from torchrl_sherpa.training import evaluate_success

# floors below the measured rates (docs/benchmarks.md) on the same seeded episodes
FLOORS = {
    ("FetchReach-v4", "superior"): 0.95,
    ("FetchReach-v4", "inferior"): 0.4,
    ("FetchPush-v4", "superior"): 0.85,
    ("PandaReach-v3", "superior"): 0.95,
    ("PandaPush-v3", "superior"): 0.65,
}


@pytest.mark.parametrize("task,variant", sorted(FLOORS))
def test_success_floor(task, variant):
    env = make_env(task, num_envs=8, seed=1)
    rate = evaluate_success(env, make_heuristic(task, variant), 40, task_spec(task).max_episode_steps, ExplorationType.RANDOM)
    env.close()
    assert rate >= FLOORS[(task, variant)], rate


def test_inferior_reach_is_worse_than_superior():
    env = make_env("FetchReach-v4", num_envs=8, seed=2)
    steps = task_spec("FetchReach-v4").max_episode_steps
    sup = evaluate_success(env, make_heuristic("FetchReach-v4"), 40, steps, ExplorationType.RANDOM)
    inf = evaluate_success(env, make_heuristic("FetchReach-v4", "inferior"), 40, steps, ExplorationType.RANDOM)
    assert inf < sup


@pytest.mark.parametrize("task", sorted(HEURISTICS))
def test_batched_any_shape_and_bounds(task):
    h = make_heuristic(task)
    env = make_env(task)
    obs = env.observation_spec["observation"].shape[-1]
    goal = env.observation_spec["desired_goal"].shape[-1]
    adim = env.action_spec.shape[-1]
    g = torch.Generator().manual_seed(0)
    for shape in [(), (7,), (3, 5)]:
        td = TensorDict({"observation": torch.randn(*shape, obs, generator=g), "desired_goal": torch.randn(*shape, goal, generator=g)}, shape)
        out = h(td)
        assert out["action"].shape == (*shape, adim)
        assert bool((out["action"].abs() <= 1).all())
        assert out["heuristic_phase"].shape == (*shape, 1)
        cond = h.conditions(td["observation"], td["desired_goal"])
        assert cond.shape == (*shape, h.num_conditions)
        assert bool((cond.sum(-1) <= 1).all())  # mutually exclusive
    # one row's action does not depend on the other rows (no cross-batch mixing)
    td = TensorDict({"observation": torch.randn(6, obs, generator=g), "desired_goal": torch.randn(6, goal, generator=g)}, [6])
    full = h(td.clone())["action"]
    single = h(td[2:3].clone())["action"]
    assert torch.allclose(full[2:3], single)
    env.close()


def test_exclusive_keeps_latest_stage():
    c1 = torch.tensor([True, True, False, False])
    c2 = torch.tensor([False, True, True, False])
    c3 = torch.tensor([False, False, True, False])
    out = exclusive([c1, c2, c3])
    assert out.tolist() == [[True, False, False], [False, True, False], [False, False, True], [False, False, False]]


def test_unknown_task_and_variant():
    with pytest.raises(ValueError, match="FetchPush-v4"):
        make_heuristic("FetchFly-v0")
    with pytest.raises(ValueError, match="superior"):
        make_heuristic("FetchPush-v4", "mediocre")
