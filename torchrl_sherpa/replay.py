"""D_H / D_RL: two replay buffers routed by source, sampled in equal halves (paper eq. 2-3, 6-8)."""

from __future__ import annotations

from typing import Any, Callable, Sequence

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer, TensorStorage
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.data.replay_buffers.storages import _collate_id

from torchrl_sherpa.counts import is_count
from torchrl_sherpa.episodes import EpisodeStager
from torchrl_sherpa.relay import ACTOR, HEURISTIC

__all__ = ["SourceSplitReplayBuffer", "TrainerReplay", "gather_sample", "make_source_buffers"]


def make_source_buffers(
    capacity: int, device: str | torch.device = "cpu", generator: torch.Generator | None = None
) -> tuple[TensorDictReplayBuffer, TensorDictReplayBuffer]:
    """Two plain uniform :class:`~torchrl.data.TensorDictReplayBuffer` s, D_H and D_RL.

    Examples:
        >>> d_h, d_rl = make_source_buffers(1000)
        >>> len(d_h), len(d_rl)
        (0, 0)
    """
    if not is_count(capacity):
        raise ValueError(f"capacity must be an integer >= 1 (rows per buffer), got {capacity!r}.")
    out = []
    for _ in range(2):
        rb = TensorDictReplayBuffer(
            storage=LazyTensorStorage(int(capacity), device=device),
            sampler=RandomSampler(),
            generator=generator,
        )
        out.append(rb)
    return out[0], out[1]


def _plain_tensordict(td: TensorDictBase) -> bool:
    """Every entry a tensor or a nested ``TensorDict`` with leaves and the same single batch
    dimension, no dim names: what a batch rebuilt from its leaves reproduces exactly."""
    if td.batch_dims != 1 or td._has_names():
        return False
    for value in td.values():
        if isinstance(value, torch.Tensor) and not isinstance(value, TensorDictBase):
            continue
        if type(value) is not TensorDict or not value.keys() or not _plain_tensordict(value):
            return False  # text/object entries, lazy stacks, extra batch dims, empty sub-tensordicts
    return True


def _gatherable(buffer: TensorDictReplayBuffer) -> bool:
    """Whether :func:`gather_sample` can read ``buffer`` directly and give what its ``sample``
    gives: a one-dimensional tensor storage of a plain TensorDict (:func:`_plain_tensordict`),
    TorchRL's uniform sampler and default collate, and nothing ``sample`` adds around the draw
    (a transform, a sample unit, prefetch, pinned memory, generation tracking, a pending
    asynchronous write, a shut-down service)."""
    storage = getattr(buffer, "_storage", None)
    transform = getattr(buffer, "_transform", None)
    return (
        type(buffer) is TensorDictReplayBuffer
        and isinstance(storage, TensorStorage)
        and storage.initialized
        and storage.ndim == 1
        and isinstance(storage._storage, TensorDictBase)
        and _plain_tensordict(storage._storage)
        and type(getattr(buffer, "_sampler", None)) is RandomSampler
        and getattr(buffer, "_collate_fn", None) is _collate_id
        and getattr(buffer, "_sample_unit", None) is None
        and not getattr(buffer, "_prefetch", False)
        and not getattr(buffer, "_pin_memory", False)
        and not getattr(getattr(buffer, "_writer", None), "tracks_generations", False)
        and getattr(buffer, "_sample_dependency", None) is None
        and not getattr(buffer, "_service_shutdown", False)
        and (transform is None or len(transform) == 0)
    )


