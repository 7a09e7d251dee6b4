"""The typed configuration of a run: one dataclass per section, defaults and their reasons.

Hydra composes ``recipes/config/sherpa_sac.yaml`` on top of :class:`SherpaConfig` (stored in
Hydra's ``ConfigStore`` as ``sherpa_sac_schema`` when this module is imported), so a wrong type
or an unknown key is refused by Hydra itself, naming the field
(``relay.num_segments=two`` → "Value 'two' of type 'str' could not be converted to Integer …
full_key: relay.num_segments"). ``method=<name>`` picks a file of the ``method`` config group
(``recipes/config/method/<name>.yaml``), one per entry of the method registry
(:mod:`torchrl_sherpa.training.methods`). :func:`~torchrl_sherpa.training.validation.validate_config`
adds the checks a type cannot express (ranges, divisibility, the task's episode length). :func:`make_config` builds the same
config without Hydra, for code and tests.

Examples:
    >>> cfg = make_config(["env.task=FetchReach-v4", "method=herpa", "herpa.prob=0.3"])
    >>> cfg.method, cfg.herpa.prob, cfg.relay.num_segments
    ('herpa', 0.3, 2)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, List, Optional, Sequence

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from torchrl_sherpa.training.compiling import CompileConfig
from torchrl_sherpa.training.labels import register_resolvers
from torchrl_sherpa.training.imitation import DemosConfig, ILConfig
from torchrl_sherpa.training.levers import PRESET_DIR, BCConfig, load_preset, preset_names
from torchrl_sherpa.training.methods import get_method

__all__ = [
    "PRESET_DIR", "SherpaConfig", "load_preset", "make_config", "preset_names", "register_configs",
    "resolve_device", "with_schema_defaults",
]


def _r(default, lo=None, hi=None, above: bool = False):
    """A config field with a declared range: ``lo <= x <= hi`` (``lo < x`` with ``above``);
    :func:`~torchrl_sherpa.training.validation.check_ranges` checks every one before anything is built."""
    return field(default=default, metadata={"range": (lo, hi, above)})


@dataclass
class EnvConfig:
    task: str = "FetchPush-v4"
    num_envs: int = _r(1, 1)
    parallel: bool = False
    #: training episodes of tasks that end on success (panda-gym) go on to the step limit, so the
    #: reward pays for keeping the object at the goal (as Fetch does); evaluation is unchanged
    continue_on_success: bool = False


@dataclass
class HeuristicConfig:
    variant: str = "superior"  #: superior | inferior (paper §IV-C-3)
    #: path/to/file.py:ClassName or module:ClassName (user code, checked on a probe env first)
    source: Optional[str] = None
    compile: bool = False  #: fuse the heuristic's tensor ops with torch.compile (large batches)


@dataclass
class RelayConfig:
    num_segments: int = _r(2, 1)  #: contiguous segments per episode (paper: 2; ablations 1, 3, 5, 10)
    #: t_s ~ U(1, h-1): null (h = the episode length, the paper) | <int> | auto (the heuristic's
    #: median steps to success on horizon_episodes episodes); a departure from the paper
    switch_horizon: Any = None
    horizon_episodes: int = _r(10, 1)


@dataclass
class ValueConfig:
    """Departures from the paper's critic target (:mod:`torchrl_sherpa.training.levers`)."""

    #: off (paper) | heuristic | all: TD targets of those rows bounded below by their segment's own return
    mc_bound: str = "off"
    reward_floor: float = -1.0  #: the smallest reward of a step (the bound's tail is floor / (1 - gamma))
    n_step: int = _r(1, 1)  #: 1 (paper) | n: n-step targets cut at segment and episode ends
    n_step_rows: str = "all"  #: all | heuristic | actor: the rows that take n-step targets
    #: clamp TD targets to [reward_floor, reward_ceiling (+1 with phase rewards)] / (1 - gamma)
    target_clip: bool = False
    reward_ceiling: float = 0.0  #: the largest env reward of a step (sparse goal rewards: 0)


@dataclass
class HerpaConfig:
    prob: float = _r(0.5, 0, 1)  #: per-step probability that the heuristic acts (method=herpa)


@dataclass
class RLinguaConfig:
    """RLingua (Chen et al., RA-L 2024): the heuristic acts with a probability that decays
    linearly from ``prob_start`` to ``prob_end`` over the first ``decay_fraction`` of
    ``collector.total_frames``; the actor loss gains ``imitation_weight * mean ||mu(s) - a_H||^2``
    over heuristic, non-relabelled rows."""

    base: str = "td3"  #: td3 (RLingua's own) | sac
    prob_start: float = _r(1.0, 0, 1)
    prob_end: float = _r(0.0, 0, 1)
    decay_fraction: float = _r(0.5, 0, 1)
    imitation_weight: float = _r(1.0, 0)


