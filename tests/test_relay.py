"""RelayPolicy (eq. 4) and StepwiseInjectionPolicy on mock envs."""

import functools

import pytest
import torch
from mocks import BadHeuristic, ConstantPolicy, _Const, make_mock_env
from scipy import stats
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import Bounded, Composite
from torchrl.envs import ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import SafeModule

from torchrl_sherpa import ACTOR, HEURISTIC, RelayPolicy, StepwiseInjectionPolicy
from torchrl_sherpa.relay import HeuristicOutputError, draw_switch_points

L = 50


def make_relay(n=2, seed=0, max_steps=L, heuristic=None):
    g = torch.Generator().manual_seed(seed)
    return RelayPolicy(
        ConstantPolicy(-0.5), heuristic or ConstantPolicy(0.5), num_segments=n,
        max_episode_steps=max_steps, generator=g,
    )


def rollout(relay, batch, steps, terminate_at=None):
    env = make_mock_env((batch,), max_steps=L, terminate_at=terminate_at)
    env.append_transform(relay.make_tensordict_primer())
    return env.rollout(steps, relay, break_when_any_done=False)


def episodes(td):
    """Splits a [B, T] rollout into per-episode source sequences (lists of ints)."""
    out = []
    src = td["relay_source"].squeeze(-1)
    init = td["is_init"].squeeze(-1)
    for b in range(src.shape[0]):
        starts = init[b].nonzero().flatten().tolist() + [src.shape[1]]
        for s, e in zip(starts[:-1], starts[1:]):
            out.append(src[b, s:e])
    return out


@pytest.mark.parametrize("n", [1, 2, 3, 5, 10])
def test_exactly_n_minus_1_switches_per_full_episode(n):
    td = rollout(make_relay(n), batch=64, steps=3 * L)
    eps = episodes(td)
    assert len(eps) == 64 * 3
    for ep in eps:
        assert ep.numel() == L
        switches = int((ep[1:] != ep[:-1]).sum())
        assert switches == n - 1
    # the action follows the source: -0.5 actor, +0.5 heuristic
    act = td["action"][..., 0]
    src = td["relay_source"].squeeze(-1)
    assert torch.equal(act > 0, src == HEURISTIC)


def test_n1_hands_whole_episode_to_one_random_policy():
    eps = episodes(rollout(make_relay(1, seed=3), batch=200, steps=L))
    firsts = torch.stack([ep[0] for ep in eps])
    assert all(bool((ep == ep[0]).all()) for ep in eps)
    assert 70 < int(firsts.sum()) < 130


def test_switch_point_uniform_and_first_source_half():
    td = rollout(make_relay(2, seed=1), batch=500, steps=4 * L)
    eps = episodes(td)
    assert len(eps) == 2000
    ts = torch.tensor([int((ep[1:] != ep[:-1]).nonzero()[0]) + 1 for ep in eps])
    assert int(ts.min()) >= 1 and int(ts.max()) <= L - 1
    counts = torch.bincount(ts, minlength=L)[1:L].numpy()
    assert counts.sum() == 2000
    p = stats.chisquare(counts).pvalue  # H0: uniform over [1, l-1]
    assert p > 1e-3, p
    # a non-uniform draw is rejected by the same test (the test can fail)
    skewed = torch.bincount((ts.float() ** 0.8).long().clamp(1, L - 1), minlength=L)[1:L].numpy()
    assert stats.chisquare(skewed).pvalue < 1e-3
    first = torch.stack([ep[0] for ep in eps]).float()
    assert stats.binomtest(int(first.sum()), len(first), 0.5).pvalue > 1e-3


def test_independent_across_batched_envs():
    td = rollout(make_relay(2, seed=2), batch=4, steps=400 * L)
    sw = td["relay_switches"][:, ::L, 0].float()  # [4, 400] switch point of each episode
    first = td["relay_first"][:, ::L, 0].float()
    for i in range(4):
        for j in range(i + 1, 4):
            assert abs(torch.corrcoef(torch.stack([sw[i], sw[j]]))[0, 1]) < 0.2
            assert abs(torch.corrcoef(torch.stack([first[i], first[j]]))[0, 1]) < 0.2
            assert float((sw[i] == sw[j]).float().mean()) < 0.1  # ~1/49 by chance


