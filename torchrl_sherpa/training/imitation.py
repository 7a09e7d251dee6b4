"""The imitation-learning methods of Table I as registry entries: bc, gail, airl, iq_learn,
valuedice, demodice (losses: :mod:`torchrl_sherpa.imitation`; data: :mod:`torchrl_sherpa.demos`).

Each learns from ``demos.episodes`` successful heuristic episodes: the directory
``demos.path`` (written by ``recipes/collect_demos.py``), or, when it is null, demonstrations
collected at the start of the run into ``<run dir>/demos`` (and read back on a resume). They run
on the same Trainer, evaluation, checkpoints, sweeps and report as the RL methods; none reads
the env's reward. The online ones (gail, airl, iq_learn, valuedice) collect with their own
actor into an online buffer and sample half demo rows, half online rows; the offline ones (bc,
demodice) still step the env with their actor, so that their curves share the env-step axis
(one update per env step at ``optim.utd_ratio=1``), but store none of it.

Examples:
    >>> from torchrl_sherpa.training import get_method
    >>> get_method("gail").replay is demo_replay, get_method("bc").target_update
    (True, 'none')
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import torch
from omegaconf import DictConfig
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_sherpa.counts import is_count
from torchrl_sherpa.demos import (
    DemoError, DemoReplay, check_demo_dir_free, collect_demos, demo_buffer, load_demos, load_manifest, observation_layout,
    save_demos,
)
from torchrl_sherpa.envs import POLICY_OBS_KEY, make_env
from torchrl_sherpa.imitation import (
    AdversarialIRLLoss, BCLoss, DemoDICELoss, IQLearnLoss, StateActionNet, StateNet, ValueDICELoss,
)
from torchrl_sherpa.normalization import RunningNorm
from torchrl_sherpa.training.factories import _activation, make_sac_loss
from torchrl_sherpa.training.methods import BuildContext, Method, actor_policy, register_method

__all__ = ["DemosConfig", "IL_METHODS", "IL_RATES", "ILConfig", "il_rates", "collect_task_demos", "demo_data", "demo_replay", "make_il_loss"]

log = logging.getLogger(__name__)

#: the IL methods, in Table I's order; ``online``: collects into its own buffer
IL_METHODS = {"bc": False, "gail": True, "airl": True, "iq_learn": True, "valuedice": True, "demodice": False}


@dataclass
class DemosConfig:
    """The demonstrations of the IL methods (paper §IV-B-3: 500 successful heuristic episodes)."""

    #: a directory of recipes/collect_demos.py; null: collected into <run dir>/demos at the start
    path: Optional[str] = None
    episodes: int = 500
    max_tries: Optional[int] = None  #: episodes played at most while collecting (null: 10 x episodes)
    #: episodes of random actions added to the suboptimal data (DemoDICE's union dataset)
    random_episodes: int = 500


@dataclass
class ILConfig:
    """The knobs of the IL losses (their sources and reasons: docs/methods.md)."""

    hidden: List[int] = field(default_factory=lambda: [256, 256])  #: discriminator / ν / g, h layers
    #: their Adam learning rate (null: the method's own, :data:`IL_RATES`: 1e-3 for ValueDICE's ν, else 3e-4)
    lr: Optional[float] = None
    #: the actor's (null: the method's own: 1e-4 for ValueDICE, else optim.lr); lower: two timescales
    actor_lr: Optional[float] = None
    gp_lambda: float = 10.0  #: weight of the gradient penalty of every discriminator and ν
    #: its centre: 1 one-centred (WGAN-GP, the authors'), 0 zero-centred (R1-like: flat f); gail: only 1
    gp_target: float = 1.0
    #: AIRL: clamp log π(a|s) in the logit f - log π to [-c, c] (null: no clamp, the paper's form)
    airl_logp_clip: Optional[float] = None
    chi2_alpha: float = 0.5  #: IQ-Learn's χ² regulariser: 1/(4 α) E[(Q - γV')²]
    iq_temperature: float = 0.01  #: IQ-Learn's fixed entropy temperature (the authors': 0.01)
    valuedice_alpha: float = 0.1  #: ValueDICE's replay mixing weight
    demodice_alpha: float = 0.05  #: DemoDICE's KL weight


#: ``(il.lr, il.actor_lr)`` where the config leaves them null: ValueDICE's ν must outpace its actor
#: (the authors' code: ν 1e-3, actor 1e-5); at equal rates it reached 45% on FetchReach-v4 at
#: 5,000 env steps, with ν 1e-3 and the actor 1e-4 100% (docs/methods.md)
IL_RATES = {"valuedice": (1.0e-3, 1.0e-4)}
_DEFAULT_RATES = (3.0e-4, None)


def il_rates(cfg: DictConfig) -> dict:
    """The optimiser's ``extra_lr`` (discriminator, ν) and ``actor_lr`` for an IL run.

    Examples:
        >>> from torchrl_sherpa.training import make_config
        >>> il_rates(make_config(["method=valuedice"])), il_rates(make_config(["method=gail", "il.lr=1e-3"]))
        ({'extra_lr': 0.001, 'actor_lr': 0.0001}, {'extra_lr': 0.001, 'actor_lr': None})
    """
    lr, actor = IL_RATES.get(str(cfg.method), _DEFAULT_RATES)
    return {"extra_lr": float(cfg.il.lr) if cfg.il.lr is not None else lr,
            "actor_lr": float(cfg.il.actor_lr) if cfg.il.actor_lr is not None else actor}


def _obs_dim(env) -> int:
    return int(env.observation_spec_unbatched[POLICY_OBS_KEY].shape[-1])


def _action_dim(env) -> int:
    return int(env.full_action_spec_unbatched["action"].shape[-1])


def collect_task_demos(
    task: str, out, episodes: int = 500, variant: str = "superior", source: str | None = None,
    seed: int = 0, num_envs: int = 10, max_tries: int | None = None, random_episodes: int = 500, heuristic=None,
) -> dict:
    """Plays the task's heuristic (``variant`` or user ``source``; or the given ``heuristic``)
    into the demo directory ``out`` (:func:`~torchrl_sherpa.demos.collect_demos`,
    :func:`~torchrl_sherpa.demos.save_demos`); returns its manifest. What
    ``recipes/collect_demos.py`` runs, and what an IL run does when ``demos.path`` is null."""
    from torchrl_sherpa.heuristics import build_heuristic
    from torchrl_sherpa.training.labels import heuristic_id

    check_demo_dir_free(out)  # before any episode is played, not after
    if not is_count(num_envs):
        raise DemoError(f"num_envs={num_envs!r}: use 1 or more.")
    if heuristic is None:
        heuristic = build_heuristic(task, variant, source, seed=seed)  # ValueError naming tasks / variants
    env = make_env(task, num_envs=num_envs, seed=seed)
    try:
        demos = collect_demos(env, heuristic, task, episodes, seed, max_tries=max_tries,
                              random_episodes=random_episodes, heuristic_name=heuristic_id(variant, source))
    finally:
        env.close()
    save_demos(demos, out)
    log.info("collected %d demonstrations of %s into %s (heuristic success %.1f%% on the way)",
             demos.episodes, task, out, 100 * demos.manifest["success_rate"])
    return demos.manifest


def demo_data(ctx: BuildContext):
    """The run's demonstrations ``(demos, suboptimal or None)`` as replay buffers (cached on ``ctx``).

    ``demos.path`` is loaded (and checked against the task and the env's layout); without it
    the heuristic is played into ``<run dir>/demos``, or that directory is read back when an
    earlier start of the run wrote it.
    """
    if "demos" in ctx.cache:
        return ctx.cache["demos"]
    cfg = ctx.cfg
    path = cfg.demos.path
    if path is None:
        if ctx.run_dir is None:
            raise DemoError("demos.path is null and the run has no directory to collect demonstrations into.")
        path = Path(ctx.run_dir) / "demos"
        if not (path / "manifest.json").exists():
            collect_task_demos(cfg.env.task, path, int(cfg.demos.episodes), heuristic=ctx.heuristic,
                               variant=str(cfg.heuristic.variant), source=cfg.heuristic.get("source"),
                               seed=int(cfg.seed) + 20_000,
                               num_envs=max(1, int(cfg.eval.num_envs)), max_tries=cfg.demos.max_tries,
                               random_episodes=int(cfg.demos.random_episodes))
    layout = observation_layout(ctx.env.fake_tensordict())
    manifest = load_manifest(path)
    if manifest["episodes"] < int(cfg.demos.episodes):
        raise DemoError(f"{path} holds {manifest['episodes']} episodes; demos.episodes={cfg.demos.episodes} asks for more.")
    demos = load_demos(path, task=cfg.env.task, layout=layout)
    if manifest["episodes"] > int(cfg.demos.episodes):  # the first demos.episodes of them
        data = demos[:]
        ep = data["episode"].reshape(-1)
        demos = demo_buffer(data[torch.isin(ep, ep.unique(sorted=True)[: int(cfg.demos.episodes)])])
    sub = load_demos(path, part="suboptimal") if manifest["suboptimal_rows"] else None
    ctx.cache["demos"] = (demos, sub)
    return ctx.cache["demos"]


def _fit(nets: list[nn.Module], obs: torch.Tensor) -> None:
    """Fits each distinct input normaliser of ``nets`` once (AIRL's g and h share theirs)."""
    norms = {id(m): m for net in nets for m in net.modules() if isinstance(m, RunningNorm)}
    for m in norms.values():
        m.update(obs)


def make_il_loss(cfg: DictConfig, env, actor, qvalue, ctx: BuildContext | None = None):
    """``(base_loss, loss)`` of an IL method: ``base_loss`` owns the target critics (when the
    method has them), ``loss`` is what the Trainer calls. With ``ctx`` the discriminator's,
    ν's and g/h's input normalisers are fitted to the demonstrations (and suboptimal data);
    without it (rebuilding a run to load a checkpoint) they keep their defaults until loaded."""
    name, il, gamma = cfg.method, cfg.il, float(cfg.optim.gamma)
    obs, act, hidden, a = _obs_dim(env), _action_dim(env), tuple(il.hidden), _activation(cfg.network.activation)
    data = None
    if ctx is not None:
        demos, sub = demo_data(ctx)
        data = demos[:][POLICY_OBS_KEY]
        if name == "demodice" and sub is not None:
            data = torch.cat([data, sub[:][POLICY_OBS_KEY]])
    if name == "bc":
        loss = BCLoss(actor)
        return loss, loss
    if name == "iq_learn":
        loss = IQLearnLoss(actor_network=actor, qvalue_network=qvalue, loss_function="l2", alpha_init=il.iq_temperature,
                           fixed_alpha=True, chi2_alpha=il.chi2_alpha)
        loss.make_value_estimator(gamma=gamma)
        return loss, loss
    if name == "gail":
        disc = StateActionNet(obs, act, hidden, a)
        nets = [disc]
        module = TensorDictModule(_Sig(disc.head), in_keys=["disc_observation", "action"], out_keys=["d_logits"])
    elif name == "airl":
        g, h = StateActionNet(obs, act, hidden, a), StateNet(obs, hidden, a)
        h.norm = g.norm  # one normaliser for f = g + γh' - h (fitted once)
        nets = [g, h]
    elif name == "valuedice":
        nets = [StateActionNet(obs, act, hidden, a)]
    else:  # demodice
        nets = [StateActionNet(obs, act, hidden, a), StateNet(obs, hidden, a)]
    if data is not None:
        _fit(nets, data)
    if name in ("gail", "airl"):
        rl = make_sac_loss(actor, qvalue, gamma=gamma, alpha_init=cfg.optim.alpha_init)
        kw = {"discriminator": module, "disc_norm": nets[0].norm} if name == "gail" else {"g": nets[0], "h": nets[1]}
        return rl, AdversarialIRLLoss(rl, actor, kind=name, gamma=gamma, gp_lambda=il.gp_lambda,
                                   gp_target=il.gp_target, logp_clip=il.airl_logp_clip if name == "airl" else None,
                                   **kw)
    if name == "valuedice":
        loss = ValueDICELoss(actor, nets[0], gamma=gamma, alpha=il.valuedice_alpha, gp_lambda=il.gp_lambda,
                             gp_target=il.gp_target)
    else:
        loss = DemoDICELoss(actor, nets[0], nets[1], gamma=gamma, alpha=il.demodice_alpha, gp_lambda=il.gp_lambda,
                            gp_target=il.gp_target)
    return loss, loss


class _Sig(nn.Module):
    """``sigmoid(net(s, a))``: GAIL's discriminator as TorchRL's ``GAILLoss`` reads it (a probability)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net(obs, action))


def demo_replay(ctx: BuildContext, base_loss) -> DemoReplay:
    """Demonstrations beside online rows (gail, airl, iq_learn, valuedice), union rows
    (demodice) or alone (bc): :class:`~torchrl_sherpa.demos.DemoReplay`."""
    cfg = ctx.cfg
    demos, sub = demo_data(ctx)
    second = "online" if IL_METHODS[cfg.method] else ("union" if cfg.method == "demodice" else None)
    if second == "union" and sub is None:
        raise DemoError("demodice needs suboptimal data beside the demonstrations: collect with "
                        "demos.random_episodes > 0 (or a heuristic that fails sometimes).")
    return DemoReplay(demos, second, int(cfg.replay_buffer.batch_size), capacity=int(cfg.replay_buffer.size),
                      suboptimal=sub, learning_starts=int(cfg.collector.learning_starts), keys=list(base_loss.in_keys))


def _check_il(cfg: DictConfig) -> None:
    if cfg.replay_buffer.device != "cpu":
        raise ValueError(f"replay_buffer.device={cfg.replay_buffer.device!r}: {cfg.method}'s demonstration replay "
                         "(DemoReplay) stores on the CPU; use replay_buffer.device=cpu (each batch still moves to device).")
    if cfg.optim.target_update not in ("auto",) and get_target(cfg.method) == "none":
        raise ValueError(f"optim.target_update={cfg.optim.target_update!r}: method={cfg.method} has no target "
                         "network; leave it at auto.")
    if cfg.replay_buffer.batch_size % 2:
        raise ValueError(f"replay_buffer.batch_size={cfg.replay_buffer.batch_size}: the IL methods sample half "
                         "demo rows, half other rows; use an even number.")
    if isinstance(cfg.demos.episodes, bool) or int(cfg.demos.episodes) < 1:
        raise ValueError(f"demos.episodes={cfg.demos.episodes!r}: use an integer >= 1 (the paper: 500).")
    if int(cfg.demos.random_episodes) < 0:
        raise ValueError(f"demos.random_episodes={cfg.demos.random_episodes!r}: use 0 or more.")
    if cfg.demos.path is not None and not Path(str(cfg.demos.path)).expanduser().is_dir():
        raise ValueError(f"demos.path={cfg.demos.path!r} is no directory: collect demonstrations with "
                         f"python recipes/collect_demos.py env.task={cfg.env.task} out=<dir>, or leave it null.")
    for key in ("lr", "chi2_alpha", "iq_temperature", "actor_lr", "airl_logp_clip"):
        if cfg.il[key] is not None and not float(cfg.il[key]) > 0:
            raise ValueError(f"il.{key}={cfg.il[key]!r}: use a value > 0.")
    if float(cfg.il.gp_lambda) < 0 or not 0 <= float(cfg.il.valuedice_alpha) < 1 or float(cfg.il.demodice_alpha) < 0:
        raise ValueError(f"il.gp_lambda={cfg.il.gp_lambda}, il.valuedice_alpha={cfg.il.valuedice_alpha}, "
                         f"il.demodice_alpha={cfg.il.demodice_alpha}: use gp_lambda >= 0, valuedice_alpha in [0, 1) "
                         "and demodice_alpha >= 0.")
    if float(cfg.il.gp_target) < 0 or (cfg.method not in ("airl", "valuedice", "demodice")
                                        and float(cfg.il.gp_target) != 1):
        raise ValueError(f"il.gp_target={cfg.il.gp_target!r}: use 1 (one-centred) or 0 (zero-centred) with airl, "
                         f"valuedice or demodice; method={cfg.method} allows only 1 (gail: TorchRL's GAILLoss "
                         "penalty is one-centred; bc and iq_learn have no penalty).")
    if cfg.il.airl_logp_clip is not None and cfg.method != "airl":
        raise ValueError(f"il.airl_logp_clip={cfg.il.airl_logp_clip!r}: it clamps AIRL's log π term; "
                         f"method={cfg.method} has none, leave it null.")


_TARGETS = {"bc": "none", "gail": "soft", "airl": "soft", "iq_learn": "soft", "valuedice": "none", "demodice": "none"}


def get_target(name: str) -> str:
    return _TARGETS[name]


_DESCRIPTIONS = {
    "bc": "behaviour cloning of the demonstrations (offline)",
    "gail": "GAIL: discriminator reward, SAC, demos + online rows",
    "airl": "AIRL: disentangled f = g + γh' - h reward, SAC, demos + online rows",
    "iq_learn": "IQ-Learn: inverse soft-Q (χ²), SAC actor, demos + online rows",
    "valuedice": "ValueDICE: off-policy distribution matching, demos + replay",
    "demodice": "DemoDICE: offline, demos + suboptimal union data",
}

for _name in IL_METHODS:
    register_method(Method(
        _name, _DESCRIPTIONS[_name], collect=actor_policy, replay=demo_replay, make_loss=make_il_loss,
        norm_heuristic_share=0.5, target_update=_TARGETS[_name], phase_rewards=False, validate=_check_il,
        category="IL", optim_rates=il_rates,
    ), config_group=False)  # their config group files: recipes/config/method/<name>.yaml