@dataclass
class HERConfig:
    ratio: float = _r(0.8, 0, 1)  #: share of relabelled goals (0.8 = k=4 future goals per real one)
    strategy: str = "future"  #: future | final | episode | random
    #: off (paper) | actor | all: inside the D_H/D_RL split (sherpa, herpa), store ratio/(1-ratio)
    #: future-goal copies of each actor (or every) row of a finished episode (a departure)
    split_relabel: str = "off"


@dataclass
class TD3Config:
    exploration_noise: float = _r(0.1, 0)  #: std of the Gaussian action noise while collecting
    policy_noise: float = _r(0.2, 0)  #: target policy smoothing
    noise_clip: float = _r(0.5, 0)
    policy_delay: int = _r(2, 1)  #: actor (and imitation) updates every 2nd gradient step


@dataclass
class CollectorConfig:
    total_frames: int = _r(50_000, 1)
    frames_per_batch: int = _r(10, 1)
    #: stored transitions before the first update (the policy acts from the start, so every
    #: frame carries its true relay_source; see SourceSplitReplayBuffer)
    learning_starts: int = _r(1_000, 0)
    #: true: a worker process steps the envs and the relay while the learner updates
    #: (:mod:`~torchrl_sherpa.training.collection`); its actor is at most one batch behind
    asynchronous: bool = False


@dataclass
class ReplayBufferConfig:
    size: int = _r(1_000_000, 1)
    batch_size: int = _r(512, 1)
    #: loss: keep only what the loss reads (+ relay_source) | all: every collected entry
    store: str = "loss"
    #: cpu | auto (the run's training device) | cuda | cuda:<n>: where D_H/D_RL (or HER's buffer) store
    device: str = "cpu"


@dataclass
class OptimConfig:
    lr: float = _r(1.0e-3, 0, above=True)
    alpha_lr: float = _r(1.0e-3, 0, above=True)
    alpha_init: float = _r(1.0, 0, above=True)
    gamma: float = _r(0.95, 0, 1)
    utd_ratio: float = _r(1.0, 0, above=True)  #: gradient steps per env step
    #: auto: the method's own (hard for sherpa/herpa, paper §V "critical"; soft for the HER ones)
    target_update: str = "auto"
    hard_update_interval: int = _r(128, 1)  #: gradient steps between hard copies
    tau: float = _r(0.05, 0, 1, above=True)  #: soft updates only (the HER-known-good 0.05)
    on_nonfinite: str = "raise"  #: raise | skip
    #: with skip: stop once more than this share of the last skip_window updates were skipped
    max_skipped: float = _r(0.5, 0, 1)
    skip_window: int = _r(100, 1)
    #: auto | true | false: PyTorch's fused Adam kernel (auto: where the device has it)
    fused: Any = "auto"
    autocast: str = "off"  #: off | bf16: the loss forward under torch.autocast (a departure)


@dataclass
class NetworkConfig:
    hidden: List[int] = field(default_factory=lambda: [256, 256, 256])
    activation: str = "relu"
    obs_norm: bool = True
    obs_norm_episodes: int = _r(10, 0)  #: episodes (heuristic + random actions) that fit the frozen normaliser
    obs_norm_running: bool = False  #: the normaliser goes on merging every collected batch (DDPG+HER's; a departure)
    critic_layer_norm: bool = False  #: LayerNorm after each hidden layer of the critics (RLPD; a departure)
    num_critics: int = _r(2, 2)  #: critics; > 2: REDQ's ensemble (TorchRL REDQLoss; a departure)
    critic_subset: int = _r(2, 1)  #: with num_critics > 2: critics in the target's random-subset min


@dataclass
class EvalConfig:
    every_frames: int = _r(2_500, 1)
    episodes: int = _r(20, 1)
    num_envs: int = _r(5, 1)
    heuristic_baseline: bool = True  #: also evaluate the heuristic alone once, for the summary
    video_every: int = _r(0, 0)  #: an eval episode as GIF in videos/ (and to W&B) every N evaluations; 0 = off
    #: stop (complete, summary.json written) at the first evaluation with success >= this rate;
    #: null = run all collector.total_frames. The summary's AUC then covers the frames run.
    stop_at_success: Optional[float] = _r(None, 0, 1)


@dataclass
class CheckpointConfig:
    every_frames: int = _r(10_000, 1)  #: collected frames between two checkpoints
    keep: int = _r(2, 1)  #: checkpoints kept (the newest)