def check_consistency(td):
    """Source at each step = (first + #switches <= step) % 2, state constant within an episode."""
    step = td["step_count"]
    sw = td["relay_switches"]
    first = td["relay_first"]
    expected = (first + (sw <= step).sum(-1, keepdim=True)) % 2
    assert torch.equal(expected, td["relay_source"])
    init = td["is_init"].squeeze(-1)
    same = (sw[..., 1:, :] == sw[..., :-1, :]).all(-1) & (first[..., 1:, :] == first[..., :-1, :]).all(-1)
    assert bool(same[~init[..., 1:]].all())  # unchanged unless an episode starts


def test_early_end_resets_only_that_env():
    relay = make_relay(3, seed=4)
    td = rollout(relay, batch=2, steps=L, terminate_at=[10, 0])
    check_consistency(td)
    assert td["is_init"][0, 10].item() and not td["is_init"][1, 10].item()
    assert td["step_count"][0, 10].item() == 0
    # env 0 drew anew at its reset; env 1 kept its draw
    assert not torch.equal(td["relay_switches"][0, 9], td["relay_switches"][0, 10]) or not torch.equal(
        td["relay_first"][0, 9], td["relay_first"][0, 10]
    )
    assert torch.equal(td["relay_switches"][1, 9], td["relay_switches"][1, 10])
    # the new short episode's switch points are drawn over the full length [1, l-1]
    assert int(td["relay_switches"][0, 10].max()) <= L - 1


@pytest.mark.parametrize("batched_cls", [SerialEnv, ParallelEnv])
def test_serial_and_parallel_envs(batched_cls):
    relay = make_relay(2, seed=5)
    env = batched_cls(3, functools.partial(make_mock_env, (), max_steps=L, terminate_at=13))
    env = TransformedEnv(env, relay.make_tensordict_primer())
    try:
        td = env.rollout(2 * L, relay, break_when_any_done=False)
    finally:
        env.close()
    check_consistency(td)
    assert bool(td["is_init"][:, 13].all())  # early ends every 13 steps
    assert len({tuple(x.tolist()) for x in td["relay_switches"][:, 0]}) > 1  # envs differ


@pytest.mark.parametrize("auto", [True, False])
def test_inside_a_collector(auto):
    relay = make_relay(2, seed=6)
    env = make_mock_env((2,), max_steps=L)
    if not auto:
        env.append_transform(relay.make_tensordict_primer())
    col = Collector(env, relay, frames_per_batch=2 * L, total_frames=4 * L, auto_register_policy_transforms=auto or None)
    batches = list(col)
    col.shutdown()
    td = torch.cat(batches, -1)
    check_consistency(td)
    for ep in episodes(td):
        assert int((ep[1:] != ep[:-1]).sum()) == 1


def test_deterministic_exploration_uses_actor_only():
    relay = make_relay(2)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = rollout(relay, batch=8, steps=L)
    assert bool((td["relay_source"] == ACTOR).all())
    assert bool((td["action"] < 0).all())


def test_seeded_generator_reproducible():
    a = rollout(make_relay(3, seed=9), batch=4, steps=2 * L)["relay_source"]
    b = rollout(make_relay(3, seed=9), batch=4, steps=2 * L)["relay_source"]
    c = rollout(make_relay(3, seed=10), batch=4, steps=2 * L)["relay_source"]
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_generator_state_in_state_dict():
    r1 = make_relay(2, seed=1)
    r1.generator.manual_seed(123)
    sd = r1.state_dict()
    r2 = make_relay(2, seed=2)
    r2.load_state_dict(sd)
    assert torch.equal(torch.rand(3, generator=r1.generator), torch.rand(3, generator=r2.generator))


@pytest.mark.parametrize("n", [0, -1, 51, 2.5, True])
def test_impossible_num_segments(n):
    with pytest.raises(ValueError, match="num_segments"):
        make_relay(n)


