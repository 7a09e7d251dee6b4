"""Options beyond the paper (issue "learn faster"), each off by default and each one config field.

================================ ============================================================
field                            what it changes
================================ ============================================================
``relay.switch_horizon``         draw ``t_s`` from ``U(1, h-1)``: ``null`` (paper, ``h = l``), an
                                 int, or ``auto`` (the heuristic's median steps to success,
                                 measured on ``relay.horizon_episodes`` episodes before training)
``value.mc_bound``               ``off`` | ``heuristic`` | ``all``: TD targets of those rows
                                 bounded below by their segment's own return
                                 (:mod:`torchrl_sherpa.returns`)
``value.n_step``                 n-step targets (TD(0) with ``γ^k``) cut where a segment or an
                                 episode ends, on ``value.n_step_rows`` (all | heuristic | actor)
``value.target_clip``            TD targets clamped to ``[floor, ceiling] / (1 - γ)``
                                 (``value.reward_floor``, ``value.reward_ceiling``, +1 on the
                                 ceiling with phase rewards, which pay at most 1 a step)
``her.split_relabel``            ``off`` | ``actor`` | ``all``: hindsight future-goal copies of
                                 those rows stored beside them, keeping the exact split
                                 (:class:`~torchrl_sherpa.her.StoredFutureGoals`)
``bc.weight``, ``bc.q_filter``   an imitation term on the heuristic's rows (RLingua's); with
                                 ``bc.q_filter`` (the default) a row is kept only where the
                                 critics value the heuristic's action at least as the actor's
                                 (Q-filter, Nair et al. 2018); the paper has none.
``bc.decay_frames``              the term's weight falls linearly to 0 over that many frames
``network.critic_layer_norm``    LayerNorm after every hidden layer of the critics (RLPD)
``network.num_critics``          critics in the ensemble; above 2 the loss is TorchRL's
                                 ``REDQLoss``: the target takes the min over a random subset of
                                 ``network.critic_subset`` critics, the actor their mean (REDQ/RLPD)
``optim.autocast``               ``bf16``: the loss forward under ``torch.autocast``
``replay_buffer.batch_size``,    (existing fields) cheaper or more updates per env step
``optim.utd_ratio``
================================ ============================================================

Presets (``recipes/config/preset/<name>.yaml``, ``+preset=<name>``) set several at once and put
``@<name>`` into the run label, so a lever's runs never share a directory with the paper's.
``method=sherpa`` with no preset is the paper's reading (``tests/test_levers.py`` pins it).

Examples:
    >>> from torchrl_sherpa.training.config import make_config
    >>> uses_redq(make_config(["network.num_critics=10"])), uses_redq(make_config([]))
    (True, False)
"""

from __future__ import annotations

import logging
import statistics
from dataclasses import dataclass, field
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import EnvBase
from torchrl.objectives import LossModule, REDQLoss
from torchrl.envs.utils import ExplorationType

from torchrl_sherpa.her import StoredFutureGoals, make_goal_reward_fn
from torchrl_sherpa.relay import ACTOR, HEURISTIC
from torchrl_sherpa.returns import MC_RETURN_KEY, NStepSegments, SegmentReturns, add_mc_bound, add_target_clip
from torchrl_sherpa.training.factories import make_sac_loss

__all__ = [
    "BCConfig", "PRESET_DIR", "load_preset", "preset_names", "AUTOCAST_DTYPES", "MC_BOUND_SOURCES", "autocast_dtype", "check_levers", "make_sac_family_loss",
    "split_extra_keys", "split_episode_fn", "measure_switch_horizon", "target_clip_range", "uses_redq",
]

log = logging.getLogger(__name__)

#: ``value.mc_bound`` -> the sources whose targets are bounded
MC_BOUND_SOURCES = {"off": (), "heuristic": (HEURISTIC,), "all": (HEURISTIC, ACTOR)}
#: ``value.n_step_rows`` -> the sources whose rows take n-step targets
N_STEP_SOURCES = {"all": (HEURISTIC, ACTOR), "heuristic": (HEURISTIC,), "actor": (ACTOR,)}
#: ``her.split_relabel`` -> the sources whose rows get hindsight copies
SPLIT_RELABEL_SOURCES = {"off": (), "actor": (ACTOR,), "all": (ACTOR, HEURISTIC)}
#: ``optim.autocast`` -> dtype
AUTOCAST_DTYPES = {"off": None, "bf16": torch.bfloat16}


