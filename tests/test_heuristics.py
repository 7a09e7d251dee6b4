"""Heuristics: batched tensor code, condition sets, and success floors on the real envs."""

import doctest
import importlib

import pytest
import torch
from tensordict import TensorDict

from torchrl_sherpa.envs import make_env
from torchrl_sherpa.heuristics import HEURISTICS, Heuristic, coords, exclusive, make_heuristic
from torchrl_sherpa.training import evaluate_heuristic

# floors ~5 points below the rates measured on the same seeded episodes (seed 0, 10 envs: the
# first 200 of the 500 episodes of docs/heuristics.md), for float differences between machines;
# FetchSlide's sliding is the least reproducible, its floor is ~10 points below
FLOORS = {  # measured on these 200 episodes (2026-12-16): 100, 100, 100, 39.5, 100, 94.5, 85.5, 79.5%
    # (FetchSlide's superior since 2026-12-18, contact-angle strike and carried far goals: 65.5%;
    # PandaPickAndPlace's since 2026-12-24, a 2 cm grasp test: 100.0%)
    ("FetchReach-v4", "superior"): 0.95,
    ("FetchPush-v4", "superior"): 0.95,
    ("FetchPickAndPlace-v4", "superior"): 0.95,
    ("FetchSlide-v4", "superior"): 0.55,
    ("PandaReach-v3", "superior"): 0.95,
    ("PandaPush-v3", "superior"): 0.90,
    ("PandaPickAndPlace-v3", "superior"): 0.95,
    ("PandaStack-v3", "superior"): 0.75,
}
FLOOR_EPISODES = 200  # 300 until 2026-12-16: the floors were a third of CI's time on a slow host


@pytest.mark.parametrize("task,variant", sorted(FLOORS))
def test_success_floor(task, variant):
    rate = evaluate_heuristic(task, variant, episodes=FLOOR_EPISODES, seed=0, num_envs=10)["success"]
    print(f"{task} {variant}: {rate:.3f}")
    assert rate >= FLOORS[(task, variant)], rate


@pytest.mark.parametrize("task", ["FetchReach-v4", "FetchPush-v4", "FetchSlide-v4", "PandaReach-v3", "PandaPickAndPlace-v3"])
def test_inferior_is_clearly_worse(task):
    sup = evaluate_heuristic(task, "superior", episodes=100, seed=0, num_envs=10)["success"]
    inf = evaluate_heuristic(task, "inferior", episodes=100, seed=0, num_envs=10)["success"]
    assert inf < sup - 0.05, (sup, inf)


@pytest.mark.parametrize("task", sorted(HEURISTICS))
def test_every_episode_the_heuristic_solves_reached_its_last_milestone(task):
    """The last milestone C_K is the task's success: an episode that succeeds reached it (else
    +PR never pays it, and the stall table of an eval reads 0% where the task is solved).
    PandaStack's "stacked" once tested each block within 4 cm while the env ends the episode at
    its own looser joint test: it held in none of the heuristic's successes."""
    from torchrl.envs.utils import ExplorationType

    from torchrl_sherpa.envs import task_spec
    from torchrl_sherpa.evaluation import evaluate
    from torchrl_sherpa.heuristics import build_heuristic

    h = build_heuristic(task, "superior", None, seed=0)
    env = make_env(task, num_envs=10, seed=0)
    try:
        out = evaluate(env, h, 10, task_spec(task).max_episode_steps, ExplorationType.RANDOM, milestones=h).outcomes
    finally:
        env.close()
    assert int(out["success"].sum()) >= 5, task  # enough solved episodes to test
    assert bool(out["milestones"][out["success"], -1].all()), (task, out["milestones"].double().mean(0).tolist())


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


def test_coords_match_the_tensor_ops():
    """The per-coordinate helpers compute what the ``[*B, 3]`` tensor ops compute."""
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(50, 3, generator=g), torch.randn(50, 3, generator=g)
    pa, pb = coords.cols(a, 0, 3), coords.cols(b, 0, 3)
    torch.testing.assert_close(coords.norm(pa), a.norm(dim=-1))
    torch.testing.assert_close(coords.dot(pa, pb), (a * b).sum(-1))
    torch.testing.assert_close(coords.stack(coords.add(pa, pb)), a + b)
    torch.testing.assert_close(coords.stack(coords.sub(pa, pb)), a - b)
    torch.testing.assert_close(coords.stack(coords.div(coords.scale(pa, 3.0), 2.0)), a * 3.0 / 2.0)
    torch.testing.assert_close(coords.stack(coords.clamp(pa, -0.5, 0.5)), a.clamp(-0.5, 0.5))
    cond = a[:, 0] > 0
    torch.testing.assert_close(coords.stack(coords.where(cond, pa, pb)), torch.where(cond[:, None], a, b))
    raw = [torch.rand(200, generator=g) < 0.4 for _ in range(4)]
    parts = coords.exclusive_parts(raw)
    assert torch.equal(torch.stack(parts, -1), exclusive(raw))
    assert torch.equal(coords.phase_of(parts), Heuristic.phase_index(exclusive(raw)))
    assert coords.phase_of([torch.tensor(False)]).tolist() == [-1]  # unbatched