@dataclass
class LoggerConfig:
    backend: str = "csv"  #: csv | wandb | tensorboard | none
    project: str = "torchrl_sherpa"
    #: the run's name; null: <label>_<task>_<heuristic>_s<seed> (unique per label, heuristic and seed)
    exp_name: Optional[str] = None
    group: Optional[str] = None  #: W&B group; null: <task>/<label> (the seeds of one grid cell)
    tags: List[str] = field(default_factory=list)  #: W&B tags (the task, label and heuristic are added)
    job_type: str = "train"  #: W&B job type
    log_interval: int = _r(1_000, 1)  #: frames between two scalar logs of the losses
    #: seconds W&B may take to reach its server before the run logs offline instead
    init_timeout: float = _r(20.0, 0, above=True)


@dataclass
class SherpaConfig:
    """Every field of a run. ``method`` is set by the ``method`` config group."""

    method: str = "sherpa"
    #: set by +preset=<name> (recipes/config/preset/); the run label gains @<name>
    preset: Optional[str] = None
    seed: int = _r(0, 0)
    device: str = "cpu"  #: cpu | cuda | cuda:<n> | auto (CUDA when present)
    progress_bar: bool = True
    resume: Optional[str] = None  #: auto (latest checkpoint of this run directory, if any) | <run dir>
    force: bool = False  #: start the run over (its earlier checkpoints, summaries, evaluations and scalars removed)
    #: SHERPA+PR: add the heuristic's phase rewards (eq. 9-11) to the training reward
    phase_reward: bool = False
    env: EnvConfig = field(default_factory=EnvConfig)
    heuristic: HeuristicConfig = field(default_factory=HeuristicConfig)
    relay: RelayConfig = field(default_factory=RelayConfig)
    value: ValueConfig = field(default_factory=ValueConfig)
    bc: BCConfig = field(default_factory=BCConfig)  #: imitation of the heuristic's rows (beyond the paper)
    herpa: HerpaConfig = field(default_factory=HerpaConfig)
    rlingua: RLinguaConfig = field(default_factory=RLinguaConfig)
    her: HERConfig = field(default_factory=HERConfig)
    td3: TD3Config = field(default_factory=TD3Config)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    replay_buffer: ReplayBufferConfig = field(default_factory=ReplayBufferConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    compile: CompileConfig = field(default_factory=CompileConfig)  #: the update's speed options
    network: NetworkConfig = field(default_factory=NetworkConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    demos: DemosConfig = field(default_factory=DemosConfig)  #: the IL methods' demonstrations
    il: ILConfig = field(default_factory=ILConfig)  #: the IL methods' knobs


def register_configs() -> None:
    """Stores :class:`SherpaConfig` as ``sherpa_sac_schema`` in Hydra's ConfigStore and registers
    the run-directory resolvers (idempotent; done when this module is imported)."""
    ConfigStore.instance().store(name="sherpa_sac_schema", node=SherpaConfig)
    register_resolvers()


register_configs()


def make_config(overrides: Sequence[str] = ()) -> DictConfig:
    """A run config without Hydra: :class:`SherpaConfig` with dotlist ``overrides`` applied.

    Typed like the Hydra-composed one (a wrong type or unknown key raises, naming the field);
    ``method=<name>`` must name a registered method; ``+preset=<name>`` applies a preset file
    first, as Hydra does. Hydra's own ``hydra.*`` keys are not part of it.
    """
    cfg = OmegaConf.structured(SherpaConfig)
    OmegaConf.set_struct(cfg, True)
    overrides = list(overrides)
    for o in [o for o in overrides if o.startswith("+preset=")]:
        cfg = OmegaConf.merge(cfg, load_preset(o.split("=", 1)[1]))
        overrides.remove(o)
    if overrides:
        cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(overrides))
    get_method(cfg.method)
    return cfg


def with_schema_defaults(stored: DictConfig | dict) -> DictConfig:
    """A stored run config with every field added to the schema since it was written at its
    default (so runs written before a new option still resume, evaluate and record; keys the
    schema no longer has are kept as they are).

    Examples:
        >>> with_schema_defaults({"method": "herpa", "network": {"hidden": [8]}}).value.mc_bound
        'off'
    """
    base = OmegaConf.create(OmegaConf.to_container(OmegaConf.structured(SherpaConfig)))
    stored = OmegaConf.to_container(stored) if isinstance(stored, DictConfig) else stored
    return OmegaConf.merge(base, OmegaConf.create(stored))


def resolve_device(device: str):
    """``auto`` → ``cuda`` when CUDA is available, else ``cpu``; any other value as given."""
    import torch

    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)