@dataclass
class BCConfig:
    """``bc.*``, a departure from the paper (whose SHERPA clones no behaviour): RLingua's imitation
    term on the heuristic's rows of the D_H/D_RL split, Q-filtered by default
    (:class:`~torchrl_sherpa.objectives.ImitationRegularizedLoss`)."""

    #: 0 (paper: off) | the coefficient of mean ||mu(s) - a_H||^2 over heuristic rows
    weight: float = field(default=0.0, metadata={"range": (0, None, False)})
    q_filter: bool = True  #: imitate a row only where min Q(s, a_H) >= min Q(s, mu(s)) (Nair et al., 2018)
    #: 0 (constant) | the weight falls linearly to 0 over the first decay_frames collected frames
    decay_frames: int = field(default=0, metadata={"range": (0, None, False)})


#: the ``preset`` config group (``+preset=<name>``): options beyond the paper, several at once
PRESET_DIR = Path(__file__).resolve().parents[2] / "recipes" / "config" / "preset"


def preset_names() -> tuple[str, ...]:
    """The presets of :data:`PRESET_DIR` (empty outside a source checkout)."""
    return tuple(sorted(p.stem for p in PRESET_DIR.glob("*.yaml")))


def load_preset(name: str) -> DictConfig:
    """The overrides of ``recipes/config/preset/<name>.yaml``; a ``ValueError`` lists the presets."""
    path = PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"+preset={name!r}: no such preset; presets: {', '.join(preset_names()) or '(none found)'}.")
    return OmegaConf.load(path)


def uses_redq(cfg: DictConfig) -> bool:
    """Whether the critic ensemble is larger than SAC's twin (the loss is then ``REDQLoss``)."""
    return int(cfg.network.num_critics) > 2


def autocast_dtype(cfg: DictConfig) -> torch.dtype | None:
    return AUTOCAST_DTYPES[str(cfg.optim.autocast)]