@pytest.mark.parametrize("steps,says", [
    (1, "max_episode_steps=1: an episode needs at least 2 steps to be split into num_segments=2 segments."),
    (0, "max_episode_steps must be an integer >= 1, got 0."),  # was refused naming num_segments only
    (50.0, "max_episode_steps must be an integer >= 1, got 50.0."),  # was accepted
])
def test_impossible_max_episode_steps(steps, says):
    with pytest.raises(ValueError) as err:
        make_relay(2 if steps == 1 else 1, max_steps=steps)
    assert str(err.value) == says


def test_numpy_integers_are_counts_too():
    import numpy as np

    relay = make_relay(np.int64(3), max_steps=np.int64(L))
    assert (relay.num_segments, relay.max_episode_steps) == (3, L) and type(relay.num_segments) is int


def test_missing_init_tracker_and_primer():
    relay = make_relay(2)
    td = TensorDict({"observation": torch.zeros(2, 4), "step_count": torch.zeros(2, 1, dtype=torch.long)}, [2])
    with pytest.raises(KeyError, match="InitTracker"):
        relay(td)
    td["is_init"] = torch.zeros(2, 1, dtype=torch.bool)
    with pytest.raises(KeyError, match="make_tensordict_primer"):
        relay(td)


@pytest.mark.parametrize("mode,match", [("raise", "raised ZeroDivisionError"), ("shape", "shape"), ("nokey", "no 'action'")])
def test_bad_heuristic_gets_a_clear_error(mode, match):
    relay = make_relay(2, heuristic=BadHeuristic(mode))
    with pytest.raises(HeuristicOutputError, match=match):
        rollout(relay, batch=2, steps=5)


def test_draw_switch_points_properties():
    g = torch.Generator().manual_seed(0)
    sp = draw_switch_points(1000, 10, L, g)
    assert sp.shape == (1000, 9)
    assert bool((sp[:, 1:] > sp[:, :-1]).all())  # sorted, distinct
    assert int(sp.min()) >= 1 and int(sp.max()) <= L - 1
    assert torch.equal(draw_switch_points(3, 1, L), torch.full((3, 1), L))
    # n = l: every step of [1, l-1] is a switch point
    assert torch.equal(draw_switch_points(2, L, L, g)[0], torch.arange(1, L))


def test_stepwise_injection_rate_and_schedule():
    pol = StepwiseInjectionPolicy(
        ConstantPolicy(-0.5), ConstantPolicy(0.5), prob=0.3, generator=torch.Generator().manual_seed(0)
    )
    td = make_mock_env((100,), max_steps=L).rollout(L, pol, break_when_any_done=False)
    rate = float((td["relay_source"] == HEURISTIC).float().mean())
    assert abs(rate - 0.3) < 0.02  # 5000 draws: sd ~0.0065
    assert torch.equal(td["action"][..., 0] > 0, td["relay_source"].squeeze(-1) == HEURISTIC)
    sched = StepwiseInjectionPolicy(ConstantPolicy(-0.5), ConstantPolicy(0.5), prob=lambda f: 1.0 - f / 100)
    assert sched.current_prob() == 1.0
    sched.step(50)
    assert sched.current_prob() == 0.5
    sched.step(100)
    assert sched.current_prob() == 0.0
    with pytest.raises(ValueError):
        StepwiseInjectionPolicy(ConstantPolicy(0), ConstantPolicy(0), prob=1.5)


def _specced(value: float) -> SafeModule:
    """A constant policy that declares its output spec (as the package's actors do)."""
    return SafeModule(_Const(value, 3), in_keys=["observation"], out_keys=["action"],
                      spec=Composite(action=Bounded(-1.0, 1.0, shape=(3,))))


def _counting(policy):
    calls = []
    forward = policy.forward

    def spy(td):
        calls.append(td.batch_size)
        return forward(td)

    policy.forward = spy
    return calls


