"""PhaseReward (eq. 9-11): latching, resets, per-env independence, specs, offline forward."""

import functools

import pytest
import torch
from mocks import make_mock_env
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs import ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_sherpa.heuristics import Heuristic, exclusive
from torchrl_sherpa.rewards import PhaseReward


class XThresholds(Heuristic):
    """C_1: x > 0.1, C_2: x > 0.2 (position x is observation[0] of the mock env)."""

    condition_names = ("past_0.1", "past_0.2")
    action_dim = 3

    def conditions(self, observation, goal):
        x = observation[..., 0]
        return exclusive([x > 0.1, x > 0.2])

    def act(self, observation, goal, conditions):
        return torch.zeros(*observation.shape[:-1], 3)


class Script(TensorDictModule):
    """Env b moves +x with speed[b] (x advances 0.05 * speed per step)."""

    def __init__(self, speeds):
        speeds = torch.as_tensor(speeds, dtype=torch.float32)

        class _M(torch.nn.Module):
            def forward(self, obs):
                a = torch.zeros(*obs.shape[:-1], 3)
                a[..., 0] = speeds.expand(obs.shape[:-1]) if obs.ndim > 1 else speeds[0]
                return a

        super().__init__(_M(), in_keys=["observation"], out_keys=["action"])


def env_with_pr(batch=(2,), max_steps=8):
    env = make_mock_env(batch, max_steps=max_steps)
    env.append_transform(PhaseReward(XThresholds()))
    return env


def test_each_milestone_pays_once_on_the_step_it_is_reached():
    env = env_with_pr((2,), max_steps=8)
    # env 0: x after step t = 0.05 * 1.0 * (t+1): passes 0.1 at step index 2 (x=0.15), 0.2 at 4 (0.25)
    # env 1: speed 0 -> never
    td = env.rollout(8, Script([1.0, 0.0]), break_when_any_done=False)
    bonus = td["next", "phase_reward"].squeeze(-1)
    assert bonus[0].tolist() == [0, 0, 1, 0, 1, 0, 0, 0]
    assert bonus[1].tolist() == [0] * 8  # independent per env
    # the env reward (-1 / 0) plus the bonus
    assert torch.equal(td["next", "reward"].squeeze(-1)[0], torch.tensor([-1.0, -1, 0, -1, 0, -1, -1, -1]))
    assert td["next", "phase_latched"][0, -1].tolist() == [True, True]


def test_latch_resets_on_a_new_episode():
    env = env_with_pr((1,), max_steps=6)
    td = env.rollout(12, Script([1.0]), break_when_any_done=False)  # two episodes of 6 steps
    bonus = td["next", "phase_reward"].squeeze(-1)[0].tolist()
    # x = 0.05 ... 0.3 in each episode: C1 at step 2, C2 at step 4, and again after the reset
    assert bonus == [0, 0, 1, 0, 1, 0] * 2
    assert td["is_init"][0, 6].item()
    assert td["phase_latched"][0, 6].tolist() == [False, False]
    assert td["phase_latched"][0, 5].tolist() == [True, True]


def test_condition_tested_on_next_state_not_reset_state():
    """A reset state that already satisfies C_1 does not pay; the action that keeps it there does, once."""
    h = XThresholds()
    td = TensorDict(
        {
            "is_init": torch.tensor([[True], [False], [False]]),
            "next": {"observation": torch.tensor([[0.15, 0, 0, 0], [0.15, 0, 0, 0], [0.25, 0, 0, 0]]),
                     "desired_goal": torch.zeros(3, 3), "reward": torch.zeros(3, 1)},
        },
        [3],
    )
    PhaseReward(h)(td)
    assert td["next", "phase_reward"].flatten().tolist() == [1, 0, 1]


def test_offline_forward_matches_online():
    env = env_with_pr((3,), max_steps=5)
    td = env.rollout(10, Script([1.0, 2.0, 0.5]), break_when_any_done=False)
    stored = td.clone()
    stored["next", "reward"] = stored["next", "reward"] - stored["next", "phase_reward"]
    PhaseReward(XThresholds())(stored)
    assert torch.equal(stored["next", "reward"], td["next", "reward"])
    assert torch.equal(stored["next", "phase_reward"], td["next", "phase_reward"])


@pytest.mark.parametrize("kind", ["single", "serial", "parallel"])
def test_check_env_specs(kind):
    if kind == "single":
        env = env_with_pr(())
    else:
        cls = SerialEnv if kind == "serial" else ParallelEnv
        env = TransformedEnv(cls(2, functools.partial(make_mock_env, (), 8)), PhaseReward(XThresholds()))
    try:
        check_env_specs(env)
        td = env.rollout(6, Script([1.0]) if kind == "single" else Script([1.0, 1.0]), break_when_any_done=False)
        assert td["next", "phase_reward"].sum() > 0
    finally:
        env.close()


def test_real_env_specs_with_phase_reward():
    from torchrl_sherpa.envs import make_env
    from torchrl_sherpa.heuristics import make_heuristic

    h = make_heuristic("FetchPush-v4")
    env = make_env("FetchPush-v4", seed=0, transforms=[PhaseReward(h)])
    check_env_specs(env)
    td = env.rollout(50, h)
    assert int(td["next", "phase_reward"].sum()) <= h.num_conditions  # each pays at most once
