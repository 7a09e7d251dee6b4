"""Factories the recipes assemble: agent, loss, optimiser, target updater (collector: :mod:`~torchrl_sherpa.training.collection`; loggers: :mod:`~torchrl_sherpa.training.loggers`)."""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs import EnvBase
from tensordict.nn import TensorDictSequential
from torchrl.modules import (
    MLP,
    AdditiveGaussianModule,
    ProbabilisticActor,
    SafeModule,
    TanhModule,
    TanhNormal,
    ValueOperator,
)
from torchrl.objectives import HardUpdate, LossModule, SACLoss, SoftUpdate, TD3Loss
from torchrl.objectives.utils import TargetNetUpdater

from torchrl_sherpa.envs import POLICY_OBS_KEY
from torchrl_sherpa.normalization import NormalizedQNet, RunningNorm
from torchrl_sherpa.objectives import FusedSACLoss
from torchrl_sherpa.training.collection import make_collector  # noqa: F401  (its old home)
from torchrl_sherpa.training.loggers import make_logger  # noqa: F401  (its old home)

__all__ = [
    "NoTargets",
    "make_sac_actor",
    "make_qvalue",
    "make_sac_loss",
    "make_td3_actor",
    "make_td3_exploration",
    "make_td3_loss",
    "make_optimizer",
    "make_target_updater",
    "make_collector",
    "make_logger",
    "running_norms",
]


_ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "silu": nn.SiLU}


def _activation(name: str) -> type[nn.Module]:
    try:
        return _ACTIVATIONS[name]
    except KeyError:
        raise ValueError(f"Unknown activation {name!r}; choose from {sorted(_ACTIVATIONS)}.") from None


def _policy_trunk(env, out_features, hidden, activation, obs_key, device, obs_norm) -> list[nn.Module]:
    """[RunningNorm (optional), MLP]: the layers both actors share, over ``obs_key``."""
    obs_dim = env.observation_spec_unbatched[obs_key].shape[-1]
    layers = [RunningNorm(obs_dim).to(device)] if obs_norm else []
    layers.append(
        MLP(
            in_features=obs_dim,
            out_features=out_features,
            num_cells=list(hidden),
            activation_class=_activation(activation),
            device=device,
        )
    )
    return layers


def make_sac_actor(
    env: EnvBase,
    hidden: Sequence[int] = (256, 256, 256),
    activation: str = "relu",
    obs_key=POLICY_OBS_KEY,
    device: str | torch.device = "cpu",
    obs_norm: bool = False,
) -> ProbabilisticActor:
    """SAC's tanh-Gaussian actor over ``obs_key`` (the flat ``observation ⊕ desired_goal``).

    With ``obs_norm=True`` the input goes through a :class:`~torchrl_sherpa.normalization.RunningNorm`
    first (``actor.module[0].module[0]``; update it from collected data).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> env = make_env("FetchReach-v4")
        >>> actor = make_sac_actor(env, hidden=(32, 32))
        >>> actor(env.reset())["action"].shape
        torch.Size([4])
    """
    action_spec = env.full_action_spec_unbatched["action"]
    net = nn.Sequential(
        *_policy_trunk(env, 2 * action_spec.shape[-1], hidden, activation, obs_key, device, obs_norm),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
    )
    # loc's and scale's specs too: with every out key's spec known, a collector needs no dry call
    params = Composite(loc=Unbounded(action_spec.shape, device=device), scale=Unbounded(action_spec.shape, device=device))
    module = SafeModule(net, in_keys=[obs_key], out_keys=["loc", "scale"], spec=params)
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=["action"],
        spec=action_spec.to(device),
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low.to(device), "high": action_spec.space.high.to(device)},
        return_log_prob=False,
    )


def make_qvalue(
    env: EnvBase,
    hidden: Sequence[int] = (256, 256, 256),
    activation: str = "relu",
    obs_key=POLICY_OBS_KEY,
    device: str | torch.device = "cpu",
    obs_norm: bool = False,
    layer_norm: bool = False,
) -> ValueOperator:
    """A Q(s, a) network over ``obs_key`` and ``"action"`` (optionally normalising ``obs_key``;
    ``layer_norm``: a LayerNorm between each hidden layer and its activation, as RLPD's critics).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> env = make_env("FetchReach-v4")
        >>> q = make_qvalue(env, hidden=(32,))
        >>> q(env.rand_step(env.reset()))["state_action_value"].shape
        torch.Size([1])
    """
    action_dim = env.full_action_spec_unbatched["action"].shape[-1]
    obs_dim = env.observation_spec_unbatched[obs_key].shape[-1]
    net = MLP(
        in_features=obs_dim + action_dim,
        out_features=1,
        num_cells=list(hidden),
        activation_class=_activation(activation),
        device=device,
        norm_class=nn.LayerNorm if layer_norm else None,
        norm_kwargs=[{"normalized_shape": int(h)} for h in hidden] if layer_norm else None,
    )
    if obs_norm:
        net = NormalizedQNet(RunningNorm(obs_dim).to(device), net)
    return ValueOperator(net, in_keys=[obs_key, "action"])