@pytest.mark.parametrize("kind", ["relay", "stepwise"])
def test_declared_spec_spares_the_collector_its_dry_call(kind):
    if kind == "relay":
        pol = RelayPolicy(_specced(-0.5), _specced(0.5), num_segments=2, max_episode_steps=L,
                          generator=torch.Generator().manual_seed(0))
        assert set(pol.spec.keys(True, True)) == set(pol.out_keys) == {"action", "relay_source", "relay_switches", "relay_first"}
    else:
        pol = StepwiseInjectionPolicy(_specced(-0.5), _specced(0.5), prob=0.5)
        assert set(pol.spec.keys(True, True)) == set(pol.out_keys) == {"action", "relay_source"}
    assert all(s is not None for s in pol.spec.values(True, True))
    calls = _counting(pol)
    col = Collector(make_mock_env((2,), max_steps=L), pol, frames_per_batch=2 * L, total_frames=2 * L,
                    auto_register_policy_transforms=True)
    assert calls == []  # no call at construction: the buffers come from the spec
    (batch,) = list(col)
    col.shutdown()
    assert len(calls) == L  # one call per step
    spec = pol.spec.expand(*batch.shape)
    for key in pol.out_keys:
        assert spec[key].is_in(batch[key]), key
    assert set(batch["relay_source"].unique().tolist()) == {ACTOR, HEURISTIC}


def test_an_actor_without_a_full_spec_leaves_its_entries_unknown_and_the_collector_calls_once():
    relay = make_relay(2, seed=0)  # ConstantPolicy: a plain TensorDictModule, no spec
    assert relay.spec["action"] is None and relay.spec["relay_source"] is not None
    calls = _counting(relay)
    col = Collector(make_mock_env((2,), max_steps=L), relay, frames_per_batch=2 * L, total_frames=2 * L,
                    auto_register_policy_transforms=True)
    assert len(calls) == 1  # TorchRL's fallback: one call to find the outputs
    (batch,) = list(col)
    col.shutdown()
    check_consistency(batch)


def test_the_package_actor_and_heuristics_declare_complete_specs():
    from torchrl_sherpa.envs import make_env
    from torchrl_sherpa.heuristics import make_heuristic
    from torchrl_sherpa.training.factories import make_sac_actor

    env = make_env("FetchPush-v4", num_envs=4, seed=0)
    h = make_heuristic("FetchPush-v4")
    relay = RelayPolicy(make_sac_actor(env, (16,)), h, max_episode_steps=50)
    assert set(relay.spec.keys(True, True)) == set(relay.out_keys)
    assert all(s is not None for s in relay.spec.values(True, True))
    env.append_transform(relay.make_tensordict_primer())
    td = env.rollout(20, relay, break_when_any_done=False)
    spec = relay.spec.expand(*td.shape)
    for key in relay.out_keys:
        assert spec[key].is_in(td[key]), key
    # the heuristic's phase index covers [-1, K-1]
    assert h.spec["heuristic_phase"].space.high.item() == h.num_conditions - 1


def test_the_relays_counter_lives_on_its_actors_device():
    """Else a collector on the actor's device runs a copy of the relay (TorchRL copies a policy
    with a tensor off its device), whose generator and counters the trainer never sees."""
    actor = SafeModule(torch.nn.Linear(3, 2, device="meta"), in_keys=["observation"], out_keys=["action"])
    relay = RelayPolicy(actor, ConstantPolicy(-1.0), 2, max_episode_steps=L)
    assert relay.nonfinite_steps.device.type == "meta"
    assert make_relay(2, seed=0).nonfinite_steps.device.type == "cpu"


def test_make_collector_refuses_to_run_a_copy_of_the_policy(monkeypatch):
    import copy

    from torchrl_sherpa.training.collection import make_collector

    relay = make_relay(2, seed=0)
    env = make_mock_env((2,), max_steps=L)
    col = make_collector(env, relay, 2 * L, 4 * L)
    assert col.policy is relay  # the trainer's relay collects: its draws and checks are the run's
    col.shutdown()
    monkeypatch.setattr(Collector, "_get_policy_and_device",
                        lambda self, policy=None, **kw: (copy.deepcopy(policy), None))
    with pytest.raises(RuntimeError, match="copy of the policy RelayPolicy"):
        make_collector(make_mock_env((2,), max_steps=L), relay, 2 * L, 4 * L)
