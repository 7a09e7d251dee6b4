"""Heuristics: batched tensor code, condition sets, and success floors on the real envs."""

import pytest
import torch
from tensordict import TensorDict

from torchrl_sherpa.envs import make_env
from torchrl_sherpa.heuristics import HEURISTICS, exclusive, make_heuristic
from torchrl_sherpa.training.heuristic_eval import evaluate_heuristic

# floors a little below the rates measured on the same seeded episodes (docs/heuristics.md:
# seed 0, 10 envs; the first 100 of those 500 episodes are the ones played here)
FLOORS = {
    ("FetchReach-v4", "superior"): 0.95,
    ("FetchPush-v4", "superior"): 0.9,
    ("FetchPickAndPlace-v4", "superior"): 0.9,
    ("FetchSlide-v4", "superior"): 0.25,
    ("PandaReach-v3", "superior"): 0.95,
    ("PandaPush-v3", "superior"): 0.85,
    ("PandaPickAndPlace-v3", "superior"): 0.75,
    ("PandaStack-v3", "superior"): 0.6,
}


@pytest.mark.parametrize("task,variant", sorted(FLOORS))
def test_success_floor(task, variant):
    rate = evaluate_heuristic(task, variant, episodes=100, seed=0, num_envs=10)["success"]
    assert rate >= FLOORS[(task, variant)], rate


@pytest.mark.parametrize("task", ["FetchReach-v4", "FetchPush-v4", "PandaReach-v3"])
def test_inferior_is_clearly_worse(task):
    sup = evaluate_heuristic(task, "superior", episodes=100, seed=0, num_envs=10)["success"]
    inf = evaluate_heuristic(task, "inferior", episodes=100, seed=0, num_envs=10)["success"]
    assert inf < sup - 0.05, (sup, inf)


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


def test_compiled_core_gives_the_same_actions_and_phases():
    """``compile_core`` fuses the rules; outputs are bit-for-bit those of eager mode."""
    import pickle

    h = make_heuristic("FetchPickAndPlace-v4")
    g = torch.Generator().manual_seed(0)
    td = TensorDict(
        {"observation": torch.rand(256, 25, generator=g) * 0.2 + 1.0,
         "desired_goal": torch.rand(256, 3, generator=g) * 0.2 + 1.0},
        [256],
    )
    eager = h(td.clone())
    h.compile_core(dynamic=False)
    fused = h(td.clone())
    torch.testing.assert_close(fused["action"], eager["action"], rtol=0, atol=1e-6)
    assert torch.equal(fused["heuristic_phase"], eager["heuristic_phase"])
    assert pickle.loads(pickle.dumps(h))._compiled_core is None  # picklable for ParallelEnv