def running_norms(*modules: nn.Module) -> list[RunningNorm]:
    """All :class:`RunningNorm` layers inside ``modules`` (to update them from collected data)."""
    return [m for mod in modules for m in mod.modules() if isinstance(m, RunningNorm)]


def make_sac_loss(
    actor: ProbabilisticActor,
    qvalue: ValueOperator,
    gamma: float = 0.98,
    alpha_init: float = 1.0,
    target_entropy: float | str = "auto",
    fused: bool = False,
) -> SACLoss:
    """:class:`~torchrl.objectives.SACLoss` with twin Q and learned α (the *learned* actor, not the relay);
    ``fused=True``: :class:`~torchrl_sherpa.objectives.FusedSACLoss`, the same loss on plain tensors.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> env = make_env("FetchReach-v4")
        >>> loss = make_sac_loss(make_sac_actor(env, (32,)), make_qvalue(env, (32,)))
        >>> loss.num_qvalue_nets
        2
    """
    loss = (FusedSACLoss if fused else SACLoss)(
        actor_network=actor,
        qvalue_network=qvalue,
        num_qvalue_nets=2,
        loss_function="l2",
        delay_actor=False,
        delay_qvalue=True,
        alpha_init=alpha_init,
        fixed_alpha=False,
        target_entropy=target_entropy,
    )
    loss.make_value_estimator(gamma=gamma)
    return loss


def make_td3_actor(
    env: EnvBase,
    hidden: Sequence[int] = (256, 256, 256),
    activation: str = "relu",
    obs_key=POLICY_OBS_KEY,
    device: str | torch.device = "cpu",
    obs_norm: bool = False,
) -> TensorDictSequential:
    """TD3's deterministic actor: an MLP over ``obs_key`` squashed into the action bounds.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> env = make_env("FetchReach-v4")
        >>> actor = make_td3_actor(env, hidden=(32,))
        >>> bool(actor(env.reset())["action"].abs().max() <= 1)
        True
    """
    action_spec = env.full_action_spec_unbatched["action"]
    net = nn.Sequential(*_policy_trunk(env, action_spec.shape[-1], hidden, activation, obs_key, device, obs_norm))
    module = TensorDictModule(net, in_keys=[obs_key], out_keys=["param"])
    squash = TanhModule(in_keys=["param"], out_keys=["action"], spec=action_spec.to(device))
    return TensorDictSequential(module, squash)


def make_td3_exploration(actor: TensorDictSequential, env: EnvBase, sigma: float = 0.1) -> TensorDictSequential:
    """The collection policy of TD3: ``actor`` plus constant Gaussian action noise (σ in action
    units, clipped to the bounds). Under deterministic exploration the noise is off."""
    spec = env.full_action_spec_unbatched["action"]
    noise = AdditiveGaussianModule(
        spec=spec, sigma_init=float(sigma), sigma_end=float(sigma), annealing_num_steps=1,
        device=next(actor.parameters()).device,
    )
    return TensorDictSequential(actor, noise)


def make_td3_loss(
    actor: TensorDictSequential,
    qvalue: ValueOperator,
    env: EnvBase,
    gamma: float = 0.98,
    policy_noise: float = 0.2,
    noise_clip: float = 0.5,
) -> TD3Loss:
    """:class:`~torchrl.objectives.TD3Loss`: twin Q, target actor and critics, target smoothing.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> env = make_env("FetchReach-v4")
        >>> loss = make_td3_loss(make_td3_actor(env, (32,)), make_qvalue(env, (32,)), env)
        >>> loss.num_qvalue_nets
        2
    """
    loss = TD3Loss(
        actor_network=actor,
        qvalue_network=qvalue,
        action_spec=env.full_action_spec_unbatched["action"],
        num_qvalue_nets=2,
        policy_noise=float(policy_noise),
        noise_clip=float(noise_clip),
        loss_function="l2",
        delay_actor=True,
        delay_qvalue=True,
    )
    loss.make_value_estimator(gamma=gamma)
    return loss


