"""The long-horizon Fetch tasks (FetchStack-v0, FetchClean-v0, FetchBoxPlace-v0) and their heuristics."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import torchrl_sherpa  # noqa: F401  (registers the ids)
from torchrl_sherpa.rewards import PhaseReward
from torchrl_sherpa.envs import TASKS, make_env, task_spec
from torchrl_sherpa.heuristics import make_heuristic
from torchrl_sherpa.training import evaluate_heuristic

LH = ["FetchStack-v0", "FetchClean-v0", "FetchBoxPlace-v0"]
DIMS = {"FetchStack-v0": (40, 6), "FetchClean-v0": (55, 9), "FetchBoxPlace-v0": (43, 3)}
STEPS = {"FetchStack-v0": 100, "FetchClean-v0": 150, "FetchBoxPlace-v0": 100}


@pytest.mark.parametrize("task", LH)
def test_registered_and_in_tasks(task):
    assert gym.spec(task).max_episode_steps == STEPS[task]
    spec = task_spec(task)
    assert spec.suite == "fetch" and spec.long_horizon and spec.max_episode_steps == STEPS[task]
    assert task in TASKS


@pytest.mark.parametrize("task", LH)
def test_gymnasium_env_checker(task):
    env = gym.make(task)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    obs_dim, goal_dim = DIMS[task]
    assert obs["observation"].shape == (obs_dim,)
    assert obs["achieved_goal"].shape == obs["desired_goal"].shape == (goal_dim,)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert "is_success" in info
    env.close()


@pytest.mark.parametrize("task", LH)
def test_torchrl_specs_single_and_serial(task):
    for n in (1, 2):
        env = make_env(task, num_envs=n, seed=0)
        check_env_specs(env)
        env.close()


@pytest.mark.parametrize("task", LH)
def test_batched_reward_agrees_with_step_reward(task):
    env = gym.make(task)
    h = make_heuristic(task)
    obs, _ = env.reset(seed=1)
    ach, des, rew, succ = [], [], [], []
    for _ in range(STEPS[task]):
        td = TensorDict({k: torch.as_tensor(v, dtype=torch.float32) for k, v in obs.items()}, [])
        action = h(td)["action"].numpy()
        obs, r, term, trunc, info = env.step(action)
        ach.append(obs["achieved_goal"]), des.append(obs["desired_goal"]), rew.append(r), succ.append(info["is_success"])
        if trunc:
            break
    ach, des, rew, succ = map(np.asarray, (ach, des, rew, succ))
    batched = env.unwrapped.compute_reward(ach, des, {})
    assert batched.shape == rew.shape
    np.testing.assert_array_equal(batched, rew)
    np.testing.assert_array_equal(succ > 0.5, rew == 0)
    assert (rew == 0).any() and (rew == -1).any()  # the heuristic succeeds somewhere in the episode
    # relabelled goals (HER): an achieved goal is its own success; any leading batch shape works
    relabel = env.unwrapped.compute_reward(ach.reshape(2, -1, ach.shape[-1])[:, :5], ach.reshape(2, -1, ach.shape[-1])[:, :5], {})
    assert relabel.shape == (2, 5) and (relabel == 0).all()
    env.close()


@pytest.mark.parametrize("task", LH)
def test_seeded_reset_is_reproducible(task):
    env = gym.make(task)
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["desired_goal"], c["desired_goal"])
    assert not np.array_equal(a["achieved_goal"], c["achieved_goal"])
    env.close()
    x = make_env(task, seed=5).reset()["observation_goal"]
    y = make_env(task, seed=5).reset()["observation_goal"]
    assert torch.equal(x, y)


def _success(task, ach, des):
    env = gym.make(task).unwrapped
    try:
        return env.success_batch(np.asarray(ach, dtype=np.float64), np.asarray(des, dtype=np.float64)).tolist()
    finally:
        env.close()


def test_stack_success_criterion():
    g = np.array([1.3, 0.7, 0.425, 1.3, 0.7, 0.475])
    ok = g + [0.03, 0.03, 0.0, -0.03, 0.03, 0.01]           # each block 4.3 / 4.4 cm off
    a_off = g + [0.05, 0.02, 0.0, 0.0, 0.0, 0.0]             # A 5.4 cm off
    b_off = g + [0.0, 0.0, 0.0, 0.0, 0.0, -0.051]            # B 5.1 cm off (fell beside A)
    beside = np.concatenate([g[:3], g[:3] + [0.06, 0.0, 0.0]])  # B on the table beside A
    assert _success("FetchStack-v0", [ok, a_off, b_off, beside], [g] * 4) == [True, False, False, False]


def test_clean_success_criterion():
    c = np.array([1.3, 0.53, 0.425])
    des = np.tile(c, 3)
    inside = np.concatenate([c + [-0.1, 0.04, 0.0], c, c + [0.1, -0.04, 0.01]])
    one_out_x = np.concatenate([c + [-0.12, 0.0, 0.0], c, c])
    one_out_y = np.concatenate([c, c + [0.0, 0.06, 0.0], c])
    held_above = np.concatenate([c, c, c + [0.0, 0.0, 0.05]])
    assert _success("FetchClean-v0", [inside, one_out_x, one_out_y, held_above], [des] * 4) == [True, False, False, False]


def test_boxplace_success_criterion():
    g = np.array([1.3, 0.75, 0.435])
    cases = [g + [0.04, -0.04, 0.0], g + [0.06, 0.0, 0.0], g + [0.0, 0.0, 0.03], g + [0.0, 0.0, -0.03]]
    # inside; beyond the inner wall; on the rim/held above; below the floor (impossible: on the table)
    assert _success("FetchBoxPlace-v0", cases, [g] * 4) == [True, False, False, False]


@pytest.mark.parametrize("task", LH)
def test_heuristic_success_and_inferior_is_worse(task):
    # 10 seeded episodes each (make_env, seed 0, 10 envs: the first round of docs/heuristics.md's FetchStack superior row)
    sup = evaluate_heuristic(task, "superior", episodes=10, seed=0, num_envs=10)["success"]
    inf = evaluate_heuristic(task, "inferior", episodes=10, seed=0, num_envs=10)["success"]
    assert sup >= 0.85, sup
    assert inf < sup - 0.1, (sup, inf)


@pytest.mark.parametrize("task", LH)
def test_condition_sets_and_phase_rewards_on_a_rollout(task):
    h = make_heuristic(task)
    env = make_env(task, seed=0, transforms=[PhaseReward(h)])
    td = env.rollout(STEPS[task], h, break_when_any_done=False)
    cond = h.conditions(td["observation"], td["desired_goal"])
    assert bool((cond.sum(-1) <= 1).all())
    assert bool(td["next", "is_success"].any())
    # the heuristic goes through its stages in order and every milestone pays once
    phase = td["heuristic_phase"].flatten()
    seen = phase[phase >= 0].unique_consecutive()
    assert seen[-1].item() == h.num_conditions - 1
    assert int(td["next", "phase_reward"].sum()) == h.num_conditions
    env.close()


@pytest.mark.parametrize("task", LH)
def test_render_rgb_array(task):
    env = gym.make(task, render_mode="rgb_array")
    env.reset(seed=0)
    try:
        frame = env.render()
    except Exception as e:  # pragma: no cover - depends on the machine's GL
        pytest.skip(f"no offscreen GL backend for MuJoCo here ({type(e).__name__}: {e})")
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()
