"""Each method is a small set of components on the same Trainer: policy, buffers, loss.

======== ==================================== ===================== ===========================
method   collection policy                    replay                loss
======== ==================================== ===================== ===========================
sherpa   :class:`RelayPolicy` (segments)      D_H / D_RL, B/2 each  SAC
herpa    :class:`StepwiseInjectionPolicy` p   D_H / D_RL, B/2 each  SAC
rlingua  step-wise injection, p decaying      one HER buffer        TD3 (or SAC) + imitation
sac_her  the SAC actor                        one HER buffer        SAC
td3_her  TD3 actor + Gaussian noise           one HER buffer        TD3
======== ==================================== ===================== ===========================

``method=heuristic`` learns nothing and has no parts (see :func:`~torchrl_sherpa.training.train`).
:func:`build_method` returns a :class:`MethodParts`; :func:`~torchrl_sherpa.training.build_run`
plugs them into the one loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import torch
from omegaconf import DictConfig
from torch import nn
from torchrl.envs import EnvBase
from torchrl.objectives import LossModule

from torchrl_sherpa.envs import task_spec
from torchrl_sherpa.her import HERReplay
from torchrl_sherpa.objectives import ImitationRegularizedLoss
from torchrl_sherpa.relay import RelayPolicy, StepwiseInjectionPolicy
from torchrl_sherpa.replay import SourceSplitReplayBuffer, make_source_buffers
from torchrl_sherpa.training.factories import (
    make_qvalue,
    make_sac_actor,
    make_sac_loss,
    make_td3_actor,
    make_td3_exploration,
    make_td3_loss,
)

__all__ = [
    "LEARNING_METHODS", "LinearDecay", "MethodParts", "build_method", "default_target_update",
    "make_actor_and_losses", "uses_td3",
]

#: methods that learn (``heuristic`` is the seventh, learning-free, method)
LEARNING_METHODS = ("sherpa", "herpa", "rlingua", "sac_her", "td3_her")
#: methods that route by source into D_H / D_RL (the others store one HER buffer)
SOURCE_SPLIT_METHODS = ("sherpa", "herpa")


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
        norm_frames: env steps spent fitting the input normalisers (see :func:`build_method`).
        schedule: the injection schedule, if any (advanced by collected frames).
    """

    actor: Any
    policy: Any
    loss: LossModule
    base_loss: LossModule
    replay: Any
    delayed_terms: dict[str, int] = field(default_factory=dict)
    norm_frames: int = 0
    schedule: Callable[[int], float] | None = None


def default_target_update(method: str) -> str:
    """``optim.target_update=auto``: the paper's hard update every 128 steps for SHERPA/HERPA
    (§V: "critical"), Polyak averaging for the HER baselines (as HER is known to work)."""
    return "hard" if method in SOURCE_SPLIT_METHODS else "soft"


def _her_replay(cfg: DictConfig, generator: torch.Generator) -> HERReplay:
    return HERReplay.make(
        cfg.env.task,
        capacity=cfg.replay_buffer.size,
        batch_size=cfg.replay_buffer.batch_size,
        her_ratio=float(cfg.her.ratio),
        strategy=str(cfg.her.strategy),
        learning_starts=cfg.collector.learning_starts,
        generator=generator,
    )


def uses_td3(cfg: DictConfig) -> bool:
    """Whether ``cfg.method`` learns a TD3 agent (``td3_her``, ``rlingua`` with ``rlingua.base=td3``)."""
    return cfg.method == "td3_her" or (cfg.method == "rlingua" and cfg.rlingua.base == "td3")


def make_actor_and_losses(
    cfg: DictConfig,
    env: EnvBase,
    device: torch.device | str = "cpu",
    fit_norms: Callable[[list[nn.Module], float], int] | None = None,
) -> tuple[nn.Module, LossModule, LossModule, int]:
    """The method's actor, its base loss (SAC or TD3) and the loss it trains (RLingua's imitation
    term on top of the base loss); what :func:`build_method` trains and what
    :func:`~torchrl_sherpa.training.load_actor` rebuilds to load a checkpoint into.

    Returns:
        ``(actor, base_loss, loss, norm_frames)``; ``norm_frames`` is what ``fit_norms`` used (0
        without it). See :func:`build_method` for ``fit_norms``.
    """
    hidden, act, obs_norm = tuple(cfg.network.hidden), cfg.network.activation, bool(cfg.network.obs_norm)
    qvalue = make_qvalue(env, hidden, act, device=device, obs_norm=obs_norm)
    td3 = uses_td3(cfg)
    actor = (make_td3_actor if td3 else make_sac_actor)(env, hidden, act, device=device, obs_norm=obs_norm)
    norm_frames = 0
    if fit_norms is not None:  # before the loss copies the networks
        norm_frames = fit_norms([actor, qvalue], 0.0 if cfg.method in ("sac_her", "td3_her") else 0.5)
    if td3:
        base_loss = make_td3_loss(
            actor, qvalue, env, gamma=cfg.optim.gamma, policy_noise=cfg.td3.policy_noise, noise_clip=cfg.td3.noise_clip
        )
    else:
        base_loss = make_sac_loss(actor, qvalue, gamma=cfg.optim.gamma, alpha_init=cfg.optim.alpha_init)
    loss = base_loss
    if cfg.method == "rlingua":
        loss = ImitationRegularizedLoss(base_loss, actor, weight=float(cfg.rlingua.imitation_weight))
    return actor, base_loss, loss, norm_frames