def make_optimizer(
    loss: LossModule,
    lr: float = 1e-3,
    alpha_lr: float | None = None,
    weight_decay: float = 0.0,
    fused: bool | None = None,
    extra_lr: float | None = None,
    actor_lr: float | None = None,
) -> torch.optim.Optimizer:
    """One Adam with a parameter group each for actor, critics and (SAC only) α, and one for
    the loss's other parameters (an IL method's discriminator or ν; learning rate ``extra_lr``,
    default ``lr``; ``actor_lr``, default ``lr``, for the actor's). A loss without critics (behaviour cloning, the DICE methods) has no
    critic group.

    One optimizer on the summed loss is exact for SAC and TD3 in TorchRL: the actor loss reads
    detached critic parameters, the critic loss target (detached) parameters, and the α loss a
    detached log-probability, so each term only moves its own parameters.

    ``fused``: PyTorch's fused Adam kernel (one kernel over all parameters instead of a Python
    loop of per-tensor ops; the same update up to float rounding). ``None`` (default) uses it
    where PyTorch has it for the parameters' device (CPU and CUDA float tensors) and falls back
    to the default implementation elsewhere. On the 2-core CPU sandbox it takes the Adam step of
    the default SAC agent (422k parameters) from 0.87 ms to 0.36 ms, of a ~21 ms update.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> env = make_env("FetchReach-v4")
        >>> opt = make_optimizer(make_sac_loss(make_sac_actor(env, (32,)), make_qvalue(env, (32,))))
        >>> len(opt.param_groups), opt.defaults["fused"]
        (3, True)
    """
    groups = []
    for name, rate in (("actor_network_params", lr if actor_lr is None else actor_lr), ("qvalue_network_params", lr)):
        params = getattr(loss, name, None)
        if params is not None:
            groups.append({"params": list(params.flatten_keys().values()), "lr": rate, "weight_decay": weight_decay})
    log_alpha = getattr(loss, "log_alpha", None)
    if isinstance(log_alpha, torch.nn.Parameter) or (isinstance(log_alpha, torch.Tensor) and log_alpha.requires_grad):
        groups.append({"params": [log_alpha], "lr": alpha_lr if alpha_lr is not None else lr})
    seen = {id(p) for g in groups for p in g["params"]}
    rest = [p for p in loss.parameters() if id(p) not in seen and p.requires_grad]
    if rest:
        groups.append({"params": rest, "lr": extra_lr if extra_lr is not None else lr, "weight_decay": weight_decay})
    if fused is None:
        fused = _fused_adam_supported([p for g in groups for p in g["params"]])
    return torch.optim.Adam(groups, fused=bool(fused))


def _fused_adam_supported(params: list[torch.Tensor]) -> bool:
    """Whether ``torch.optim.Adam(fused=True)`` accepts all of ``params``."""
    try:
        from torch.utils._foreach_utils import _get_fused_kernels_supported_devices

        devices = set(_get_fused_kernels_supported_devices())
    except ImportError:  # older PyTorch: no public list; CPU fused Adam needs >= 2.4
        return False
    return all(p.device.type in devices and p.is_floating_point() for p in params)


def make_target_updater(
    loss: LossModule, kind: str = "hard", hard_interval: int = 128, tau: float = 0.005
) -> TargetNetUpdater:
    """Target-network updater stepped once per gradient step.

    ``kind="hard"`` copies the critics into their targets every ``hard_interval`` gradient
    steps (the paper: every 128 steps "was critical", §V); ``kind="soft"`` is Polyak averaging
    with rate ``tau``. In torchrl 0.15 ``HardUpdate(value_network_update_interval=N)`` copies on
    every N-th :meth:`step` call (tested in ``tests/test_training.py``). ``kind="none"``: a
    method without target networks (behaviour cloning, the DICE methods), :class:`NoTargets`.
    """
    if kind == "none":
        return NoTargets()
    if kind == "hard":
        if int(hard_interval) < 1:
            raise ValueError(f"hard_interval must be >= 1, got {hard_interval}.")
        return HardUpdate(loss, value_network_update_interval=int(hard_interval))
    if kind == "soft":
        if not 0.0 < float(tau) <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {tau}.")
        return SoftUpdate(loss, tau=float(tau))
    raise ValueError(f"Unknown target update {kind!r}: use 'hard', 'soft' or 'none'.")


class NoTargets:
    """The target updater of a loss without target networks: :meth:`step` does nothing.

    Examples:
        >>> u = NoTargets(); u.step(); u.counter
        0
    """

    counter = 0

    def step(self) -> None:
        """Nothing to update."""
