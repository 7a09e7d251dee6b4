"""The method registry: each method is one declared :class:`Method` on the same Trainer loop.

======== ==================================== ===================== ===========================
method   collection policy                    replay                loss
======== ==================================== ===================== ===========================
sherpa   :class:`RelayPolicy` (segments)      D_H / D_RL, B/2 each  SAC
herpa    :class:`StepwiseInjectionPolicy` p   D_H / D_RL, B/2 each  SAC
rlingua  step-wise injection, p decaying      one HER buffer        TD3 (or SAC) + imitation
sac_her  the SAC actor                        one HER buffer        SAC
td3_her  TD3 actor + Gaussian noise           one HER buffer        TD3
heuristic the heuristic alone (learns nothing) –                    –
======== ==================================== ===================== ===========================

The imitation-learning baselines (bc, gail, airl, iq_learn, valuedice, demodice) are entries of
the same registry, made in :mod:`torchrl_sherpa.training.imitation`.

A :class:`Method` says how it collects (``collect``), which buffers it fills (``replay``), which
agent and loss it trains (``agent``, ``wrap_loss``), on which heuristic share its input
normaliser is fitted, its target-update default and its own config checks. :func:`build_method`
turns one into :class:`MethodParts` that :func:`~torchrl_sherpa.training.build_run` plugs into
the loop. Adding a method is one :func:`register_method` call (see ``CONTRIBUTING.md``).

Examples:
    >>> get_method("sherpa").target_update, get_method("sac_her").replay.__name__
    ('hard', 'her_replay')
    >>> "heuristic" in method_names() and not get_method("heuristic").learns
    True
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Callable

import torch
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig
from torch import nn
from torchrl.envs import EnvBase
from torchrl.objectives import LossModule

from torchrl_sherpa.envs import task_spec
from torchrl_sherpa.her import HERReplay
from torchrl_sherpa.injection import LinearDecay, StepwiseInjectionPolicy
from torchrl_sherpa.objectives import ImitationRegularizedLoss
from torchrl_sherpa.relay import RelayPolicy
from torchrl_sherpa.replay import SourceSplitReplayBuffer, make_source_buffers
from torchrl_sherpa.training.factories import make_qvalue, make_sac_actor, make_td3_actor, make_td3_exploration, make_td3_loss
from torchrl_sherpa.training.levers import make_sac_family_loss, measure_switch_horizon, split_episode_fn, split_extra_keys

__all__ = [
    "METHODS", "BuildContext", "LinearDecay", "Method", "MethodParts", "build_method", "get_method",
    "make_actor_and_losses", "method_names", "register_method", "unregister_method",
]


@dataclass
class BuildContext:
    """What a method's builders see: the config, the training env, the heuristic, the device,
    the relay's and the replay's generators, and the normaliser fitting callback."""

    cfg: DictConfig
    env: EnvBase
    heuristic: Any
    device: torch.device
    generator: torch.Generator
    rb_generator: torch.Generator
    fit_norms: Callable[[list[nn.Module], float], int] | None = None
    run_dir: Any = None  #: the run directory (the IL methods collect demonstrations into it)
    cache: dict = field(default_factory=dict)  #: what builders share (the IL methods' demonstrations)

    @property
    def max_steps(self) -> int:
        return task_spec(self.cfg.env.task).max_episode_steps


@dataclass
class MethodParts:
    """What a method plugs into the loop.

    Attributes:
        actor: the learned policy, evaluated alone (deterministically).
        policy: what the collector runs.
        loss: the module the Trainer calls (may wrap ``base_loss``).
        base_loss: the actor-critic loss whose parameters the optimiser and target updater own.
        replay: :class:`~torchrl_sherpa.SourceSplitReplayBuffer` or :class:`~torchrl_sherpa.her.HERReplay`.
        delayed_terms: loss term -> update period (TD3's delayed actor: ``{"loss_actor": 2}``).
        norm_frames: env steps spent fitting the input normalisers.
    """

    actor: Any
    policy: Any
    loss: LossModule
    base_loss: LossModule
    replay: Any
    delayed_terms: dict[str, int] = field(default_factory=dict)
    norm_frames: int = 0


# -- collection policies: (ctx, actor, explore) -> the collector's policy -------------------------

def actor_policy(ctx: BuildContext, actor, explore):
    """The learner alone (with its own exploration: SAC samples, TD3 adds noise)."""
    return explore


def relay_policy(ctx: BuildContext, actor, explore):
    """SHERPA's relay (eq. 4): ``relay.num_segments`` contiguous segments per episode
    (switch points within ``relay.switch_horizon``, :mod:`~torchrl_sherpa.training.levers`)."""
    r = ctx.cfg.relay
    horizon = r.switch_horizon
    if horizon == "auto":
        horizon = measure_switch_horizon(ctx.cfg, ctx.heuristic, r.horizon_episodes, ctx.max_steps, r.num_segments)
    return RelayPolicy(explore, ctx.heuristic, num_segments=r.num_segments, max_episode_steps=ctx.max_steps,
                       switch_horizon=horizon, generator=ctx.generator)


def stepwise_policy(ctx: BuildContext, actor, explore):
    """HERPA: the heuristic acts with probability ``herpa.prob`` at every step."""
    return StepwiseInjectionPolicy(explore, ctx.heuristic, prob=float(ctx.cfg.herpa.prob), generator=ctx.generator)


def decaying_policy(ctx: BuildContext, actor, explore):
    """RLingua: step-wise injection whose probability decays with the frames collected
    (:class:`LinearDecay`; the policy's ``step(frames)`` advances it, see ``ScheduleStep``)."""
    r = ctx.cfg.rlingua
    schedule = LinearDecay(
        float(r.prob_start), float(r.prob_end), int(float(r.decay_fraction) * ctx.cfg.collector.total_frames)
    )
    return StepwiseInjectionPolicy(explore, ctx.heuristic, prob=schedule, generator=ctx.generator)


# -- replay: (ctx, base_loss) -> buffer ------------------------------------------------------------

def storage_device(ctx: BuildContext) -> torch.device:
    """``replay_buffer.device``: where the replay stores (``auto``: the run's training device)."""
    return torch.device(ctx.device if ctx.cfg.replay_buffer.device == "auto" else ctx.cfg.replay_buffer.device)


def split_replay(ctx: BuildContext, base_loss: LossModule) -> SourceSplitReplayBuffer:
    """D_H / D_RL routed by ``relay_source``, sampled B/2 + B/2 (eq. 2-3, 6-8)."""
    cfg = ctx.cfg
    d_h, d_rl = make_source_buffers(cfg.replay_buffer.size, device=storage_device(ctx), generator=ctx.rb_generator)
    return SourceSplitReplayBuffer(
        d_h, d_rl, cfg.replay_buffer.batch_size, learning_starts=cfg.collector.learning_starts,
        keys=[*base_loss.in_keys, *split_extra_keys(cfg)] if cfg.replay_buffer.store == "loss" else None,
        episode_fn=split_episode_fn(cfg, ctx.rb_generator),
    )


def her_replay(ctx: BuildContext, base_loss: LossModule) -> HERReplay:
    """One buffer with hindsight relabelling (``her.*``)."""
    cfg = ctx.cfg
    return HERReplay.make(
        cfg.env.task, capacity=cfg.replay_buffer.size, batch_size=cfg.replay_buffer.batch_size,
        her_ratio=float(cfg.her.ratio), strategy=str(cfg.her.strategy),
        learning_starts=cfg.collector.learning_starts, device=storage_device(ctx), generator=ctx.rb_generator,
    )


# -- config checks ---------------------------------------------------------------------------------

def _check_split(cfg: DictConfig) -> None:
    SourceSplitReplayBuffer._check_batch_size(cfg.replay_buffer.batch_size)
    if cfg.replay_buffer.store not in ("loss", "all"):
        raise ValueError(f"replay_buffer.store={cfg.replay_buffer.store!r}: use loss (what the loss reads) or all.")


def _check_her(cfg: DictConfig) -> None:
    if cfg.her.strategy not in ("future", "final", "episode", "random"):
        raise ValueError(f"her.strategy={cfg.her.strategy!r}: use future, final, episode or random.")


def _check_herpa(cfg: DictConfig) -> None:
    _check_split(cfg)


def _check_rlingua(cfg: DictConfig) -> None:
    _check_her(cfg)
    if cfg.rlingua.base not in ("td3", "sac"):
        raise ValueError(f"rlingua.base={cfg.rlingua.base!r}: use td3 (RLingua's own) or sac.")


def _rlingua_agent(cfg: DictConfig) -> str:
    return str(cfg.rlingua.base)


def _imitation(cfg: DictConfig, base_loss: LossModule, actor) -> LossModule:
    """RLingua's ``imitation_weight * mean ||mu(s) - a_H||^2`` over heuristic rows."""
    return ImitationRegularizedLoss(base_loss, actor, weight=float(cfg.rlingua.imitation_weight))


@dataclass(frozen=True)
class Method:
    """One method: how it collects, which buffers and loss it uses, its defaults and checks.

    Args:
        name: the ``method=`` value (and the start of its run label).
        description: one line for tables and ``--help`` texts.
        collect: ``(ctx, actor, explore) -> policy`` run by the collector (``None``: no learning).
        replay: ``(ctx, base_loss) -> buffer`` (:func:`split_replay`, :func:`her_replay`).
        agent: ``"sac"``, ``"td3"``, or ``cfg -> "sac" | "td3"``.
        wrap_loss: ``(cfg, base_loss, actor) -> loss`` for an extra term (RLingua's imitation).
        norm_heuristic_share: the heuristic's share of the steps that fit the input normaliser
            (0 for methods that never see the heuristic).
        target_update: ``optim.target_update=auto`` resolves to this (``"hard"`` / ``"soft"``).
        segments: whether ``relay.num_segments`` applies (the run label gains ``-seg<n>``).
        phase_rewards: whether ``phase_reward=true`` applies (learning methods only).
        validate: ``cfg -> None`` raising ``ValueError`` naming the field to fix.
        make_loss: ``(cfg, env, actor, qvalue, ctx) -> (base_loss, loss)`` for a loss other than
            SAC/TD3 (the IL methods; ``ctx`` is ``None`` when a checkpoint's actor is rebuilt).
        category: its group in Table I: ``IL``, ``RL``, ``RL+Heu`` or ``Heuristic``.
        optim_rates: ``cfg -> {"extra_lr": ..., "actor_lr": ...}`` for the optimiser (the IL methods).

    Examples:
        >>> m = Method("sherpa_soft", "SHERPA with Polyak targets", collect=relay_policy,
        ...            replay=split_replay, target_update="soft", segments=True)
        >>> m.learns, m.agent_kind(None)
        (True, 'sac')
    """

    name: str
    description: str
    collect: Callable | None = None
    replay: Callable | None = None
    agent: str | Callable[[DictConfig], str] = "sac"
    wrap_loss: Callable | None = None
    norm_heuristic_share: float = 0.5
    target_update: str = "hard"
    segments: bool = False
    phase_rewards: bool = True
    validate: Callable[[DictConfig], None] | None = None
    make_loss: Callable | None = None
    category: str = "RL"
    optim_rates: Callable[[DictConfig], dict] | None = None

    @property
    def learns(self) -> bool:
        return self.collect is not None

    def agent_kind(self, cfg: DictConfig | None) -> str:
        return self.agent(cfg) if callable(self.agent) else self.agent

    def check(self, cfg: DictConfig) -> None:
        if self.validate is not None:
            self.validate(cfg)


#: the registry: name -> :class:`Method`
METHODS: dict[str, Method] = {}


def register_method(method: Method, replace: bool = False, config_group: bool = True) -> Method:
    """Adds ``method`` to the registry (``replace=True`` to redefine a name); returns it.

    With ``config_group`` it also becomes an option of Hydra's ``method`` config group
    (``method=<name>`` on the command line) through the ConfigStore. The built-in methods have
    theirs as files (``recipes/config/method/<name>.yaml``, which document their knobs) and are
    registered with ``config_group=False``; a method with a file of its own should be too (Hydra
    warns when a file and a ConfigStore entry share a name).
    """
    if not re.fullmatch(r"[a-z][a-z0-9_]*", method.name):
        raise ValueError(f"method name {method.name!r}: use lower-case letters, digits and '_' (it names run directories).")
    if method.name in METHODS and not replace:
        raise ValueError(f"method {method.name!r} is already registered (pass replace=True to redefine it).")
    if method.learns and method.replay is None:
        raise ValueError(f"method {method.name!r} collects but has no replay builder.")
    METHODS[method.name] = method
    if config_group:
        ConfigStore.instance().store(group="method", name=method.name, node={"method": method.name},
                                     package="_global_")
    return method


def unregister_method(name: str) -> Method:
    """Removes a method from the registry (and its config group option); returns it."""
    method = METHODS.pop(name)
    ConfigStore.instance().repo.get("method", {}).pop(f"{name}.yaml", None)
    return method


def method_names() -> tuple[str, ...]:
    """The registered method names, in registration order."""
    return tuple(METHODS)


def get_method(name: str) -> Method:
    """The registered :class:`Method` called ``name``; a ``ValueError`` lists the known ones."""
    try:
        return METHODS[str(name)]
    except KeyError:
        raise ValueError(f"Unknown method {name!r}. Methods: {', '.join(METHODS)}.") from None


for _m in (
    Method("sherpa", "relay of actor and heuristic segments, D_H/D_RL split, SAC", collect=relay_policy,
           replay=split_replay, segments=True, validate=_check_split, category="RL+Heu"),
    Method("herpa", "step-wise heuristic injection (herpa.prob), D_H/D_RL split, SAC", collect=stepwise_policy,
           replay=split_replay, validate=_check_herpa, category="RL+Heu"),
    Method("rlingua", "decaying step-wise injection, HER, TD3/SAC + imitation", collect=decaying_policy,
           replay=her_replay, agent=_rlingua_agent, wrap_loss=_imitation, target_update="soft",
           validate=_check_rlingua, category="RL+Heu"),
    Method("sac_her", "SAC with hindsight relabelling", collect=actor_policy, replay=her_replay,
           norm_heuristic_share=0.0, target_update="soft", validate=_check_her),
    Method("td3_her", "TD3 with hindsight relabelling", collect=actor_policy, replay=her_replay, agent="td3",
           norm_heuristic_share=0.0, target_update="soft", validate=_check_her),
    Method("heuristic", "the heuristic alone (no learning)", phase_rewards=False, category="Heuristic"),
):
    register_method(_m, config_group=False)  # their config group files: recipes/config/method/


def make_actor_and_losses(
    cfg: DictConfig,
    env: EnvBase,
    device: torch.device | str = "cpu",
    fit_norms: Callable[[list[nn.Module], float], int] | None = None,
    ctx: BuildContext | None = None,
) -> tuple[nn.Module, LossModule, LossModule, int]:
    """The method's actor, its base loss (SAC or TD3) and the loss it trains (with the method's
    ``wrap_loss`` term); what :func:`build_method` trains and what
    :func:`~torchrl_sherpa.training.load_actor` rebuilds to load a checkpoint into.

    ``fit_norms(modules, heuristic_share)`` is called once the actor and critic exist and before
    the loss copies them (its target and vmapped critic copies take the fitted statistics).

    Returns:
        ``(actor, base_loss, loss, norm_frames)``; ``norm_frames`` is what ``fit_norms`` used.
    """
    method = get_method(cfg.method)
    hidden, act, obs_norm = tuple(cfg.network.hidden), cfg.network.activation, bool(cfg.network.obs_norm)
    qvalue = make_qvalue(env, hidden, act, device=device, obs_norm=obs_norm, layer_norm=cfg.network.critic_layer_norm)
    td3 = method.agent_kind(cfg) == "td3"
    actor = (make_td3_actor if td3 else make_sac_actor)(env, hidden, act, device=device, obs_norm=obs_norm)
    norm_frames = fit_norms([actor, qvalue], method.norm_heuristic_share) if fit_norms is not None else 0
    if method.make_loss is not None:  # its own loss (the IL methods); ctx: its data, when training
        base_loss, loss = method.make_loss(cfg, env, actor, qvalue, ctx)
        return actor, base_loss, loss, norm_frames
    if td3:
        base_loss = make_td3_loss(
            actor, qvalue, env, gamma=cfg.optim.gamma, policy_noise=cfg.td3.policy_noise, noise_clip=cfg.td3.noise_clip
        )
    else:
        base_loss = make_sac_family_loss(cfg, actor, qvalue)  # SAC, or REDQ's ensemble; MC bound
    loss = base_loss if method.wrap_loss is None else method.wrap_loss(cfg, base_loss, actor)
    if method.wrap_loss is None and float(cfg.bc.weight) > 0:  # bc.* (beyond the paper)
        loss = ImitationRegularizedLoss(base_loss, actor, weight=float(cfg.bc.weight), q_filter=bool(cfg.bc.q_filter),
                                        decay_frames=int(cfg.bc.decay_frames))
    return actor, base_loss, loss, norm_frames


def build_method(ctx: BuildContext) -> MethodParts:
    """The components of ``ctx.cfg.method`` (see the module table).

    Raises:
        ValueError: for a method that does not learn or does not exist.
    """
    cfg = ctx.cfg
    method = get_method(cfg.method)
    if not method.learns:
        raise ValueError(f"build_method: {method.name!r} learns nothing (no collection policy, no loss).")
    actor, base_loss, loss, norm_frames = make_actor_and_losses(cfg, ctx.env, ctx.device, ctx.fit_norms, ctx)
    delayed: dict[str, int] = {}
    if method.agent_kind(cfg) == "td3":
        explore = make_td3_exploration(actor, ctx.env, sigma=cfg.td3.exploration_noise)
        # the actor term (and an imitation term on it) enters the gradient every k-th update
        delayed = {k: int(cfg.td3.policy_delay) for k in ("loss_actor", "loss_imitation")}
    else:
        explore = actor  # SAC explores by sampling its own distribution
    return MethodParts(
        actor=actor,
        policy=method.collect(ctx, actor, explore),
        loss=loss,
        base_loss=base_loss,
        replay=method.replay(ctx, base_loss),
        delayed_terms=delayed,
        norm_frames=norm_frames,
    )


#: names this module had before the registry, and what replaces each
_REPLACED = {
    "LEARNING_METHODS": "[m.name for m in METHODS.values() if m.learns]",
    "SOURCE_SPLIT_METHODS": "get_method(name).replay is split_replay",
    "uses_td3": "get_method(cfg.method).agent_kind(cfg) == 'td3'",
    "default_target_update": "get_method(name).target_update",
    "validate_method_config": "torchrl_sherpa.training.validate_config (it runs the method's own checks)",
}


def __getattr__(name: str):
    if name in _REPLACED:
        raise ImportError(f"torchrl_sherpa.training.methods.{name} was replaced by the method registry: use "
                          f"{_REPLACED[name]}.")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
