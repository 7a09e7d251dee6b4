"""Running observation normalisation inside the networks (as DDPG+HER and SB3's HER do).

Stored transitions stay raw; the networks normalise their input with statistics that
:func:`fit_obs_norm` fits on ``network.obs_norm_episodes`` episodes before training and that stay
frozen after (a choice the paper leaves open: README, "Choices the paper leaves open"). The
statistics are buffers of the networks, so they travel with ``state_dict`` (checkpoints) and with
the target networks' copies. ``network.obs_norm_running=true`` (a departure, issue 20) keeps
updating them from every collected batch instead (:class:`RunningNormUpdate`), as DDPG+HER does.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs import EnvBase
from torchrl.envs.utils import RandomPolicy

from torchrl_sherpa.injection import StepwiseInjectionPolicy

__all__ = ["RunningNorm", "NormalizedQNet", "RunningNormUpdate", "fit_obs_norm"]


class RunningNorm(nn.Module):
    """``clamp((x - mean) / std, -clip, clip)`` with mean and std tracked over all updates.

    Args:
        dim: feature size.
        clip: bound on the normalised values.
        eps: added to the variance.

    Examples:
        >>> norm = RunningNorm(2)
        >>> norm.update(torch.tensor([[0.0, 10.0], [2.0, 10.0]]))
        >>> norm(torch.tensor([[1.0, 10.0]]))
        tensor([[0., 0.]])
    """

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-4) -> None:
        super().__init__()
        self.clip = clip
        self.eps = eps
        self.register_buffer("count", torch.zeros(()))
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merges the statistics of a batch ``[..., dim]`` (Chan et al. parallel variance)."""
        x = x.reshape(-1, x.shape[-1]).to(self.mean)
        n = x.shape[0]
        if n == 0:
            return
        b_mean = x.mean(0)
        b_var = x.var(0, unbiased=False)
        tot = self.count + n
        delta = b_mean - self.mean
        new_mean = self.mean + delta * n / tot
        m2 = self.var * self.count + b_var * n + delta.pow(2) * self.count * n / tot
        # in place: the loss module's functional copies share these tensors
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / tot)
        self.count.copy_(tot)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / torch.sqrt(self.var + self.eps)).clamp(-self.clip, self.clip)


class NormalizedQNet(nn.Module):
    """Q(s, a) = MLP(norm(s) ⊕ a).

    Examples:
        >>> q = NormalizedQNet(RunningNorm(3), nn.Linear(3 + 2, 1))
        >>> q(torch.zeros(4, 3), torch.zeros(4, 2)).shape
        torch.Size([4, 1])
    """

    def __init__(self, norm: nn.Module, mlp: nn.Module) -> None:
        super().__init__()
        self.norm = norm
        self.mlp = mlp

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([self.norm(obs), action], -1))


def _norm_paths(module: nn.Module) -> list[tuple[str, ...]]:
    return [tuple(name.split(".")) for name, m in module.named_modules() if isinstance(m, RunningNorm)]


