"""Step-wise heuristic injection (HERPA, RLingua): at each step the heuristic acts with probability ``p``.

:class:`StepwiseInjectionPolicy` is a :class:`~torchrl_sherpa.mixing.MixingPolicy` (it writes
``"relay_source"`` on every step, as SHERPA's :class:`~torchrl_sherpa.relay.RelayPolicy` does);
``p`` may follow a schedule such as RLingua's :class:`LinearDecay`.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from typing import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_sherpa.mixing import MixingPolicy

__all__ = ["LinearDecay", "StepwiseInjectionPolicy"]

log = logging.getLogger(__name__)


class StepwiseInjectionPolicy(MixingPolicy):
    """Step-wise heuristic injection (HERPA, RLingua): the heuristic acts with probability ``p``.

    Each step and each env independently draws a Bernoulli(``p``); ``p`` is a float or a
    callable of the number of frames seen so far (see :meth:`step`), for RLingua's decaying
    schedule. Under deterministic exploration only the actor acts. The current probability is
    the buffer ``p``: a collector's worker takes it with the weights, so a schedule stepped in
    the learner reaches an asynchronous worker too.

    Args:
        actor: the learned policy.
        heuristic: the rule-based policy.
        prob: injection probability, a float in [0, 1] or ``Callable[[int], float]`` of frames.

    Keyword Args:
        generator: a :class:`torch.Generator` for the draws (``None``: the global RNG).

    Examples:
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> from torchrl_sherpa.envs import make_env
        >>> h = make_heuristic("FetchReach-v4")
        >>> pol = StepwiseInjectionPolicy(h, h, prob=0.5)
        >>> td = make_env("FetchReach-v4", num_envs=2, seed=0).rollout(10, pol)
        >>> set(td["relay_source"].unique().tolist()) <= {0, 1}
        True
    """

    def __init__(
        self,
        actor: TensorDictModuleBase,
        heuristic: TensorDictModuleBase,
        prob: float | Callable[[int], float] = 0.5,
        *,
        generator: torch.Generator | None = None,
        action_key="action",
        source_key="relay_source",
        is_init_key="is_init",
    ) -> None:
        super().__init__(actor, heuristic, action_key=action_key, source_key=source_key, is_init_key=is_init_key,
                         generator=generator)
        # the current probability as a tensor: it follows the module's device and, being one of
        # its buffers, the weights a collector's worker takes from the learner (an asynchronous
        # worker never calls :meth:`step`; it reads the learner's schedule through this buffer)
        self.register_buffer("p", torch.zeros((), device=self.nonfinite_steps.device), persistent=False)
        self._frames = 0
        self.prob = prob

    @property
    def prob(self) -> float | Callable[[int], float]:
        """The injection probability: a float or a schedule of the frames seen (see :meth:`step`)."""
        return self._prob

    @prob.setter
    def prob(self, prob: float | Callable[[int], float]) -> None:
        if not callable(prob) and not (0.0 <= float(prob) <= 1.0):
            raise ValueError(f"prob must be within [0, 1], got {prob!r}.")
        self._prob = prob
        self._refresh()

    @property
    def frames(self) -> int:
        """Frames seen so far (the schedule's argument)."""
        return self._frames

    @frames.setter
    def frames(self, frames: int) -> None:
        self._frames = int(frames)
        self._refresh()

    def _refresh(self) -> None:
        self.p.fill_(self.current_prob())

    def current_prob(self) -> float:
        """The injection probability at the current frame count."""
        p = self.prob(self.frames) if callable(self.prob) else self.prob
        return float(min(max(p, 0.0), 1.0))

    def step(self, frames: int) -> None:
        """Advances the schedule by ``frames`` collected frames (call once per collected batch)."""
        self.frames += int(frames)

    # the schedule travels with the state dict too: a run extended past its budget
    # (``collector.total_frames``, from which RLingua's decay length is built) keeps the
    # schedule it trained with instead of starting a new decay
    def get_extra_state(self):
        prob = self.prob if not callable(self.prob) else asdict(self.prob) if isinstance(self.prob, LinearDecay) else None
        return {**super().get_extra_state(), "frames": self.frames, "prob": prob}

    def set_extra_state(self, state) -> None:
        super().set_extra_state(state)
        if state and "frames" in state:
            self.frames = int(state["frames"])
        saved = (state or {}).get("prob")
        if saved is None:  # an older checkpoint, or a schedule of the user's own (not saved)
            return
        prob = LinearDecay(**saved) if isinstance(saved, dict) else float(saved)
        if prob != self.prob:
            log.info("StepwiseInjectionPolicy: injection schedule %s from the state dict (was %s)", prob, self.prob)
        self.prob = prob

    def _source(self, tensordict: TensorDictBase, batch_shape: torch.Size) -> torch.Tensor:
        self._is_init(tensordict)  # same contract as the relay: an InitTracker'd env
        u = torch.rand((*batch_shape, 1), generator=self.generator)
        source = (u < self.p.to(u.device)).to(torch.int64)
        device = tensordict.device
        return source.to(device) if device is not None else source


@dataclass
class LinearDecay:
    """``p(frames)``: linear from ``start`` to ``end`` over ``decay_frames`` frames, then ``end``.

    RLingua's injection schedule: the heuristic's share of the rollouts decays as the actor
    improves.

    Examples:
        >>> p = LinearDecay(1.0, 0.0, 100)
        >>> p(0), p(50), p(100), p(1000)
        (1.0, 0.5, 0.0, 0.0)
    """

    start: float
    end: float
    decay_frames: int

    def __call__(self, frames: int) -> float:
        if self.decay_frames <= 0:
            return float(self.end)
        t = min(max(frames / self.decay_frames, 0.0), 1.0)
        return float(self.start + (self.end - self.start) * t)
