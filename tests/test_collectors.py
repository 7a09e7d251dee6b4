"""Relays in every TorchRL collector (multi-process, asynchronous, Ray): pickling, workers seeded apart, compiled."""

import copy
import os
import pickle
import sys

import pytest
import torch
from torchrl.collectors import MultiAsyncCollector, MultiSyncCollector

from mocks import ConstantPolicy, make_mock_env
from torchrl_sherpa.injection import StepwiseInjectionPolicy
from torchrl_sherpa.relay import RelayPolicy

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


class _Bias(torch.nn.Module):
    """An actor whose every action is its bias: which weights acted can be read off the actions.
    ``buffer=True``: the bias is a running normaliser's mean (a buffer, as
    ``network.obs_norm_running`` updates it in place), not a parameter."""

    def __init__(self, buffer: bool = False):
        super().__init__()
        from torchrl_sherpa.normalization import RunningNorm

        self.norm = RunningNorm(3) if buffer else None
        self.p = None if buffer else torch.nn.Parameter(torch.zeros(3))

    @property
    def b(self) -> torch.Tensor:
        return self.norm.mean if self.norm is not None else self.p

    def forward(self, obs):
        return torch.zeros(*obs.shape[:-1], 3) + self.b


def _async_batches(seed, step=0.0, batches=6, buffer=False):
    from tensordict.nn import TensorDictModule

    from torchrl_sherpa.training.collection import make_collector

    bias = _Bias(buffer)
    actor = TensorDictModule(bias, ["observation"], ["action"])
    policy = RelayPolicy(actor, ConstantPolicy(-1.0), 2, max_episode_steps=STEPS)
    collector = make_collector(env_fn(), policy, 2 * STEPS, 2 * STEPS * batches, create_env_fn=env_fn, seed=seed)
    out = []
    try:
        for i, batch in enumerate(collector):
            out.append(batch.clone())
            with torch.no_grad():  # the learner's update, in place: the worker must follow it
                bias.b.fill_(step * (i + 1))
    finally:
        collector.shutdown()
    return out


def _check_lag(batches):
    for i, batch in enumerate(batches):
        acted = batch["relay_source"].squeeze(-1) == 0
        # batch i is collected while the learner updates on batch i - 1: with the weights it
        # had after batch i - 2 (0.1 * (i - 1)), one version for the whole batch
        expected = torch.full_like(batch["action"][acted][:, 0], 0.1 * max(i - 1, 0))
        torch.testing.assert_close(batch["action"][acted][:, 0], expected)


def test_async_collector_runs_the_relay_in_a_worker_that_follows_the_learners_weights():
    batches = _async_batches(seed=0, step=0.1)
    assert len(batches) == 6 and batches[0].shape == (2, STEPS)
    _check_lag(batches)
    full = [ep for b in batches for row in episodes(b) for ep in row]
    assert len(full) == 12  # 6 batches x 2 envs, one whole episode each
    for ep in full:
        assert int((ep[1:] != ep[:-1]).sum()) == 1  # two segments: exactly one switch
    # the draws come from the worker's RNG, seeded by the run: the same for a seed, not across
    again, other = _async_batches(seed=0), _async_batches(seed=1)
    assert all(torch.equal(x["relay_source"], y["relay_source"]) for x, y in zip(batches, again))
    assert not all(torch.equal(x["relay_source"], y["relay_source"]) for x, y in zip(batches, other))


def test_async_worker_follows_the_learners_running_normaliser():
    # network.obs_norm_running updates the normaliser's buffers in place in the learner: the
    # worker takes them with the weights, with the same one-batch lag
    _check_lag(_async_batches(seed=0, step=0.1, buffer=True))


def test_ray_collector_workers_draw_independent_reproducible_segments(monkeypatch):
    ray = pytest.importorskip("ray")  # the test extra installs it (hydra-ray-launcher)
    from torchrl.collectors.distributed import RayCollector

    from torchrl_sherpa.collectors import SeedingCollector

    def collect(seed):
        collector = RayCollector([env_fn, env_fn], relay(), collector_class=SeedingCollector, sync=True,
                                 frames_per_batch=4 * STEPS * 2, total_frames=4 * STEPS * 2 * 2,
                                 collector_kwargs={"auto_register_policy_transforms": True})
        collector.set_seed(seed)
        try:
            return [b.clone() for b in collector]
        finally:
            collector.shutdown()

    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(sys.path))  # the workers import this module
    if ray.is_initialized():
        ray.shutdown()
    # Ray runs its workers at niceness 15: beside busy test workers they would barely start
    ray.init(num_cpus=2, include_dashboard=False, _system_config={"worker_niceness": 0})
    try:
        first, again, other = collect(0), collect(0), collect(1)
    finally:
        ray.shutdown()
    rows = [row for b in first for row in episodes(b)]
    assert len(rows) >= 4  # 2 workers x 2 envs
    _check_switches_and_independence(rows)
    # reproducible from the seed (a plain remote Collector seeds its envs only: its relays draw
    # from an RNG each Ray worker seeds at random, so no two runs agree; ray 2.61, torchrl 0.15)
    for x, y in zip(first, again):
        assert torch.equal(x["relay_source"], y["relay_source"])
    assert not all(torch.equal(x["relay_source"], y["relay_source"]) for x, y in zip(first, other))
