"""D_H / D_RL routing and the balanced sampler (eq. 2-3, 6-8)."""

import pytest
import torch
from mocks import ConstantPolicy, make_mock_env
from tensordict import TensorDict
from torchrl.collectors import Collector

from torchrl_sherpa import HEURISTIC, RelayPolicy, SourceSplitReplayBuffer, make_source_buffers


def batch_of(sources):
    src = torch.as_tensor(sources).reshape(-1, 1)
    n = src.shape[0]
    return TensorDict({"obs": torch.arange(n).float().unsqueeze(-1), "relay_source": src}, [n])


def make_rb(batch_size=8, **kw):
    return SourceSplitReplayBuffer(*make_source_buffers(10_000, generator=torch.Generator().manual_seed(0)), batch_size, **kw)


def test_routing_by_source():
    rb = make_rb()
    src = torch.randint(0, 2, (200,), generator=torch.Generator().manual_seed(1))
    rb.extend(batch_of(src))
    assert len(rb.heuristic_buffer) == int(src.sum())
    assert len(rb.actor_buffer) == 200 - int(src.sum())
    h = rb.heuristic_buffer[:]
    a = rb.actor_buffer[:]
    assert bool((h["relay_source"] == HEURISTIC).all()) and bool((a["relay_source"] == 0).all())
    # the transitions themselves went where their source said
    assert set(h["obs"].flatten().long().tolist()) == set(src.nonzero().flatten().tolist())


def test_collector_batch_with_mask_and_time_dim():
    rb = make_rb()
    td = batch_of([1, 0, 1, 0, 1, 1]).reshape(2, 3)
    td["collector", "mask"] = torch.tensor([[True, True, False], [True, True, True]])
    rb.extend(td)
    assert len(rb) == 5
    assert len(rb.heuristic_buffer) == 3  # row 0 col 2 was masked out


@pytest.mark.parametrize("batch", [2, 64, 512])
def test_exact_split(batch):
    rb = make_rb(batch)
    rb.extend(batch_of([0] * 1000 + [1] * 300))
    s = rb.sample()
    assert s.shape == (batch,)
    assert int((s["relay_source"] == HEURISTIC).sum()) == batch // 2


@pytest.mark.parametrize("batch", [1, 3, 511])
def test_odd_batch_is_refused(batch):
    with pytest.raises(ValueError, match="even|>= 2"):
        make_rb(batch)


def test_shortfall_rule():
    rb = make_rb(8)
    rb.extend(batch_of([0] * 100 + [1] * 3))
    assert rb.split_sizes() == (3, 5)
    s = rb.sample()
    assert int((s["relay_source"] == HEURISTIC).sum()) == 3
    rb2 = make_rb(8)
    rb2.extend(batch_of([0] * 100))
    assert rb2.split_sizes() == (0, 8)
    assert int((rb2.sample()["relay_source"] == HEURISTIC).sum()) == 0
    rb3 = make_rb(8)
    rb3.extend(batch_of([1] * 2 + [0] * 1))
    assert rb3.split_sizes() == (5, 3)  # both short: proportional to 2:1
    with pytest.raises(RuntimeError, match="empty"):
        make_rb(8).sample()


def test_missing_source_key_is_an_error():
    rb = make_rb()
    with pytest.raises(KeyError, match="relay_source"):
        rb.extend(TensorDict({"obs": torch.zeros(4, 1)}, [4]))


def test_init_random_frames_go_to_d_rl_even_with_stale_sources():
    """A TorchRL collector does not call the policy during init_random_frames."""
    relay = RelayPolicy(ConstantPolicy(-0.5), ConstantPolicy(0.5), 2, 50, generator=torch.Generator().manual_seed(0))
    env = make_mock_env((2,), max_steps=50)
    col = Collector(
        env, relay, frames_per_batch=20, total_frames=200, init_random_frames=40,
        auto_register_policy_transforms=True,
    )
    rb = make_rb(init_random_frames=40)
    first = True
    for b in col:
        if first:
            # poison the random-phase batch with heuristic tags: they must not be trusted
            b["relay_source"] = torch.ones_like(b["relay_source"])
            first = False
        rb.extend(b)
    col.shutdown()
    assert rb.routed_frames == 200
    d_rl = rb.actor_buffer[:]
    # the 40 random frames are all in D_RL, tagged as actor
    assert len(rb.actor_buffer) >= 40
    assert len(rb) == 200
    # past the random phase, the relay's tags are trusted: heuristic steps exist and have + actions
    h = rb.heuristic_buffer[:]
    assert len(h) > 0 and bool((h["action"] > 0).all())
    assert bool((d_rl["relay_source"] == 0).all())


