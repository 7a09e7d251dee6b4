"""A Monte-Carlo lower bound on the critic's targets (``value.mc_bound``; a departure from the paper).

SHERPA's critic values the heuristic's actions under the *current* policy (eq. 7), so the
successful trajectories in D_H gain value only as fast as the actor learns to finish from ever
earlier states. The bound lets them carry value from the start, as Cal-QL does with its
behaviour returns: for a transition of a bounded source, the TD target becomes

    y = max(r + γ (1 - d) V'(s'),  G),

where ``G`` is the discounted return of the transition's own *segment* (the contiguous run of
steps one source acted in, cut at the relay's switch or the episode's end), with the value after
the segment's last step bounded below by the reward floor, ``r_min / (1 - γ)``, unless the
episode terminated there. ``G`` is thus a return the data really achieved, plus the worst case
after it: a lower bound on the return of the policy that acted, which the target may not fall
under.

* :func:`segment_returns` computes ``G`` over trajectories;
* :class:`SegmentReturns` writes it into finished episodes (``("next", "mc_return")``; rows of
  unbounded sources get ``-inf``, so ``max`` leaves their target as it was);
* :class:`NStepSegments` rewrites rows into n-step transitions cut at segment ends
  (``value.n_step``), for TorchRL's TD(0) estimator's ``steps_to_next_obs``;
* :class:`MCBoundTD0Estimator` is TorchRL's TD(0) estimator with the ``max``; :func:`add_mc_bound`
  puts it into a loss (``SACLoss``, ``REDQLoss``: any loss whose target goes through
  ``value_estimator.value_estimate``);
* :func:`add_target_clip` clamps the same targets to the range every return lies in,
  ``[r_min, r_max] / (1 - γ)`` (``value.target_clip``, another departure), a guard against a
  critic that diverges.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Sequence

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.objectives import LossModule
from torchrl.objectives.value import TD0Estimator

from torchrl_sherpa.relay import ACTOR, HEURISTIC

__all__ = ["MC_RETURN_KEY", "MCBoundTD0Estimator", "NStepSegments", "SegmentReturns", "add_mc_bound", "add_target_clip",
           "segment_returns"]

#: where :class:`SegmentReturns` writes the bound (under ``"next"``, which every loss keeps)
MC_RETURN_KEY = ("next", "mc_return")


def segment_returns(
    reward: torch.Tensor,
    done: torch.Tensor,
    terminated: torch.Tensor,
    source: torch.Tensor,
    gamma: float,
    reward_floor: float = -1.0,
) -> torch.Tensor:
    """``G_t`` of every step of ``[..., T]`` trajectories (time last; see the module doc).

    ``G_t = r_t + γ·(0 if terminated_t; G_{t+1} if step t+1 continues t's segment; else
    r_min/(1-γ))``; a segment ends where the episode ends (``done_t``), where ``source`` changes,
    or at the trajectory's last step.

    Examples:
        >>> r = torch.tensor([-1.0, -1.0, 0.0, -1.0])
        >>> d = torch.tensor([False, False, False, True])
        >>> src = torch.tensor([1, 1, 1, 0])  # heuristic for 3 steps, then the actor
        >>> segment_returns(r, d, torch.zeros(4, dtype=torch.bool), src, gamma=0.5).tolist()
        [-1.75, -1.5, -1.0, -2.0]
    """
    if not 0.0 <= float(gamma) < 1.0:
        raise ValueError(f"gamma={gamma!r}: the reward floor's tail r_min/(1-gamma) needs gamma in [0, 1).")
    reward, done, terminated, source = (x.reshape(reward.shape) for x in (reward, done, terminated, source))
    tail = float(reward_floor) / (1.0 - float(gamma))
    out = torch.empty_like(reward)
    T = reward.shape[-1]
    following = torch.full_like(reward[..., 0], tail)
    for t in range(T - 1, -1, -1):
        if t == T - 1:
            cont = torch.zeros_like(done[..., t])
        else:
            cont = ~done[..., t] & (source[..., t + 1] == source[..., t])
        after = torch.where(cont, following, torch.full_like(following, tail))
        after = torch.where(terminated[..., t], torch.zeros_like(after), after)
        out[..., t] = reward[..., t] + gamma * after
        following = out[..., t]
    return out


class SegmentReturns:
    """Writes the segment bound ``G`` into finished episodes (``-inf`` for unbounded sources).

    Called on each sequence an :class:`~torchrl_sherpa.episodes.EpisodeStager` releases (whole
    episodes of one env, in time order), before it is stored.

    Args:
        gamma: the discount of the loss.
        reward_floor: the smallest reward a step can pay (``-1`` for the sparse goal tasks; with
            phase rewards, which are non-negative, too).
        sources: the sources whose transitions are bounded (default: the heuristic's only).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> seq = TensorDict({"relay_source": torch.tensor([[1], [0]]),
        ...                   "next": {"reward": torch.tensor([[0.0], [-1.0]]),
        ...                            "done": torch.tensor([[False], [True]]),
        ...                            "terminated": torch.tensor([[False], [False]])}}, [2])
        >>> SegmentReturns(gamma=0.5)(seq)["next", "mc_return"].flatten().tolist()
        [-1.0, -inf]
    """

    def __init__(
        self,
        gamma: float,
        reward_floor: float = -1.0,
        sources: Sequence[int] = (HEURISTIC,),
        *,
        source_key: NestedKey = "relay_source",
        key: NestedKey = MC_RETURN_KEY,
    ) -> None:
        self.gamma = float(gamma)
        self.reward_floor = float(reward_floor)
        self.sources = tuple(int(s) for s in sources)
        self.source_key = source_key
        self.key = key

    def __call__(self, seq: TensorDictBase) -> TensorDictBase:
        n = seq.shape[0]
        reward = seq.get(("next", "reward")).reshape(n).float()
        done = seq.get(("next", "done")).reshape(n).bool()
        terminated = seq.get(("next", "terminated"), done).reshape(n).bool()
        source = seq.get(self.source_key).reshape(n)
        g = segment_returns(reward, done, terminated, source, self.gamma, self.reward_floor)
        bounded = torch.zeros(n, dtype=torch.bool, device=source.device)
        for s in self.sources:
            bounded |= source == s
        g = torch.where(bounded, g, torch.full_like(g, float("-inf")))
        seq.set(self.key, g.reshape(seq.get(("next", "reward")).shape).to(seq.get(("next", "reward")).dtype))
        return seq


class MCBoundTD0Estimator(TD0Estimator):
    """TorchRL's TD(0) target, bounded below by ``bound_key`` row by row: ``max(y, G)``, and
    with ``clip=(low, high)`` clamped to the range every return lies in (``value.target_clip``).

    Rows without a bound carry ``-inf`` (or lack the key: then the target is TD(0)'s own).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> est = MCBoundTD0Estimator(gamma=0.5, value_network=None)
        >>> td = TensorDict({"next": {"reward": torch.tensor([[-1.0], [-1.0]]),
        ...                           "done": torch.zeros(2, 1, dtype=torch.bool),
        ...                           "terminated": torch.zeros(2, 1, dtype=torch.bool),
        ...                           "state_value": torch.tensor([[-10.0], [-10.0]]),
        ...                           "mc_return": torch.tensor([[-2.0], [float("-inf")]])}}, [2])
        >>> est.value_estimate(td).flatten().tolist()  # -1 + 0.5 * -10 = -6, bounded to -2 in row 0
        [-2.0, -6.0]
        >>> est.clip = (-2.0, 0.0)  # rewards in [-1, 0], gamma 0.5: every return is in [-2, 0]
        >>> del td["next", "mc_return"]
        >>> est.value_estimate(td).flatten().tolist()
        [-2.0, -2.0]
    """

    def __init__(self, *args, bound_key: NestedKey = MC_RETURN_KEY, clip: tuple[float, float] | None = None,
                 **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.bound_key = bound_key
        self.clip = clip
        #: the share of bounded targets that the bound raised, in the last call (a diagnostic)
        self.last_raised = 0.0

    def value_estimate(self, tensordict: TensorDictBase, *args, **kwargs) -> torch.Tensor:
        target = super().value_estimate(tensordict, *args, **kwargs)
        bound = tensordict.get(self.bound_key, None)
        if bound is not None:
            bound = bound.reshape(target.shape).to(target.dtype)
            raised = bound > target
            self.last_raised = float(raised.float().mean()) if raised.numel() else 0.0
            target = torch.where(raised, bound, target)
        if self.clip is not None:
            target = target.clamp(self.clip[0], self.clip[1])
        return target


def add_mc_bound(loss: LossModule, bound_key: NestedKey = MC_RETURN_KEY) -> LossModule:
    """Replaces ``loss``'s TD(0) value estimator by :class:`MCBoundTD0Estimator` (same γ and keys).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_sac_actor, make_qvalue, make_sac_loss
        >>> env = make_env("FetchReach-v4")
        >>> loss = add_mc_bound(make_sac_loss(make_sac_actor(env, (8,)), make_qvalue(env, (8,)), gamma=0.9))
        >>> type(loss.value_estimator).__name__, round(float(loss.value_estimator.gamma), 2)
        ('MCBoundTD0Estimator', 0.9)
    """
    old = loss.value_estimator
    if type(old) is not TD0Estimator:
        raise TypeError(f"add_mc_bound bounds a TD(0) target; {type(loss).__name__} uses {type(old).__name__}.")
    new = MCBoundTD0Estimator(gamma=float(old.gamma), value_network=None, bound_key=bound_key,
                              deactivate_vmap=getattr(old, "deactivate_vmap", False))
    new.set_keys(**{k: v for k, v in asdict(old.tensor_keys).items() if v is not None})
    loss._value_estimator = new
    return loss


def add_target_clip(loss: LossModule, low: float, high: float) -> LossModule:
    """Clamps ``loss``'s TD(0) targets to ``[low, high]`` (``value.target_clip``; a departure from
    the paper): with rewards in ``[r_min, r_max]`` and ``0 <= gamma < 1`` every return lies in
    ``[r_min, r_max] / (1 - gamma)``, so a target outside it can only come from a critic that has
    left the values it could ever be right about. Keeps an MC bound already added (call
    :func:`add_mc_bound` first when both are wanted: it replaces a plain TD(0) estimator only).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_sac_actor, make_qvalue, make_sac_loss
        >>> env = make_env("FetchReach-v4")
        >>> loss = add_target_clip(make_sac_loss(make_sac_actor(env, (8,)), make_qvalue(env, (8,)), gamma=0.95), -20.0, 0.0)
        >>> type(loss.value_estimator).__name__, loss.value_estimator.clip
        ('MCBoundTD0Estimator', (-20.0, 0.0))
    """
    if not low < high:
        raise ValueError(f"add_target_clip: low={low} must be below high={high}.")
    if type(loss.value_estimator) is TD0Estimator:
        add_mc_bound(loss)  # rows without a stored return keep TD(0)'s own target
    if not isinstance(loss.value_estimator, MCBoundTD0Estimator):
        raise TypeError(f"add_target_clip clamps a TD(0) target; {type(loss).__name__} uses "
                        f"{type(loss.value_estimator).__name__}.")
    loss.value_estimator.clip = (float(low), float(high))
    return loss


class NStepSegments:
    """n-step targets inside segments (``value.n_step``; a departure from the paper).

    Called on finished episodes (one env's whole episodes in time order, as an
    :class:`~torchrl_sherpa.episodes.EpisodeStager` releases them), it rewrites each row of a
    chosen source to look ``k = min(n, steps left in its segment)`` steps ahead: ``("next",
    "reward")`` becomes ``sum_{i<k} γ^i r_{t+i}``, the rest of ``"next"`` (observation, done,
    terminated, truncated, ...) is taken from step ``t+k-1``, and ``"steps_to_next_obs"`` = ``k``,
    which TorchRL's TD(0) estimator turns into ``γ^k`` on the bootstrap. A segment ends where the
    source changes or the episode ends, so a heuristic row never sums the actor's rewards (and
    the reverse), and a truncated episode bootstraps from its last observation.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> seq = TensorDict({"relay_source": torch.tensor([[1], [1], [1], [0]]),
        ...     "next": {"reward": torch.tensor([[-1.0], [-1.0], [0.0], [-1.0]]), "obs": torch.arange(4.0).view(4, 1),
        ...              "done": torch.tensor([[False], [False], [False], [True]])}}, [4])
        >>> out = NStepSegments(n=2, gamma=0.5)(seq)
        >>> out["next", "reward"].flatten().tolist(), out["next", "obs"].flatten().tolist()
        ([-1.5, -1.0, 0.0, -1.0], [1.0, 2.0, 2.0, 3.0])
        >>> out["steps_to_next_obs"].flatten().tolist()
        [2, 2, 1, 1]
    """

    def __init__(self, n: int, gamma: float, sources: Sequence[int] = (HEURISTIC, ACTOR), *,
                 source_key: NestedKey = "relay_source", key: NestedKey = "steps_to_next_obs") -> None:
        if isinstance(n, bool) or int(n) < 1:
            raise ValueError(f"n={n!r}: the steps of an n-step target must be >= 1.")
        self.n, self.gamma = int(n), float(gamma)
        self.sources = tuple(int(s) for s in sources)
        self.source_key, self.key = source_key, key

    def __call__(self, seq: TensorDictBase) -> TensorDictBase:
        n_rows = seq.shape[0]
        reward = seq.get(("next", "reward"))
        r = reward.reshape(n_rows).to(torch.float64)
        done = seq.get(("next", "done")).reshape(n_rows).bool()
        source = seq.get(self.source_key).reshape(n_rows)
        idx = torch.arange(n_rows, device=r.device)
        # the last step of each row's segment: the first step >= t that ends it
        ends_here = done.clone()
        ends_here[:-1] |= source[1:] != source[:-1]
        ends_here[-1] = True
        seg_end = torch.where(ends_here, idx, torch.full_like(idx, n_rows - 1)).flip(0).cummin(0).values.flip(0)
        k = torch.minimum(seg_end - idx + 1, torch.full_like(idx, self.n))
        chosen = torch.zeros(n_rows, dtype=torch.bool, device=r.device)
        for s in self.sources:
            chosen |= source == s
        k = torch.where(chosen, k, torch.ones_like(k))
        total = torch.zeros_like(r)
        for i in range(self.n):  # n is small (3-5): a loop over the look-ahead, not the rows
            j = (idx + i).clamp(max=n_rows - 1)
            total = total + torch.where(i < k, (self.gamma ** i) * r[j], torch.zeros_like(r))
        last = idx + k - 1
        out = seq.clone(False)
        nxt = seq.get("next")
        out.set("next", nxt[last].clone())
        if MC_RETURN_KEY[1] in nxt.keys():  # the bound is the row's own, not its look-ahead's
            out.set(MC_RETURN_KEY, nxt.get(MC_RETURN_KEY[1]))
        out.set(("next", "reward"), total.to(reward.dtype).reshape(reward.shape))
        out.set(self.key, k.reshape(n_rows, 1))
        return out
