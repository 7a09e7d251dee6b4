"""The IL methods' replay: demonstration rows beside online, union or no second source."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase  # noqa: F401  (TensorDict: the doctests)
from torchrl.data import TensorDictReplayBuffer

from torchrl_sherpa.demos.data import _buffer, demo_buffer
from torchrl_sherpa.relay import ACTOR
from torchrl_sherpa.replay import TrainerReplay

__all__ = ["DemoReplay"]


class DemoReplay(TrainerReplay):
    """The replay of the IL methods: demonstrations (expert rows) beside a second source.

    ``second`` is ``"online"`` (GAIL, AIRL, IQ-Learn, ValueDICE: collected frames go to an
    online buffer, and each batch is ``batch_size // 2`` demo rows + ``batch_size // 2`` online
    rows), ``"union"`` (DemoDICE: half demo rows, half rows of the union of demonstrations and
    ``suboptimal`` data; collected frames are dropped) or ``None`` (BC: the whole batch from the
    demonstrations; collected frames are dropped). Demo rows carry ``relay_source ==
    HEURISTIC``, the others ``ACTOR``: the IL losses read the source as the expert mask.
    Online methods wait until the online buffer holds ``learning_starts`` frames; offline ones
    start at once. Same Trainer hooks as :class:`~torchrl_sherpa.SourceSplitReplayBuffer`.

    Examples:
        >>> demo = _buffer(10); _ = demo.extend(TensorDict({"x": torch.ones(10, 1),
        ...     "relay_source": torch.ones(10, 1, dtype=torch.int64)}, [10]))
        >>> rb = DemoReplay(demo, "online", batch_size=4, capacity=100)
        >>> _ = rb.extend(TensorDict({"x": torch.zeros(6, 1)}, [6]))
        >>> rb.sample()["relay_source"].flatten().tolist()
        [1, 1, 0, 0]
    """

    def __init__(
        self,
        demos: TensorDictReplayBuffer,
        second: str | None,
        batch_size: int,
        *,
        capacity: int = 1_000_000,
        suboptimal: TensorDictReplayBuffer | None = None,
        learning_starts: int = 0,
        keys: list | None = None,
        source_key: str = "relay_source",
    ) -> None:
        if second not in ("online", "union", None):
            raise ValueError(f"second={second!r}: use online, union or None.")
        if batch_size < 2 or batch_size % 2:
            raise ValueError(f"batch_size must be an even integer >= 2, got {batch_size!r}.")
        self.demos, self.second, self.batch_size = demos, second, int(batch_size)
        self.source_key, self.keys = source_key, None if keys is None else list(dict.fromkeys([*keys, source_key]))
        self.learning_starts = int(learning_starts) if second == "online" else 0
        if self.keys is not None:  # once here, not on every sample: the demo rows keep what the loss reads
            self.demos = demo_buffer(demos[:].select(*self.keys, strict=False))
        self.online = _buffer(capacity) if second == "online" else None
        self.union = None
        if second == "union":
            self.union = _buffer(len(demos) + (len(suboptimal) if suboptimal is not None else 0))
            # a copy: the demos' own rows keep their HEURISTIC tag
            self.union.extend(self._select(demos[:]).clone().set(source_key, self._tag(len(demos), ACTOR)))
            if suboptimal is not None and len(suboptimal):
                self.union.extend(self._select(suboptimal[:]))
        self.routed_frames = 0

    def _tag(self, n: int, source: int) -> torch.Tensor:
        return torch.full((n, 1), source, dtype=torch.int64)

    def _select(self, td: TensorDictBase) -> TensorDictBase:
        return td.select(*self.keys, strict=False) if self.keys is not None else td

    def __len__(self) -> int:
        return len(self.demos) + (len(self.online) if self.online is not None else 0)

    def extend(self, batch: TensorDictBase) -> TensorDictBase:
        """Stores a collected batch in the online buffer (online methods only); returns it."""
        mask = batch.get(("collector", "mask"), None)
        flat = (batch[mask] if mask is not None else batch).reshape(-1)
        if self.online is not None and flat.shape[0]:
            flat = self._select(flat).clone(False) if self.keys is not None else flat.clone(False)
            flat.set(self.source_key, self._tag(flat.shape[0], ACTOR).to(flat.device))
            self.online.extend(flat)
        self.routed_frames += flat.shape[0]
        return batch

    def sample(self, batch_size: int | None = None) -> TensorDictBase:
        """Demo rows first, then the second source's (see the class doc)."""
        b = self.batch_size if batch_size is None else int(batch_size)
        if self.second is None:
            return self._select(self.demos.sample(b))
        other = self.online if self.online is not None else self.union
        k = min(b // 2, len(other)) if len(other) else 0
        parts = [self._select(self.demos.sample(b - k))]
        if k:
            parts.append(self._select(other.sample(k)))
        return torch.cat(parts, 0) if len(parts) > 1 else parts[0]

    def _ready_frames(self) -> int:
        # online methods wait for their online rows; offline ones start at once (demos on disk)
        return len(self.online) if self.online is not None else len(self.demos)

    def buffers(self) -> dict[str, TensorDictReplayBuffer]:
        """What a checkpoint dumps: the online buffer (the demos are on disk already)."""
        return {"online": self.online} if self.online is not None else {}

    def sizes(self) -> dict[str, int]:
        out = {"demos": len(self.demos)}
        if self.online is not None:
            out["online"] = len(self.online)
        if self.union is not None:
            out["union"] = len(self.union)
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"routed_frames": self.routed_frames, **({"online": self.online.state_dict()} if self.online else {})}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.routed_frames = int(state_dict["routed_frames"])
        if self.online is not None and "online" in state_dict:
            self.online.load_state_dict(state_dict["online"])



# -- Minari (the Farama dataset format): pip install -e ".[minari]" -------------------------------