def gather_sample(parts: Sequence[tuple[TensorDictReplayBuffer, int]]) -> TensorDictBase | None:
    """One batch of ``k`` uniform draws from each ``(buffer, k)``, in order, written straight into
    the batch's tensors: one ``index_select`` per entry and part into its rows of a preallocated
    tensor, so no part is built on its own and no ``torch.cat`` copies them (B/2 + B/2 without a
    copy). The indices come from each buffer's own sampler and generator, so the batch is the one
    ``torch.cat([buffer.sample(k) for buffer, k in parts])`` gives, with ``"index"`` the
    concatenated storage indices as there, and each buffer's sample counters move as its
    ``sample`` moves them. Returns ``None`` when a buffer is not one it can read that way
    (:func:`_gatherable`: a plain TensorDict tensor storage, TorchRL's ``RandomSampler``, nothing
    added around the draw), or the parts' entries, dtypes or devices differ: the caller then
    samples each buffer and concatenates.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> a, b = make_source_buffers(10)
        >>> _ = a.extend(TensorDict({"x": torch.zeros(4, 2)}, [4]))
        >>> _ = b.extend(TensorDict({"x": torch.ones(4, 2)}, [4]))
        >>> gather_sample([(a, 2), (b, 3)])["x"][:, 0].tolist()
        [0.0, 0.0, 1.0, 1.0, 1.0]
    """
    parts = [(buffer, int(k)) for buffer, k in parts if k > 0]
    if not parts or not all(_gatherable(buffer) for buffer, _ in parts):
        return None
    # each part's leaves, read once: the same entries, dtypes, trailing shapes and devices in every part
    leaves = [dict(buffer._storage._storage.items(True, True)) for buffer, _ in parts]
    first = leaves[0]
    for other in leaves[1:]:
        if other.keys() != first.keys() or any(
            (t.dtype, t.shape[1:], t.device) != (first[key].dtype, first[key].shape[1:], first[key].device)
            for key, t in other.items()
        ):
            return None
    indices = []
    for buffer, k in parts:
        index, _ = buffer._sampler.sample(buffer._storage, k)
        indices.append(index)
        if hasattr(buffer, "_sample_call_count_value"):  # the counters ReplayBuffer.sample moves
            buffer._increment_counter("_sample_call_count_value", 1)
            buffer._increment_counter("_sampled_item_count_value", k)
    total = sum(k for _, k in parts)
    batch = TensorDict(batch_size=[total], device=parts[0][0]._storage._storage.device)
    for key, tensor in first.items():
        dest = torch.empty((total, *tensor.shape[1:]), dtype=tensor.dtype, device=tensor.device)
        start = 0
        for part, index, (_, k) in zip(leaves, indices, parts):
            torch.index_select(part[key], 0, index.to(tensor.device), out=dest[start : start + k])
            start += k
        batch.set(key, dest)
    batch.set("index", torch.cat([index.to(batch.device or index.device) for index in indices]))
    return batch


class TrainerReplay:
    """How the package's replays join a :class:`~torchrl.trainers.Trainer`: collected batches go
    to ``extend`` (``batch_process``), each update takes ``sample()`` (``process_optim_batch``).
    Until :meth:`_ready_frames` reaches ``learning_starts`` (at least 1) an update raises
    ``StopIteration``, on which the Trainer ends the batch's optimisation loop (a ``None`` would
    make it train on the raw collected batch instead). Subclasses define ``extend``, ``sample``
    and ``learning_starts``."""

    learning_starts: int = 0

    def _ready_frames(self) -> int:
        """The frames that count toward ``learning_starts`` (all the stored ones by default)."""
        return len(self)

    def _trainer_sample(self, batch: TensorDictBase | None) -> TensorDictBase:
        if self._ready_frames() < max(self.learning_starts, 1):
            raise StopIteration
        return self.sample()

    def register(self, trainer, name: str = "replay_buffer") -> None:
        """Hooks into a :class:`~torchrl.trainers.Trainer`: store collected batches, sample updates."""
        trainer.register_op("batch_process", self.extend)
        trainer.register_op("process_optim_batch", self._trainer_sample)
        trainer.register_module(name, self)