class RunningNormUpdate:
    """``batch_process`` hook: merges each collected batch's ``key`` rows into the input
    normalisers of a loss's networks, so the statistics keep following the data (DDPG+HER's
    running normaliser) instead of staying as :func:`fit_obs_norm` left them.

    The actor's first :class:`RunningNorm` holds the statistics (the loss's ``actor_network_params``
    share its buffers, so checkpoints carry them); after each merge they are copied into every
    other normaliser of the actor and into each of the loss's own parameter copies
    (``<name>_params``, such as SAC's stacked critics, and their ``target_<name>_params``). The
    target copies take them at once, as DDPG+HER's target networks share its normaliser: TorchRL's
    target updaters copy parameters only, never buffers, so they would keep the fitted statistics.

    Args:
        actor: the learned policy (with at least one :class:`RunningNorm`).
        loss: the TorchRL loss module that trains it.
        key: the input the normalisers see.

    Examples:
        >>> from tensordict import TensorDict
        >>> norm = RunningNorm(2)
        >>> hook = RunningNormUpdate(nn.Sequential(norm), nn.Module())
        >>> hook(TensorDict({"observation_goal": torch.tensor([[0.0, 4.0], [2.0, 4.0]])}, [2]))
        >>> norm.mean.tolist(), int(norm.count)
        ([1.0, 4.0], 2)
    """

    def __init__(self, actor: nn.Module, loss: nn.Module, key="observation_goal") -> None:
        norms = [m for m in actor.modules() if isinstance(m, RunningNorm)]
        if not norms:
            raise ValueError("network.obs_norm_running=true needs network.obs_norm=true: the actor has no normaliser.")
        self.source, self.others, self.key = norms[0], norms[1:], key
        # (params of the loss, the normaliser paths inside them) for each network the loss copied
        self.copies = []
        # (a TorchRL loss registers its ``<name>_params``; the network itself is a plain attribute)
        for name, params in loss.named_children():
            net = getattr(loss, name.removeprefix("target_")[: -len("_params")], None) if name.endswith("_params") else None
            if isinstance(params, TensorDictBase) and isinstance(net, nn.Module):
                self.copies += [(params, path) for path in _norm_paths(net)]

    @torch.no_grad()
    def __call__(self, batch: TensorDictBase) -> None:
        src = self.source
        src.update(batch.get(self.key))
        for norm in self.others:
            for name in ("count", "mean", "var"):
                getattr(norm, name).copy_(getattr(src, name))
        for params, path in self.copies:
            for name in ("count", "mean", "var"):
                dst = params.get((*path, name))
                if dst.data_ptr() != getattr(src, name).data_ptr():
                    dst.copy_(getattr(src, name).expand_as(dst))
        return None


@torch.no_grad()
def fit_obs_norm(
    norms,
    env: EnvBase,
    heuristic,
    episodes: int,
    max_steps: int,
    seed: int,
    key="observation_goal",
    heuristic_prob: float = 0.5,
) -> int:
    """Fits running normalisers on ``episodes`` episodes before training (frozen after, unless a
    :class:`RunningNormUpdate` hook goes on updating them).

    Each step, the heuristic acts with probability ``heuristic_prob`` (1/2) and a uniformly
    random action otherwise (:class:`~torchrl_sherpa.injection.StepwiseInjectionPolicy`), so the
    statistics cover both the states the heuristic visits and those a fresh actor reaches
    (``heuristic_prob=0`` for the baselines that never see the heuristic). Returns the env
    steps used.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> from torchrl_sherpa.normalization import RunningNorm
        >>> norm = RunningNorm(13)
        >>> fit_obs_norm([norm], make_env("FetchReach-v4"), make_heuristic("FetchReach-v4"), 2, 50, 0)
        100
    """
    if episodes < 1:
        return 0
    n = env.batch_size.numel() if env.batch_size else 1
    random_actor = _AsModule(RandomPolicy(env.full_action_spec), heuristic.in_keys)
    mix = StepwiseInjectionPolicy(random_actor, heuristic, float(heuristic_prob), generator=torch.Generator().manual_seed(seed + 7))
    frames = 0
    data = []
    for _ in range(max(1, math.ceil(episodes / n))):
        td = env.rollout(max_steps, mix, break_when_any_done=False)
        obs = td.get(key)
        data.append(obs.reshape(-1, obs.shape[-1]))
        frames += td.numel()
    obs = torch.cat(data)
    for norm in norms:
        norm.update(obs)
    return frames


class _AsModule(torch.nn.Module):
    """Gives a plain callable policy the ``in_keys``/``out_keys`` the mixing policies read."""

    def __init__(self, policy, in_keys):
        super().__init__()
        self.policy = policy
        self.in_keys = list(in_keys)
        self.out_keys = ["action"]

    def forward(self, td):
        return self.policy(td)