@pytest.mark.parametrize("module", ["base", "coords", "strategies", "long_horizon", "registry", "loading"])
def test_docstring_examples(module):
    mod = importlib.import_module(f"torchrl_sherpa.heuristics.{module}")
    result = doctest.testmod(mod, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0, result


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


def test_compile_core_asks_inductor_for_the_vectorized_loop(monkeypatch):
    seen = {}
    monkeypatch.setattr(torch, "compile", lambda fn, **kw: seen.setdefault("kw", kw) and fn)
    make_heuristic("FetchPush-v4").compile_core(dynamic=False)
    assert seen.pop("kw") == {"dynamic": False, "options": {"cpp.enable_tiling_heuristics": False}}
    make_heuristic("FetchPush-v4").compile_core(options={"cpp.enable_tiling_heuristics": True, "max_autotune": False})
    assert seen.pop("kw")["options"] == {"cpp.enable_tiling_heuristics": True, "max_autotune": False}  # the user's wins
    make_heuristic("FetchPush-v4").compile_core(mode="reduce-overhead")  # torch.compile refuses mode + options
    assert seen.pop("kw") == {"mode": "reduce-overhead"}


def _slide_state(dist: float, puck_v: float = 0.0, gap: float = 0.06) -> TensorDict:
    """A FetchSlide state: the gripper ``gap`` behind the puck on the puck-goal line (+x), at
    puck height; the puck ``dist`` from its goal and moving at ``puck_v`` per step along +x."""
    obs = torch.zeros(1, 25)
    obj = torch.tensor([1.3, 0.75, 0.42])
    obs[0, 0:3] = obj - torch.tensor([gap, 0.0, 0.0])
    obs[0, 3:6] = obj
    obs[0, 14] = puck_v - 0.5 * puck_v  # Fetch's object velocity is relative to the gripper's
    obs[0, 20] = 0.5 * puck_v
    goal = (obj + torch.tensor([dist, 0.0, 0.0])).unsqueeze(0)
    return TensorDict({"observation": obs, "desired_goal": goal}, [1])


def test_slide_strike_speed_grows_with_the_root_of_the_distance_and_far_pucks_are_carried():
    from torchrl_sherpa.heuristics import SlideHeuristic

    h = SlideHeuristic(angle_correction=False, strike_reach=0.45, follow_through=True, release_dist=0.5)
    near, mid = (float(h(_slide_state(d))["action"][0, 0]) for d in (0.1, 0.4))
    assert near == pytest.approx((0.1 / 0.45) ** 0.5, abs=1e-4) and mid == pytest.approx(2 * near, abs=1e-4)
    assert float(SlideHeuristic(angle_correction=False)(_slide_state(0.1))["action"][0, 0]) == pytest.approx(0.6)
    # a moving puck in contact: carried while farther than release_dist, let go inside it
    assert float(h(_slide_state(0.6, puck_v=0.03, gap=0.04))["action"][0, 0]) == pytest.approx(1.0)
    assert float(h(_slide_state(0.45, puck_v=0.03, gap=0.04))["action"][0, :3].abs().max()) == 0.0
    # out of contact (the puck left the gripper behind) or without follow-through: let go
    assert float(h(_slide_state(0.6, puck_v=0.03, gap=0.08))["action"][0, :3].abs().max()) == 0.0
    plain = SlideHeuristic(angle_correction=False, strike_reach=0.45)
    assert float(plain(_slide_state(0.6, puck_v=0.03, gap=0.04))["action"][0, :3].abs().max()) == 0.0


def test_slide_carry_speed_is_linear_in_the_distance_and_stops_at_release_dist():
    from torchrl_sherpa.heuristics import SlideHeuristic

    h = SlideHeuristic(angle_correction=True, strike_reach=0.45, follow_through=True, release_dist=0.4, carry_reach=0.6)
    # a moving puck in contact, on the +x line: pushed toward the goal at dist / carry_reach
    for d in (0.45, 0.54):
        a = h(_slide_state(d, puck_v=0.03, gap=0.04))["action"][0]
        assert float(a[0]) == pytest.approx(d / 0.6, abs=1e-4) and float(a[1]) == pytest.approx(0.0, abs=1e-6)
    assert float(h(_slide_state(0.7, puck_v=0.03, gap=0.04))["action"][0, 0]) == pytest.approx(1.0)  # clamped
    # inside release_dist it lets go; at rest it strikes by the root rule as before
    assert float(h(_slide_state(0.35, puck_v=0.03, gap=0.04))["action"][0, :3].abs().max()) == 0.0
    assert float(h(_slide_state(0.3))["action"][0, 0]) == pytest.approx((0.3 / 0.45) ** 0.5, abs=1e-4)
    # the registry's superior FetchSlide variant is this one
    from torchrl_sherpa.heuristics import make_heuristic

    reg = make_heuristic("FetchSlide-v4", "superior")
    assert (reg.angle_correction, reg.release_dist, reg.carry_reach) == (True, 0.4, 0.6)