def test_trainer_hook_waits_for_learning_starts():
    rb = make_rb(4, learning_starts=10)
    rb.extend(batch_of([0, 1] * 4))
    with pytest.raises(StopIteration):
        rb._trainer_sample(None)
    rb.extend(batch_of([0, 1]))
    assert rb._trainer_sample(None).shape == (4,)


def test_state_dict_roundtrip():
    rb = make_rb()
    rb.extend(batch_of([0, 1, 1]))
    rb2 = make_rb()
    rb2.extend(batch_of([0]))
    rb2.load_state_dict(rb.state_dict())
    assert len(rb2.heuristic_buffer) == 2 and len(rb2.actor_buffer) == 1 and rb2.routed_frames == 3


def stored(td):
    """The entries a buffer holds, less the ``"index"`` TorchRL's buffer writes itself."""
    return set(td.keys(True, True)) - {"index"}


def test_stored_keys_are_the_loss_keys_plus_the_source():
    rb = make_rb(keys=["obs", ("next", "obs")])
    td = batch_of([1, 0, 1, 0])
    td["extra"] = torch.zeros(4, 5)
    td["next", "obs"] = td["obs"] + 1
    td["next", "junk"] = torch.zeros(4, 2)
    rb.extend(td)
    for buf in (rb.heuristic_buffer, rb.actor_buffer):
        assert stored(buf[:]) == {"obs", ("next", "obs"), "relay_source"}
    assert stored(rb.sample(4)) == {"obs", ("next", "obs"), "relay_source"}
    with pytest.raises(KeyError, match="lacks"):
        make_rb(keys=["obs", "action"]).extend(td)


def test_the_recipe_stores_what_the_loss_reads(tmp_path):
    from test_training import TINY, cfg_with

    from torchrl_sherpa.training import build_run

    run = build_run(cfg_with(*TINY, "collector.total_frames=120"), tmp_path / "loss")
    run.trainer.train()
    want = {k if isinstance(k, str) else tuple(k) for k in run.loss.in_keys} | {"relay_source"}
    for buf in run.replay.buffers().values():
        assert stored(buf[:]) == want
    assert len(want) == 7
    run_all = build_run(cfg_with(*TINY, "collector.total_frames=120", "replay_buffer.store=all"), tmp_path / "all")
    run_all.trainer.train()
    assert len(stored(run_all.replay.actor_buffer[:])) > 20
    with pytest.raises(ValueError, match="replay_buffer.store"):
        build_run(cfg_with(*TINY, "replay_buffer.store=some"), tmp_path / "bad")


def _nested_batch(n, source, offset=0.0):
    return TensorDict({
        "observation": torch.arange(n).float().unsqueeze(-1).expand(n, 3) + offset,
        "action": torch.randn(n, 2, generator=torch.Generator().manual_seed(n)),
        "relay_source": torch.full((n, 1), source),
        "next": {"observation": torch.arange(n).float().unsqueeze(-1).expand(n, 3) + offset + 1,
                 "done": torch.arange(n).unsqueeze(-1) % 7 == 0},
    }, [n])


@pytest.mark.parametrize("k", [(256, 256), (3, 61), (0, 8)])
def test_gathered_sample_is_the_concatenation_of_each_buffers_sample(k):
    """The direct gather (B/2 + B/2 written into one batch, no cat) draws the same indices from
    the same generators as sampling each buffer and concatenating, so the batches are equal."""
    from torchrl_sherpa.replay import gather_sample

    def filled():
        rb = make_rb(512)
        rb.heuristic_buffer.extend(_nested_batch(300, HEURISTIC))
        rb.actor_buffer.extend(_nested_batch(200, 0, offset=1000.0))
        return rb

    fast, ref = filled(), filled()
    got = gather_sample([(fast.heuristic_buffer, k[0]), (fast.actor_buffer, k[1])])
    parts = [buf.sample(n) for buf, n in ((ref.heuristic_buffer, k[0]), (ref.actor_buffer, k[1])) if n]
    want = torch.cat(parts, 0) if len(parts) > 1 else parts[0]
    assert got is not None and got.batch_size == want.batch_size == torch.Size([sum(k)])
    assert set(got.keys(True, True)) == set(want.keys(True, True))
    for key in want.keys(True, True):
        assert got.get(key).dtype == want.get(key).dtype
        assert torch.equal(got.get(key), want.get(key)), key
    # D_H rows first, then D_RL's
    assert got["relay_source"].flatten().tolist() == [HEURISTIC] * k[0] + [0] * k[1]
    # the trainer's sample takes this path and still splits exactly
    rb = filled()
    s = rb.sample()
    assert rb.split_sizes() == (312, 200)  # D_RL holds 200 < 256: D_H fills the rest
    assert int((s["relay_source"] == HEURISTIC).sum()) == 312