def check_levers(cfg: DictConfig, method, split: bool) -> None:
    """The checks of the options above, naming the field (called by ``validate_config``;
    ``split``: whether ``method`` fills the D_H/D_RL split buffers)."""
    for name, value, allowed in (
        ("value.mc_bound", cfg.value.mc_bound, tuple(MC_BOUND_SOURCES)),
        ("optim.autocast", cfg.optim.autocast, tuple(AUTOCAST_DTYPES)),
        ("her.split_relabel", cfg.her.split_relabel, tuple(SPLIT_RELABEL_SOURCES)),
        ("value.n_step_rows", cfg.value.n_step_rows, tuple(N_STEP_SOURCES)),
    ):
        if str(value) not in allowed:
            raise ValueError(f"{name}={value!r}: use one of {', '.join(allowed)}.")
    h = cfg.relay.switch_horizon
    if h is not None:
        if not method.segments:
            raise ValueError(f"relay.switch_horizon={h!r} applies to the relay of method=sherpa, not {method.name}.")
        if h != "auto" and (isinstance(h, bool) or not isinstance(h, int) or h < max(2, cfg.relay.num_segments)):
            raise ValueError(f"relay.switch_horizon={h!r}: use null (the episode length, the paper), auto, "
                             f"or an integer >= max(2, relay.num_segments={cfg.relay.num_segments}).")
    if cfg.value.mc_bound != "off":
        if not split or method.agent_kind(cfg) != "sac":
            raise ValueError(f"value.mc_bound={cfg.value.mc_bound!r} needs a SAC method with the D_H/D_RL split "
                             f"(sherpa, herpa); {method.name} relabels goals or trains TD3, where a stored return "
                             "no longer matches the target's reward.")
        if not 0.0 <= cfg.optim.gamma < 1.0:
            raise ValueError(f"value.mc_bound needs optim.gamma < 1 (its tail is reward_floor / (1 - gamma)); got {cfg.optim.gamma}.")
    if cfg.value.target_clip:
        if method.make_loss is not None or method.agent_kind(cfg) != "sac":
            what = "has a loss of its own" if method.make_loss is not None else f"trains {method.agent_kind(cfg).upper()}"
            raise ValueError(f"value.target_clip clamps SAC's TD(0) target; {method.name} {what}.")
        if not 0.0 <= cfg.optim.gamma < 1.0 or not cfg.value.reward_floor < cfg.value.reward_ceiling:
            raise ValueError(f"value.target_clip needs optim.gamma < 1 (got {cfg.optim.gamma}) and value.reward_floor "
                             f"< value.reward_ceiling (got {cfg.value.reward_floor}, {cfg.value.reward_ceiling}).")
    if cfg.her.split_relabel != "off":
        if not split:
            raise ValueError(f"her.split_relabel={cfg.her.split_relabel!r} relabels inside the D_H/D_RL split "
                             f"(sherpa, herpa); {method.name} has its own HER buffer (her.ratio, her.strategy).")
        if not 0.0 < float(cfg.her.ratio) < 1.0 or cfg.her.strategy != "future":
            raise ValueError(f"her.split_relabel stores ratio/(1-ratio) future-goal copies: it needs 0 < her.ratio < 1 "
                             f"(got {cfg.her.ratio}) and her.strategy=future (got {cfg.her.strategy!r}).")
    if cfg.value.n_step > 1:
        if not split or method.agent_kind(cfg) != "sac":
            raise ValueError(f"value.n_step={cfg.value.n_step} needs a SAC method with the D_H/D_RL split (sherpa, herpa).")
        if uses_redq(cfg) or cfg.her.split_relabel != "off":
            raise ValueError(f"value.n_step={cfg.value.n_step} does not combine with network.num_critics > 2 (REDQLoss "
                             "drops steps_to_next_obs) or her.split_relabel (a relabelled copy has one-step rewards).")
    if float(cfg.bc.weight) > 0 and (not split or method.wrap_loss is not None):
        raise ValueError(f"bc.weight={cfg.bc.weight} imitates the heuristic's rows of the D_H/D_RL split (sherpa, "
                         f"herpa); {method.name} " + ("has its own imitation term (rlingua.imitation_weight)."
                                                      if method.wrap_loss is not None else "has no such split."))
    if int(cfg.bc.decay_frames) > 0 and not float(cfg.bc.weight) > 0:
        raise ValueError(f"bc.decay_frames={cfg.bc.decay_frames} decays the imitation term, but bc.weight="
                         f"{cfg.bc.weight} turns it off: set bc.weight > 0, or bc.decay_frames=0.")
    if float(cfg.bc.weight) > 0 and cfg.her.split_relabel == "all":
        raise ValueError("bc.weight > 0 with her.split_relabel=all would imitate the heuristic's actions under "
                         "hindsight goals it did not choose them for: use her.split_relabel=actor or off.")
    if cfg.compile.fused is True and (method.agent_kind(cfg) != "sac" or method.make_loss is not None or uses_redq(cfg)):
        why = ("trains TD3" if method.agent_kind(cfg) != "sac" else "builds its own loss" if method.make_loss is not None
               else f"uses REDQLoss (network.num_critics={cfg.network.num_critics})")
        raise ValueError(f"compile.fused=true computes SAC's twin-critic loss on plain tensors; {method.name} {why}. "
                         "Use compile.fused=false.")
    n = cfg.network
    if n.obs_norm_running and (not n.obs_norm or method.make_loss is not None):
        # (with collector.asynchronous=true the worker's actor takes the merged statistics, buffers
        # of the policy, with the learner's weights after every batch)
        why = ("needs network.obs_norm=true" if not n.obs_norm
               else f"is for the actor-critic methods; {method.name} fits its own normalisers on its demonstrations")
        raise ValueError(f"network.obs_norm_running=true {why}.")
    if uses_redq(cfg) and method.agent_kind(cfg) != "sac":
        raise ValueError(f"network.num_critics={cfg.network.num_critics} (REDQ) needs a SAC method; {method.name} "
                         "trains TD3. Use network.num_critics=2.")
    if uses_redq(cfg) and not 1 <= cfg.network.critic_subset < cfg.network.num_critics:
        raise ValueError(f"network.critic_subset={cfg.network.critic_subset} must be in [1, "
                         f"network.num_critics - 1 = {cfg.network.num_critics - 1}].")


def make_sac_family_loss(cfg: DictConfig, actor, qvalue) -> LossModule:
    """SAC's loss (twin critics) or, with ``network.num_critics > 2``, TorchRL's ``REDQLoss``
    (same l2 critic loss, learned α without REDQ's default clamp to [0.1, 10]); with
    ``value.mc_bound`` its TD(0) target bounded (:func:`~torchrl_sherpa.returns.add_mc_bound`)."""
    if uses_redq(cfg):
        loss = REDQLoss(
            actor_network=actor, qvalue_network=qvalue, num_qvalue_nets=int(cfg.network.num_critics),
            sub_sample_len=int(cfg.network.critic_subset), loss_function="l2", alpha_init=cfg.optim.alpha_init,
            min_alpha=1e-8, max_alpha=1e8, delay_qvalue=True,
        )
        loss.make_value_estimator(gamma=cfg.optim.gamma)
        # REDQ samples the log-probabilities it needs; the stored data need not carry them
        loss.in_keys = [k for k in loss.in_keys if k != loss.tensor_keys.sample_log_prob]
    else:
        loss = make_sac_loss(actor, qvalue, gamma=cfg.optim.gamma, alpha_init=cfg.optim.alpha_init,
                             fused=cfg.compile.fused in (True, "auto"))
    if cfg.value.mc_bound != "off":
        add_mc_bound(loss)
    if cfg.value.target_clip:
        add_target_clip(loss, *target_clip_range(cfg))
    return loss


