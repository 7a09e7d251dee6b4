"""Whether a critic stays in the range every return lies in.

With rewards in ``[r_min, r_max]`` and a discount ``γ < 1`` every discounted return lies in
``[r_min, r_max] / (1 - γ)`` (``[-20, 0]`` for the −1/0 goal rewards at γ 0.95; the ceiling +1 per
step with phase rewards). A critic a few units past an edge is function approximation (and, for
SAC, the entropy bonus in its soft values, large early in a run): healthy FetchStack critics at
200,000 env steps value up to 12% of their replay rows above 0, the highest at +10.7, yet under
0.05% of them more than 10 units past an edge. A critic whose values run far past an edge has diverged: its TD
targets feed on themselves (FetchStack's ``sherpa-seg5@half_utd`` seed 1 valued its heuristic rows
at +4.4 on average, up to 4,213, when its actor had fallen from 75% to 0%). :func:`range_stats`
tells one from the other by the share of values more than half the range's width past an edge.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives import LossModule

__all__ = ["critic_values", "range_stats", "OUTSIDE_MARGIN"]

#: how far past an edge, as a share of the range's width, a value counts as "outside"
OUTSIDE_MARGIN = 0.5


def critic_values(loss: LossModule, rows: TensorDictBase) -> torch.Tensor:
    """Each of ``loss``'s critics' Q(s, a) on ``rows`` (which hold the critic's in_keys), ``[K, B]``.

    ``loss`` is a TorchRL loss whose critics are one network with stacked parameters
    (``qvalue_network`` and ``qvalue_network_params``: SAC, REDQ, TD3). No gradient is kept.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_qvalue, make_sac_actor, make_sac_loss
        >>> env = make_env("FetchReach-v4")
        >>> loss = make_sac_loss(make_sac_actor(env, (32,)), make_qvalue(env, (32,)))
        >>> critic_values(loss, env.rollout(3)).shape
        torch.Size([2, 3])
    """
    net, params = loss.qvalue_network, loss.qvalue_network_params
    rows = rows.reshape(-1)
    out = []
    with torch.no_grad():
        for i in range(params.batch_size[0]):
            with params[i].to_module(net):
                td = net(rows.select(*net.in_keys, strict=False).clone(False))
            out.append(td.get(net.out_keys[0]).reshape(-1))
    return torch.stack(out)


def range_stats(q: torch.Tensor, low: float, high: float) -> dict[str, float]:
    """Where the values ``q`` lie against the return range ``[low, high]``.

    Returns ``q_mean``, ``q_min``, ``q_max``, ``share_above`` (of values above ``high``),
    ``share_below`` (below ``low``) and ``share_outside`` (more than :data:`OUTSIDE_MARGIN` of the
    width past either edge: ``(high - low) / 2``, 10 units for ``[-20, 0]``; or not finite).

    Examples:
        >>> s = range_stats(torch.tensor([-25.0, -10.0, 1.0, 50.0]), -20.0, 0.0)
        >>> s["share_above"], s["share_below"], s["share_outside"], s["q_max"]
        (0.5, 0.25, 0.25, 50.0)
    """
    if not low < high:
        raise ValueError(f"range_stats needs low < high, got [{low}, {high}].")
    q = q.detach().float().reshape(-1)
    margin = OUTSIDE_MARGIN * (high - low)
    return {
        "q_mean": float(q.mean()), "q_min": float(q.min()), "q_max": float(q.max()),
        "share_above": float((q > high).float().mean()), "share_below": float((q < low).float().mean()),
        "share_outside": float(((q > high + margin) | (q < low - margin) | ~torch.isfinite(q)).float().mean()),
    }