def test_the_trainers_sample_takes_the_gather(monkeypatch):
    import torchrl_sherpa.replay as replay

    calls = []
    real = replay.gather_sample
    monkeypatch.setattr(replay, "gather_sample", lambda parts: calls.append(parts) or real(parts))
    rb = make_rb(8)
    rb.heuristic_buffer.extend(_nested_batch(10, HEURISTIC))
    rb.actor_buffer.extend(_nested_batch(10, 0))
    s = rb.sample()
    assert len(calls) == 1 and s.batch_size == torch.Size([8])
    # the buffers' own sample counters move as their sample() moves them
    assert rb.heuristic_buffer._sampled_item_count_value == 4 and rb.actor_buffer._sample_call_count_value == 1


def _shifted(buffers):
    from torchrl.envs import Transform

    class Shift(Transform):
        def forward(self, td):
            td.set("observation", td.get("observation") + 100.0)
            return td

    buffers[1].append_transform(Shift())


FALLBACKS = {
    "sample transform": dict(post=_shifted),
    "nested tensordict with two batch dims": dict(extra=lambda td: td.set("pair", TensorDict({"z": torch.zeros(td.shape[0], 2, 1)}, [td.shape[0], 2]))),
    "text entry": dict(extra=lambda td: td.set_non_tensor("tag", "x")),
    "sampler without replacement": dict(kwargs=dict(sampler="without")),
    "prefetch": dict(kwargs=dict(prefetch=2)),
    "generation-tracking writer": dict(kwargs=dict(writer="generations")),
}


@pytest.mark.parametrize("case", sorted(FALLBACKS))
def test_gathered_sample_falls_back_where_it_cannot_give_torchrls_sample(case):
    """Where a buffer's own ``sample`` adds to or reshapes what a leaf gather would give, the
    gather declines and the split sample is TorchRL's, concatenated (same as the twin built the same way)."""
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.data.replay_buffers.writers import TensorDictRoundRobinWriter

    from torchrl_sherpa.replay import gather_sample

    spec = FALLBACKS[case]

    def buffers():
        kw = dict(spec.get("kwargs", {}))
        out = []
        for _ in range(2):
            k = dict(storage=LazyTensorStorage(100), generator=torch.Generator().manual_seed(0), batch_size=None)
            if kw.get("sampler") == "without":
                k["sampler"] = SamplerWithoutReplacement()
            if kw.get("writer") == "generations":
                k["writer"] = TensorDictRoundRobinWriter(track_generations=True)
            if "prefetch" in kw:  # prefetching needs the batch size up front
                k.update(prefetch=kw["prefetch"], batch_size=4)
            out.append(TensorDictReplayBuffer(**k))
        for b, (n, src) in zip(out, ((10, HEURISTIC), (10, 0))):
            td = _nested_batch(n, src)
            if "extra" in spec:
                spec["extra"](td)
            b.extend(td)
        if "post" in spec:
            spec["post"](out)
        return out

    h, a = buffers()
    assert gather_sample([(h, 4), (a, 4)]) is None
    got = SourceSplitReplayBuffer(*buffers(), batch_size=8).sample()
    h2, a2 = buffers()
    want = torch.cat([h2.sample(4), a2.sample(4)], 0)
    assert set(got.keys(True)) == set(want.keys(True))
    for key in want.keys(True, True):
        assert torch.equal(got.get(key), want.get(key)), key


@pytest.mark.parametrize("capacity", [0, -5, 1.5, True])
def test_make_source_buffers_refuses_a_capacity_that_holds_nothing(capacity):
    # 0 was accepted, to fail at the first extend with "RuntimeError: ZeroDivisionError"
    with pytest.raises(ValueError, match=rf"capacity must be an integer >= 1 \(rows per buffer\), got {capacity!r}\."):
        make_source_buffers(capacity)
