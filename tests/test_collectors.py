"""Relays in every TorchRL collector: pickling, spawned workers seeded apart, and compiled."""

import copy
import pickle

import pytest
import torch
from torchrl.collectors import MultiAsyncCollector, MultiSyncCollector

from mocks import ConstantPolicy, make_mock_env
from torchrl_sherpa.relay import RelayPolicy, StepwiseInjectionPolicy

STEPS = 20  # the mock's episodes: truncated at 20 steps, never terminated


def env_fn():
    return make_mock_env(batch_size=(2,), max_steps=STEPS)


def relay(**kw):
    return RelayPolicy(ConstantPolicy(1.0), ConstantPolicy(-1.0), 3, max_episode_steps=STEPS, **kw)


def episodes(batch):
    """Per (worker, env) row: the relay_source of each whole episode in it."""
    rows = batch.reshape(-1, batch.shape[-1])
    out = []
    for row in rows:
        traj = row["collector", "traj_ids"]
        src = row["relay_source"].flatten()
        out.append([src[traj == t] for t in traj.unique() if int((traj == t).sum()) == STEPS])
    return out


def _collect(cls, seed=0, batches=2):
    collector = cls([env_fn, env_fn], relay(), frames_per_batch=4 * STEPS * 2, total_frames=4 * STEPS * 2 * batches,
                    auto_register_policy_transforms=True)
    collector.set_seed(seed)
    try:
        return [b.clone() for b in collector]
    finally:
        collector.shutdown()


def _check_switches_and_independence(per_row):
    full = [ep for row in per_row for ep in row]
    assert len(full) >= 8
    for ep in full:
        assert int((ep[1:] != ep[:-1]).sum()) == 2  # three segments: exactly n - 1 switches
    a, b = torch.cat(per_row[0]), torch.cat(per_row[-1])  # the first and the last (worker, env) row
    n = min(len(a), len(b))
    agreement = float((a[:n] == b[:n]).float().mean())
    assert agreement < 0.9, agreement  # one shared schedule would agree on every step


def test_multisync_workers_draw_independent_reproducible_segments():
    first, again = _collect(MultiSyncCollector), _collect(MultiSyncCollector)
    assert first[0].shape == (2, 2, 2 * STEPS)  # 2 workers x 2 envs
    _check_switches_and_independence([row for b in first for row in episodes(b)])
    for x, y in zip(first, again):  # a fixed seed gives the same draws in every worker
        assert torch.equal(x["relay_source"], y["relay_source"])
    other = _collect(MultiSyncCollector, seed=1)
    assert not all(torch.equal(x["relay_source"], y["relay_source"]) for x, y in zip(first, other))


def test_multiasync_workers_draw_independent_segments():
    batches = _collect(MultiAsyncCollector, batches=4)
    _check_switches_and_independence([row for b in batches for row in episodes(b)])


def test_relays_pickle_and_keep_their_generator_only_in_this_process():
    r = relay(generator=torch.Generator().manual_seed(3))
    expected = torch.rand(4, generator=copy.deepcopy(r.generator))
    for twin in (copy.deepcopy(r), pickle.loads(pickle.dumps(r))):
        assert twin.generator is not None and torch.equal(torch.rand(4, generator=twin.generator), expected)
    state = r.__getstate__()
    state["_owner_pid"] = -1  # as if unpickled in a spawned worker
    worker = RelayPolicy.__new__(RelayPolicy)
    worker.__setstate__(state)
    assert worker.generator is None  # draws from the worker's global RNG, which TorchRL seeds per worker
    s = StepwiseInjectionPolicy(ConstantPolicy(1.0), ConstantPolicy(-1.0), prob=0.5, generator=torch.Generator())
    assert pickle.loads(pickle.dumps(s)).generator is not None


@pytest.mark.parametrize("make", [lambda: relay(), lambda: StepwiseInjectionPolicy(ConstantPolicy(1.0),
                                                                                      ConstantPolicy(-1.0), prob=0.5)])
def test_the_relay_compiles_without_graph_breaks(make):
    policy = make()
    env = make_mock_env(batch_size=(4,), max_steps=STEPS)
    primer = policy.make_tensordict_primer()
    if primer is not None:
        env.append_transform(primer)
    td = env.reset()
    torch.manual_seed(0)
    eager = policy(td.clone())["relay_source"]
    torch.manual_seed(0)
    compiled = torch.compile(policy.forward, fullgraph=True)(td.clone())["relay_source"]
    assert compiled.shape == eager.shape == (4, 1) and set(compiled.flatten().tolist()) <= {0, 1}