def build_method(
    cfg: DictConfig,
    env: EnvBase,
    heuristic,
    device: torch.device,
    generator: torch.Generator,
    rb_generator: torch.Generator,
    fit_norms: Callable[[list[nn.Module], float], int] | None = None,
) -> MethodParts:
    """The components of ``cfg.method`` on ``env`` (see the module table).

    ``fit_norms(modules, heuristic_prob)`` is called once the actor and critic exist and before
    the loss copies them (its target and vmapped critic copies take the fitted statistics);
    ``heuristic_prob`` is the heuristic's share of the fitting steps: 0 for the baselines that
    never see the heuristic, 1/2 otherwise. It returns the env steps it used.

    Raises:
        ValueError: for a method that does not learn or does not exist.
    """
    method = cfg.method
    if method not in LEARNING_METHODS:
        raise ValueError(f"build_method: {method!r} is not a learning method ({', '.join(LEARNING_METHODS)}).")
    actor, base_loss, loss, norm_frames = make_actor_and_losses(cfg, env, device, fit_norms)
    max_steps = task_spec(cfg.env.task).max_episode_steps
    if uses_td3(cfg):
        explore = make_td3_exploration(actor, env, sigma=cfg.td3.exploration_noise)
        delayed = {"loss_actor": int(cfg.td3.policy_delay)}
        if method == "rlingua":  # the imitation term belongs to the (delayed) actor update
            delayed["loss_imitation"] = delayed["loss_actor"]
    else:
        explore = actor  # SAC explores by sampling its own distribution
        delayed = {}

    if method == "sherpa":
        policy = RelayPolicy(
            actor, heuristic, num_segments=cfg.relay.num_segments, max_episode_steps=max_steps,
            generator=generator,
        )
    elif method == "herpa":
        policy = StepwiseInjectionPolicy(actor, heuristic, prob=float(cfg.herpa.prob), generator=generator)
    elif method == "rlingua":
        r = cfg.rlingua
        schedule = LinearDecay(
            float(r.prob_start), float(r.prob_end), int(float(r.decay_fraction) * cfg.collector.total_frames)
        )
        policy = StepwiseInjectionPolicy(explore, heuristic, prob=schedule, generator=generator)
    else:
        policy = explore

    if method in SOURCE_SPLIT_METHODS:
        d_h, d_rl = make_source_buffers(cfg.replay_buffer.size, generator=rb_generator)
        store = cfg.replay_buffer.get("store", "loss")
        replay = SourceSplitReplayBuffer(
            d_h, d_rl, cfg.replay_buffer.batch_size, learning_starts=cfg.collector.learning_starts,
            keys=list(base_loss.in_keys) if store == "loss" else None,
        )
    else:
        replay = _her_replay(cfg, rb_generator)

    return MethodParts(
        actor=actor,
        policy=policy,
        loss=loss,
        base_loss=base_loss,
        replay=replay,
        delayed_terms=delayed,
        norm_frames=norm_frames,
        schedule=getattr(policy, "prob", None) if method == "rlingua" else None,
    )


def validate_method_config(cfg: DictConfig) -> None:
    """Method-specific checks, each naming the field to fix."""
    method = cfg.method
    if method in SOURCE_SPLIT_METHODS:
        SourceSplitReplayBuffer._check_batch_size(cfg.replay_buffer.batch_size)
        if cfg.replay_buffer.get("store", "loss") not in ("loss", "all"):
            raise ValueError(
                f"replay_buffer.store={cfg.replay_buffer.store!r}: use loss (what the loss reads) or all."
            )
    if method in ("rlingua", "sac_her", "td3_her"):
        ratio = float(cfg.her.ratio)
        if not 0.0 <= ratio <= 1.0:
            raise ValueError(f"her.ratio={ratio} must be in [0, 1] (0.8 = k 4 future goals per real one).")
        if cfg.her.strategy not in ("future", "final", "episode", "random"):
            raise ValueError(f"her.strategy={cfg.her.strategy!r}: use future, final, episode or random.")
        if cfg.env.num_envs > 1 and cfg.collector.frames_per_batch // cfg.env.num_envs < 1:
            raise ValueError("collector.frames_per_batch must give every env at least one frame per batch.")
    if method == "herpa" and not 0.0 <= float(cfg.herpa.prob) <= 1.0:
        raise ValueError(f"herpa.prob={cfg.herpa.prob} must be in [0, 1].")
    if method == "rlingua":
        r = cfg.rlingua
        if r.base not in ("td3", "sac"):
            raise ValueError(f"rlingua.base={r.base!r}: use td3 (RLingua's own) or sac.")
        for name in ("prob_start", "prob_end"):
            if not 0.0 <= float(r[name]) <= 1.0:
                raise ValueError(f"rlingua.{name}={r[name]} must be in [0, 1].")
        if not 0.0 <= float(r.decay_fraction) <= 1.0:
            raise ValueError(f"rlingua.decay_fraction={r.decay_fraction} must be in [0, 1].")
        if float(r.imitation_weight) < 0:
            raise ValueError(f"rlingua.imitation_weight={r.imitation_weight} must be >= 0.")
    if method in ("td3_her",) or (method == "rlingua" and cfg.rlingua.base == "td3"):
        if int(cfg.td3.policy_delay) < 1:
            raise ValueError(f"td3.policy_delay={cfg.td3.policy_delay} must be >= 1.")