def target_clip_range(cfg: DictConfig) -> tuple[float, float]:
    """``[reward_floor, reward_ceiling] / (1 - γ)``, the ceiling raised by 1 with phase rewards
    (their conditions are mutually exclusive, so at most one pays on a step): the range of every
    discounted return, which ``value.target_clip`` clamps the TD targets to.

    Examples:
        >>> from torchrl_sherpa.training.config import make_config
        >>> target_clip_range(make_config(["optim.gamma=0.95"]))
        (-20.0, 0.0)
        >>> target_clip_range(make_config(["optim.gamma=0.95", "phase_reward=true"]))
        (-20.0, 20.0)
    """
    scale = 1.0 / (1.0 - float(cfg.optim.gamma))
    ceiling = float(cfg.value.reward_ceiling) + (1.0 if cfg.phase_reward else 0.0)
    return round(float(cfg.value.reward_floor) * scale, 9), round(ceiling * scale, 9)


def split_episode_fn(cfg: DictConfig, generator: torch.Generator | None = None):
    """What the D_H/D_RL buffer runs on each finished episode: the segment bound
    (``value.mc_bound``), then hindsight copies (``her.split_relabel``); ``None`` when both are off."""
    fns = []
    if cfg.value.mc_bound != "off":
        fns.append(SegmentReturns(cfg.optim.gamma, cfg.value.reward_floor, MC_BOUND_SOURCES[cfg.value.mc_bound]))
    if cfg.value.n_step > 1:  # after the bound, which reads one-step rewards
        fns.append(NStepSegments(cfg.value.n_step, cfg.optim.gamma, N_STEP_SOURCES[cfg.value.n_step_rows]))
    if cfg.her.split_relabel != "off":
        ratio = float(cfg.her.ratio)
        fns.append(StoredFutureGoals(make_goal_reward_fn(cfg.env.task), k=max(1, round(ratio / (1.0 - ratio))),
                                     sources=SPLIT_RELABEL_SOURCES[cfg.her.split_relabel], generator=generator))
    if not fns:
        return None
    if len(fns) == 1:
        return fns[0]

    def chain(seq):
        for fn in fns:
            seq = fn(seq)
        return seq

    return chain


def split_extra_keys(cfg: DictConfig) -> list:
    """The entries the replay must keep for the bound, the n-step targets and the imitation term."""
    bc = ["relay_source"] if float(cfg.bc.weight) > 0 else []
    return ([MC_RETURN_KEY] if cfg.value.mc_bound != "off" else []) + (["steps_to_next_obs"] if cfg.value.n_step > 1 else []) + bc


#: ``relay.switch_horizon=auto`` measures on an env of the task seeded ``seed + HORIZON_SEED_OFFSET``
HORIZON_SEED_OFFSET = 20_000


def measure_switch_horizon(env: EnvBase | DictConfig, heuristic, episodes: int, max_steps: int,
                           num_segments: int) -> int:
    """``relay.switch_horizon=auto``: the heuristic's median steps to success over ``episodes``
    episodes of ``env`` (its failures count as ``max_steps``), clipped to ``[max(2, n), max_steps]``.

    ``env`` may be a run's config: then the episodes are played on an env of its own (the task's,
    seeded ``seed + HORIZON_SEED_OFFSET``), so a fresh start and a resume, whose training env is
    in another state, measure the same (a checkpoint keeps the value too).

    Raises:
        ValueError: when the heuristic succeeds in none of them (there is no handover point to aim at).
    """
    from torchrl_sherpa.envs import make_env
    from torchrl_sherpa.evaluation import evaluate

    if isinstance(env, DictConfig):
        own = make_env(env.env.task, num_envs=1, seed=int(env.seed) + HORIZON_SEED_OFFSET, device="cpu")
        try:
            return measure_switch_horizon(own, heuristic, episodes, max_steps, num_segments)
        finally:
            own.close()
    ev = evaluate(env, heuristic, episodes, max_steps, ExplorationType.RANDOM)
    steps = ev.outcomes["steps_to_success"].tolist()
    if all(s < 0 for s in steps):
        raise ValueError(f"relay.switch_horizon=auto: the heuristic succeeded in none of {len(steps)} episodes, "
                         "so it has no steps to success to aim the handover at; set relay.switch_horizon to an integer.")
    med = statistics.median(s if s >= 0 else max_steps for s in steps)
    horizon = int(min(max(round(med), 2, num_segments), max_steps))
    log.info("relay.switch_horizon=auto: %d (median steps to success of the heuristic over %d episodes)",
             horizon, len(steps))
    return horizon