class SourceSplitReplayBuffer(TrainerReplay):
    """Routes transitions to D_H or D_RL by their ``"relay_source"`` and samples balanced batches.

    * :meth:`extend` takes a collector batch (any shape; ``("collector", "mask")`` honoured),
      flattens it and sends each transition to D_H when its source is
      :data:`~torchrl_sherpa.relay.HEURISTIC`, to D_RL otherwise.
    * Frames collected before the policy is ever called (a collector's ``init_random_frames``,
      during which TorchRL zero-fills or leaves stale policy keys) are random exploration, not
      heuristic experience: the first ``init_random_frames`` routed frames go to D_RL whatever
      their ``relay_source`` says, and their ``relay_source`` is rewritten to ``ACTOR``.
    * :meth:`sample` returns ``batch_size`` transitions, exactly ``batch_size // 2`` from each
      buffer (eq. 6-8). ``batch_size`` must be even. **Rule while a buffer is short:** a buffer
      holding ``n < batch_size // 2`` transitions contributes ``n`` samples and the other
      buffer fills the rest; an empty buffer contributes nothing; when both are short (fewer
      than ``batch_size`` stored in all) the split is proportional to their sizes. Sampling within each buffer
      is uniform with replacement (TorchRL's :class:`~torchrl.data.RandomSampler`).

    It plugs into a :class:`~torchrl.trainers.Trainer` with :meth:`register` (``batch_process``
    to extend, ``process_optim_batch`` to sample; before ``learning_starts`` stored frames the
    sample hook raises ``StopIteration``, which makes the Trainer skip the update).

    Args:
        heuristic_buffer: D_H.
        actor_buffer: D_RL.
        batch_size: transitions per update (even).

    Keyword Args:
        source_key: where the relay wrote the source.
        init_random_frames: frames of the collector's random warm-up to route to D_RL.
        learning_starts: stored transitions (both buffers together) before the first sample
            the Trainer hook hands out.
        episode_fn: when given, frames wait until their episode ends
            (:class:`~torchrl_sherpa.episodes.EpisodeStager`) and each finished sequence goes
            through ``episode_fn`` before it is routed (the Monte-Carlo bound,
            :class:`~torchrl_sherpa.returns.SegmentReturns`, writes its returns this way).
        keys: the entries to store (``source_key`` is always kept); ``None`` stores every
            entry of the collected batch. The recipe stores what the loss reads
            (``loss.in_keys``): 7 of the ~32 entries of a Fetch transition, which halves the
            cost of :meth:`sample` and the buffers' memory.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rb = SourceSplitReplayBuffer(*make_source_buffers(100), batch_size=4)
        >>> batch = TensorDict({"obs": torch.arange(6.).unsqueeze(-1),
        ...                     "relay_source": torch.tensor([[0], [1], [0], [1], [1], [0]])}, [6])
        >>> _ = rb.extend(batch)
        >>> len(rb.heuristic_buffer), len(rb.actor_buffer)
        (3, 3)
        >>> rb.sample()["relay_source"].flatten().tolist()
        [1, 1, 0, 0]
    """

    def __init__(
        self,
        heuristic_buffer: TensorDictReplayBuffer,
        actor_buffer: TensorDictReplayBuffer,
        batch_size: int,
        *,
        source_key="relay_source",
        init_random_frames: int = 0,
        learning_starts: int = 0,
        keys: Sequence[NestedKey] | None = None,
        episode_fn: Callable[[TensorDictBase], TensorDictBase] | None = None,
    ) -> None:
        self.episode_fn = episode_fn
        self.stager = EpisodeStager() if episode_fn is not None else None
        self.heuristic_buffer = heuristic_buffer
        self.actor_buffer = actor_buffer
        self.batch_size = self._check_batch_size(batch_size)
        self.source_key = source_key
        self.init_random_frames = int(init_random_frames)
        self.learning_starts = int(learning_starts)
        self.routed_frames = 0
        self.keys = None if keys is None else list(dict.fromkeys([*keys, source_key]))

    @staticmethod
    def _check_batch_size(batch_size: int) -> int:
        if not is_count(batch_size, 2):
            raise ValueError(f"batch_size must be an integer >= 2, got {batch_size!r}.")
        if batch_size % 2:
            raise ValueError(
                f"The balanced sampler takes batch_size/2 from D_H and D_RL each: batch_size must be "
                f"even, got {batch_size}. Use {batch_size - 1} or {batch_size + 1}."
            )
        return batch_size

    def __len__(self) -> int:
        return len(self.heuristic_buffer) + len(self.actor_buffer)

    def extend(self, batch: TensorDictBase) -> TensorDictBase:
        """Routes a collected batch into the two buffers (with ``episode_fn``: its finished
        episodes); returns the batch unchanged."""
        if self.stager is None:
            self._route(batch)
        else:
            for seq in self.stager.push(batch):
                self._route(self.episode_fn(seq))
        return batch

    @property
    def pending_frames(self) -> int:
        """Frames waiting for their episode to end (0 without ``episode_fn``)."""
        return 0 if self.stager is None else self.stager.pending_frames

    def _route(self, batch: TensorDictBase) -> None:
        flat = batch
        mask = batch.get(("collector", "mask"), None)
        if mask is not None:
            flat = batch[mask]
        flat = flat.reshape(-1)
        n = flat.shape[0]
        if n == 0:
            return
        source = flat.get(self.source_key, None)
        random_rows = torch.zeros(n, dtype=torch.bool)
        left = self.init_random_frames - self.routed_frames
        if left > 0:
            random_rows[: min(left, n)] = True
        if source is None:
            if not bool(random_rows.all()):
                raise KeyError(
                    f"Collected data has no {self.source_key!r} entry: collect with a RelayPolicy "
                    "(or StepwiseInjectionPolicy) so each transition says who acted."
                )
            source = torch.full((n, 1), ACTOR, dtype=torch.int64)
        source = source.reshape(n, -1)[:, :1].to(torch.int64).cpu()
        source = torch.where(random_rows.unsqueeze(-1), torch.full_like(source, ACTOR), source)
        if self.keys is not None:
            missing = [k for k in self.keys if k != self.source_key and k not in flat.keys(True)]
            if missing:
                raise KeyError(f"Collected data lacks {missing}, which the replay buffers are to store.")
            flat = flat.select(*self.keys, strict=False)  # a new tensordict: safe to set on
        else:
            flat = flat.clone(False)
        flat.set(self.source_key, source.to(flat.device) if flat.device is not None else source)
        is_h = (source == HEURISTIC).squeeze(-1)
        if bool(is_h.any()):
            self.heuristic_buffer.extend(flat[is_h.to(flat.device) if flat.device else is_h])
        if bool((~is_h).any()):
            self.actor_buffer.extend(flat[(~is_h).to(flat.device) if flat.device else ~is_h])
        self.routed_frames += n

    def buffers(self) -> dict[str, TensorDictReplayBuffer]:
        """The replay buffers a checkpoint dumps, by name."""
        return {"d_h": self.heuristic_buffer, "d_rl": self.actor_buffer}

    def sizes(self) -> dict[str, int]:
        """How many transitions each buffer holds."""
        return {"d_h": len(self.heuristic_buffer), "d_rl": len(self.actor_buffer)}

    def split_sizes(self, batch_size: int | None = None) -> tuple[int, int]:
        """How many samples D_H and D_RL give for ``batch_size`` under the shortfall rule."""
        b = self.batch_size if batch_size is None else self._check_batch_size(batch_size)
        half = b // 2
        n_h, n_rl = len(self.heuristic_buffer), len(self.actor_buffer)
        if n_h + n_rl == 0:
            raise RuntimeError("Both replay buffers are empty: nothing to sample.")
        if n_h < half and n_rl < half:
            # both short (only while fewer than batch_size transitions are stored): in
            # proportion to their sizes, i.e. uniform over the union
            k_h = round(b * n_h / (n_h + n_rl))
            return k_h, b - k_h
        if n_h < half:
            return n_h, b - n_h
        if n_rl < half:
            return b - n_rl, n_rl
        return half, half

    def sample(self, batch_size: int | None = None) -> TensorDictBase:
        """A batch with ``batch_size // 2`` transitions from each buffer (D_H first), gathered
        straight into one batch (:func:`gather_sample`) where the buffers allow it."""
        k_h, k_rl = self.split_sizes(batch_size)
        batch = gather_sample([(self.heuristic_buffer, k_h), (self.actor_buffer, k_rl)])
        if batch is not None:
            return batch
        parts = []
        if k_h:
            parts.append(self.heuristic_buffer.sample(k_h))
        if k_rl:
            parts.append(self.actor_buffer.sample(k_rl))
        if len(parts) == 1:
            return parts[0]
        return torch.cat(parts, 0)

    def state_dict(self) -> dict[str, Any]:
        return {
            "heuristic_buffer": self.heuristic_buffer.state_dict(),
            "actor_buffer": self.actor_buffer.state_dict(),
            "routed_frames": self.routed_frames,
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.heuristic_buffer.load_state_dict(state_dict["heuristic_buffer"])
        self.actor_buffer.load_state_dict(state_dict["actor_buffer"])
        self.routed_frames = int(state_dict["routed_frames"])
        if self.stager is not None:
            self.stager.reset()
