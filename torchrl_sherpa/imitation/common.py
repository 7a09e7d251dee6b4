"""What the imitation losses share: the expert mask, the discriminator networks, the gradient
penalty, the actor's log-probabilities, and the wrapper that delegates to an RL loss."""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP

from torchrl_sherpa.normalization import RunningNorm
from torchrl_sherpa.objectives import WrappingLoss
from torchrl_sherpa.relay import HEURISTIC

__all__ = ["SOURCE_KEY", "StateActionNet", "StateNet", "expert_mask", "gradient_penalty"]

SOURCE_KEY = "relay_source"
_ACTION_EPS = 1e-4  # expert actions are clamped into (-1 + eps, 1 - eps) before a tanh log-prob


def expert_mask(td: TensorDictBase, source_key=SOURCE_KEY) -> torch.Tensor:
    """``[B]`` bool: the demonstration rows (``relay_source == HEURISTIC``).

    Examples:
        >>> from tensordict import TensorDict
        >>> expert_mask(TensorDict({"relay_source": torch.tensor([[1], [0]])}, [2])).tolist()
        [True, False]
    """
    return (td.get(source_key).reshape(td.shape[0], -1)[:, 0] == HEURISTIC)


class _SAHead(nn.Module):
    """``MLP(x ⊕ a)``: a state-action net after its input normaliser."""

    def __init__(self, mlp: nn.Module) -> None:
        super().__init__()
        self.mlp = mlp

    def forward(self, nobs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([nobs, action], -1))


class StateActionNet(nn.Module):
    """``f(s, a) = head(norm(s), a)``, ``head = MLP(· ⊕ a)`` → ``[..., 1]`` (a discriminator or ν(s, a)).

    The gradient penalties act on ``head``, in the normalised input space: an input entry
    that barely varies (its std at the normaliser's floor) would otherwise scale the input
    gradient, and the penalty with it, by up to 1/std.

    Examples:
        >>> net = StateActionNet(3, 2, (8,))
        >>> net(torch.zeros(5, 3), torch.zeros(5, 2)).shape
        torch.Size([5, 1])
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden: Sequence[int] = (256, 256), activation=nn.ReLU) -> None:
        super().__init__()
        self.norm = RunningNorm(obs_dim)
        self.head = _SAHead(MLP(in_features=obs_dim + action_dim, out_features=1, num_cells=list(hidden),
                                activation_class=activation))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head(self.norm(obs), action)

    def penalty(self, a: Sequence[torch.Tensor], b: Sequence[torch.Tensor], target: float = 1.0) -> torch.Tensor:
        """:func:`gradient_penalty` of ``head`` between the ``(obs, action)`` pairs ``a`` and ``b``."""
        return gradient_penalty(self.head, [self.norm(a[0]), a[1]], [self.norm(b[0]), b[1]], target)


class StateNet(nn.Module):
    """``h(s) = head(norm(s))``, ``head`` an MLP → ``[..., 1]`` (AIRL's shaping term, DemoDICE's ν(s)).

    Examples:
        >>> StateNet(3, (8,))(torch.zeros(5, 3)).shape
        torch.Size([5, 1])
    """

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (256, 256), activation=nn.ReLU) -> None:
        super().__init__()
        self.norm = RunningNorm(obs_dim)
        self.head = MLP(in_features=obs_dim, out_features=1, num_cells=list(hidden), activation_class=activation)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.norm(obs))

    def penalty(self, a: Sequence[torch.Tensor], b: Sequence[torch.Tensor], target: float = 1.0) -> torch.Tensor:
        """:func:`gradient_penalty` of ``head`` between the observations ``a[0]`` and ``b[0]``."""
        return gradient_penalty(self.head, [self.norm(a[0])], [self.norm(b[0])], target)


def gradient_penalty(fn, inputs_a: Sequence[torch.Tensor], inputs_b: Sequence[torch.Tensor],
                     target: float = 1.0) -> torch.Tensor:
    """``E[(||∇_x fn(x)|| - target)²]`` at random interpolates ``x`` of ``inputs_a`` and ``inputs_b``.

    ``target=1`` is WGAN-GP's one-centred penalty (Gulrajani et al., 2017), which TorchRL's
    ``GAILLoss`` and the ValueDICE and DemoDICE authors' code use; ``target=0`` the
    zero-centred one (Mescheder et al., 2018).

    Examples:
        >>> lin = nn.Linear(2, 1, bias=False); _ = lin.weight.data.copy_(torch.tensor([[3.0, 4.0]]))
        >>> round(gradient_penalty(lambda x: lin(x), [torch.zeros(4, 2)], [torch.ones(4, 2)]).item(), 3)
        16.0
        >>> round(gradient_penalty(lambda x: lin(x), [torch.zeros(4, 2)], [torch.ones(4, 2)], target=0).item(), 3)
        25.0
    """
    n = inputs_a[0].shape[0]
    eps = torch.rand(n, 1, device=inputs_a[0].device)
    mixed = [(eps * a + (1 - eps) * b).detach().requires_grad_(True) for a, b in zip(inputs_a, inputs_b)]
    out = fn(*mixed)
    grads = torch.autograd.grad(out.sum(), mixed, create_graph=True)
    flat = torch.cat([g.reshape(n, -1) for g in grads], -1)
    if target == 0:  # ||∇||², without the norm's square root (whose gradient at 0 is undefined)
        return flat.pow(2).sum(-1).mean()
    return (flat.norm(dim=-1) - target).pow(2).mean()


def _penalty(net: nn.Module, a: Sequence[torch.Tensor], b: Sequence[torch.Tensor], target: float = 1.0) -> torch.Tensor:
    """The net's own penalty (in its normalised space) where it has one, else on its raw inputs."""
    return net.penalty(a, b, target) if hasattr(net, "penalty") else gradient_penalty(net, a, b, target)


def _log_prob(actor, td: TensorDictBase, action: torch.Tensor) -> torch.Tensor:
    """``log π(a|s)`` of the actor's distribution at given actions (clamped inside the tanh's range)."""
    dist = actor.get_dist(td)
    low, high = dist.low if hasattr(dist, "low") else -1.0, dist.high if hasattr(dist, "high") else 1.0
    span = (high - low) * _ACTION_EPS
    a = torch.max(torch.min(action, high - span), low + span)
    lp = dist.log_prob(a)
    return lp if lp.ndim == 1 else lp.reshape(lp.shape[0], -1).sum(-1)


def _rsample(actor, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """A reparameterised action of the actor at ``td`` and its log-probability ``[B]``."""
    with set_exploration_type(ExplorationType.RANDOM):
        dist = actor.get_dist(td)
        a = dist.rsample()
        lp = dist.log_prob(a)
    return a, (lp if lp.ndim == 1 else lp.reshape(lp.shape[0], -1).sum(-1))


class _Delegating(WrappingLoss):
    """A loss wrapping an RL loss (``self.rl``): the optimiser and the target updater read the
    wrapped loss's actor, critic and α parameters through attribute delegation."""

    wrapped = "rl"

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass
