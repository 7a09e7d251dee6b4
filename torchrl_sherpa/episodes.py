"""Holding collected frames back until their episode ends, per env.

Collectors hand out batches of ``frames_per_batch`` frames that cut episodes anywhere. What
needs whole episodes (HER's relabelling reads the episode's future, the Monte-Carlo bound of
:mod:`torchrl_sherpa.returns` its returns) goes through an :class:`EpisodeStager`: it keeps each
env's unfinished episode aside and releases finished episodes, contiguous, in the order they end.
"""

from __future__ import annotations

import torch
from tensordict import NestedKey, TensorDictBase

__all__ = ["EpisodeStager"]


class EpisodeStager:
    """Per env, keeps the unfinished episode of collected batches and releases finished ones.

    :meth:`push` takes a collector batch (``[T]`` or ``[num_envs, T]``, time last;
    ``("collector", "mask")`` honoured) and returns, per env, the frames up to and including
    that env's last ``done`` (one or more whole episodes, contiguous), or nothing. The frames
    after it wait for the next batch. A checkpoint does not hold the waiting frames (at most one
    episode per env): a resumed run drops them, where its envs restart anyway.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> stager = EpisodeStager()
        >>> done = torch.tensor([False, True, False]).view(3, 1)
        >>> batch = TensorDict({"x": torch.arange(3), "next": {"done": done}}, [3])
        >>> [seq["x"].tolist() for seq in stager.push(batch)], stager.pending_frames
        ([[0, 1]], 1)
        >>> [seq["x"].tolist() for seq in stager.push(batch)], stager.pending_frames
        ([[2, 0, 1]], 1)
    """

    def __init__(self, done_key: NestedKey = ("next", "done")) -> None:
        self.done_key = done_key
        self.seen_frames = 0
        self._pending: list[TensorDictBase | None] = []

    @property
    def pending_frames(self) -> int:
        """Frames of unfinished episodes held back."""
        return sum(p.shape[0] for p in self._pending if p is not None)

    def reset(self) -> None:
        """Drops the held-back frames (on resume)."""
        self._pending = []

    def push(self, batch: TensorDictBase) -> list[TensorDictBase]:
        """The finished episodes of ``batch`` (with the frames held back before them), per env."""
        mask = batch.get(("collector", "mask"), None)
        envs = batch if batch.ndim >= 2 else batch.unsqueeze(0)
        envs = envs.reshape(-1, envs.shape[-1])
        if len(self._pending) != envs.shape[0]:
            self._pending = [None] * envs.shape[0]
        if mask is not None:
            mask = mask.reshape(envs.shape)
        finished = []
        for i in range(envs.shape[0]):  # per env: only the episode bookkeeping, not the policy
            seq = envs[i] if mask is None else envs[i][mask[i]]
            if seq.shape[0] == 0:
                continue
            self.seen_frames += seq.shape[0]
            if self._pending[i] is not None:
                seq = torch.cat([self._pending[i], seq], 0)
            ends = seq.get(self.done_key).reshape(seq.shape[0], -1).any(-1).nonzero()
            if ends.numel() == 0:
                self._pending[i] = seq
                continue
            last = int(ends[-1]) + 1
            finished.append(seq[:last])
            self._pending[i] = seq[last:] if last < seq.shape[0] else None
        return finished
