"""Assembly of a SHERPA run on TorchRL's :class:`~torchrl.trainers.Trainer`.

The loop itself is TorchRL's: the collector yields batches, ``batch_process`` routes them into
D_H / D_RL, ``process_optim_batch`` draws the balanced batch, the optimisation stepper applies
the SAC loss, ``post_optim`` steps the target updater once per gradient step, and
``post_steps_log`` evaluates. What we add are the hooks, and the run-level concerns the Trainer
does not own: the run directory, ``summary.json``, and our checkpoints (the Trainer's own
checkpointing does not dump replay storages or the relay's generator).
"""

from __future__ import annotations

import json
import logging
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType
from torchrl.trainers import DefaultOptimizationStepper, Trainer

from torchrl_sherpa.checkpoint import CheckpointError, list_checkpoints, load_checkpoint, save_checkpoint
from torchrl_sherpa.envs import make_env, task_spec
from torchrl_sherpa.heuristics import load_heuristic, make_heuristic, validate_heuristic
from torchrl_sherpa.metrics import auc
from torchrl_sherpa.rewards import PhaseReward
from torchrl_sherpa.training.evaluation import evaluate_success, fit_obs_norm
from torchrl_sherpa.training.factories import (
    make_collector,
    make_logger,
    make_optimizer,
    make_target_updater,
    running_norms,
)
from torchrl_sherpa.training.methods import (
    LEARNING_METHODS,
    build_method,
    default_target_update,
    validate_method_config,
)

__all__ = [
    "NonFiniteLossError",
    "GuardedOptimizationStepper",
    "EvalHook",
    "SherpaRun",
    "build_run",
    "register_resolvers",
    "run_label",
    "train",
    "validate_config",
]

log = logging.getLogger(__name__)

#: methods this trainer runs; each is a choice of components on the same loop
#: (:mod:`torchrl_sherpa.training.methods`); ``heuristic`` learns nothing
METHODS = (*LEARNING_METHODS, "heuristic")


def run_label(method: str, phase_reward: bool = False, num_segments: int = 2) -> str:
    """The name a run's method goes by in run directories and reports.

    ``method``, plus ``+pr`` with phase rewards, plus ``-seg<n>`` for a relay with other than
    the default two segments (SHERPA only: the other methods have no segments). The heuristic
    never takes phase rewards (it does not learn).

    Example:
        >>> run_label("sherpa", True, 2), run_label("sherpa", False, 5), run_label("sac_her")
        ('sherpa+pr', 'sherpa-seg5', 'sac_her')
    """
    label = str(method)
    if phase_reward and method != "heuristic":
        label += "+pr"
    if method == "sherpa" and int(num_segments) != 2:
        label += f"-seg{int(num_segments)}"
    return label


def register_resolvers() -> None:
    """Registers ``${run_label:method,phase_reward,num_segments}`` with OmegaConf (idempotent).

    The recipes call it at import, before Hydra composes the config, so ``hydra.run.dir`` and
    the sweep subdirectory can name the method label.
    """
    if not OmegaConf.has_resolver("run_label"):
        OmegaConf.register_new_resolver(
            "run_label", lambda m, pr, n: run_label(m, str(pr).lower() == "true", int(n))
        )


class NonFiniteLossError(FloatingPointError):
    """A loss term or a parameter became NaN/inf."""


class GuardedOptimizationStepper(DefaultOptimizationStepper):
    """:class:`~torchrl.trainers.DefaultOptimizationStepper` that refuses non-finite losses.

    Before the backward pass each loss term is checked; a NaN/inf raises
    :class:`NonFiniteLossError` naming the term and the update count (``on_nonfinite="raise"``),
    or the batch is skipped and counted in :attr:`skipped` (``on_nonfinite="skip"``).
    ``delayed_terms`` (``{"loss_actor": 2}`` for TD3) keeps a term out of the gradient except
    on every k-th update; it is still computed and logged.
    """

    def __init__(self, on_nonfinite: str = "raise", delayed_terms: dict[str, int] | None = None) -> None:
        super().__init__()
        if on_nonfinite not in ("raise", "skip"):
            raise ValueError(f"on_nonfinite must be 'raise' or 'skip', got {on_nonfinite!r}.")
        self.on_nonfinite = on_nonfinite
        self.delayed_terms = {k: int(v) for k, v in (delayed_terms or {}).items()}
        if any(v < 1 for v in self.delayed_terms.values()):
            raise ValueError(f"update periods must be >= 1, got {self.delayed_terms}.")
        self.skipped = 0
        self.updates = 0

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        losses = trainer.compute_loss(sub_batch)
        # a delayed term (TD3's actor) enters the gradient on every k-th update only
        terms = {
            k: v
            for k, v in losses.items()
            if k.startswith("loss") and self.updates % self.delayed_terms.get(k, 1) == 0
        }
        total = sum(terms.values())
        if not bool(torch.isfinite(total)):
            bad = [k for k, v in terms.items() if not bool(torch.isfinite(v).all())]
            if self.on_nonfinite == "skip":
                self.skipped += 1
                trainer.optimizer.zero_grad(set_to_none=True)
                return losses.detach()
            raise NonFiniteLossError(
                f"Non-finite loss in {', '.join(bad)} at update {self.updates} "
                f"(frame {trainer.collected_frames}); the last checkpoint is kept. "
                "Set optim.on_nonfinite=skip to skip such batches instead."
            )
        total.backward()
        trainer.optimizer.step()
        trainer.optimizer.zero_grad(set_to_none=True)
        self.updates += 1
        return losses.detach()

    def state_dict(self) -> dict[str, Any]:
        return {"skipped": self.skipped, "updates": self.updates}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.skipped = int(state_dict.get("skipped", 0))
        self.updates = int(state_dict.get("updates", 0))


def _check_stop_at(stop_at) -> None:
    """``eval.stop_at_success``: null or a success rate in [0, 1] (a bool is refused)."""
    if stop_at is not None and (isinstance(stop_at, bool) or not 0.0 <= float(stop_at) <= 1.0):
        raise ValueError(f"eval.stop_at_success={stop_at!r}: use a success rate in [0, 1] or null.")


class EvalHook:
    """Evaluates the actor alone, deterministically, every ``every_frames`` collected frames.

    Registered at ``post_steps_log``. Keeps the curve ``[(frames, success), ...]``, logs
    ``eval/success`` at the exact frame count, and shows the latest value on the Trainer's bar.
    With ``stop_at`` set, the first evaluation whose success is ``>= stop_at`` asks the Trainer to
    stop (``Trainer.request_stop``) and records its frame count in ``stopped_at``.

    Examples:
        >>> hook = EvalHook(env, actor, every_frames=500, episodes=20, max_steps=50, stop_at=0.9)  # doctest: +SKIP
        >>> hook.register(trainer)  # doctest: +SKIP
    """

    def __init__(
        self,
        env: EnvBase,
        actor,
        every_frames: int,
        episodes: int,
        max_steps: int,
        logger=None,
        stop_at: float | None = None,
    ) -> None:
        if every_frames < 1 or episodes < 1:
            raise ValueError("eval.every_frames and eval.episodes must be >= 1.")
        _check_stop_at(stop_at)
        self.env = env
        self.actor = actor
        self.every_frames = int(every_frames)
        self.episodes = int(episodes)
        self.max_steps = int(max_steps)
        self.logger = logger
        self.curve: list[tuple[int, float]] = []
        self.next_eval = 0
        self.trainer: Trainer | None = None
        self.seconds = 0.0
        self.callbacks: list = []  # callback(frames, success) after each evaluation (VideoHook)
        self.stop_at = None if stop_at is None else float(stop_at)
        self.stopped_at: int | None = None  # frames of the evaluation that reached stop_at

    def evaluate(self, frames: int) -> float:
        t0 = time.perf_counter()
        success = evaluate_success(self.env, self.actor, self.episodes, self.max_steps)
        self.seconds += time.perf_counter() - t0
        self.curve.append((int(frames), success))
        if self.logger is not None:
            self.logger.log_scalar("eval/success", success, step=int(frames))
        trainer = self.trainer
        if trainer is not None and getattr(trainer, "progress_bar", False):
            # the Trainer has no public setter for its bar text; this is the entry _log fills
            trainer._pbar_str["eval_success"] = success
        log.info("frames %d: eval success %.3f", frames, success)
        for callback in self.callbacks:
            callback(int(frames), success)
        if self.stop_at is not None and self.stopped_at is None and success >= self.stop_at:
            self.stopped_at = int(frames)
            if trainer is not None:
                trainer.request_stop(f"eval success {success:.3f} >= eval.stop_at_success={self.stop_at}")
        return success

    def __call__(self, batch: TensorDictBase | None) -> None:
        frames = self.trainer.collected_frames
        if frames >= self.next_eval or frames >= self.trainer.total_frames:
            self.evaluate(frames)
            self.next_eval = (frames // self.every_frames + 1) * self.every_frames
        return None

    def _initial(self) -> None:
        if not self.curve:  # the untrained actor, at frame 0 (not again on resume)
            self.evaluate(self.trainer.collected_frames)
            self.next_eval = self.every_frames

    def register(self, trainer: Trainer, name: str = "eval") -> None:
        self.trainer = trainer
        trainer.register_op("setup", self._initial)
        trainer.register_op("post_steps_log", self)

    def state_dict(self) -> dict[str, Any]:
        return {"curve": list(self.curve), "next_eval": self.next_eval, "stopped_at": self.stopped_at}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.curve = [tuple(x) for x in state["curve"]]
        self.next_eval = int(state["next_eval"])
        self.stopped_at = state.get("stopped_at")  # absent in older checkpoints


@dataclass
class SherpaRun:
    """Everything a run is made of; :func:`build_run` fills it and :func:`train` drives it."""

    cfg: DictConfig
    run_dir: Path
    env: EnvBase
    eval_env: EnvBase
    actor: Any
    heuristic: Any
    policy: Any
    loss: Any
    optimizer: torch.optim.Optimizer
    target_updater: Any
    replay: Any  # SourceSplitReplayBuffer (sherpa, herpa) or HERReplay
    collector: Any
    logger: Any
    trainer: Trainer
    eval_hook: EvalHook
    stepper: GuardedOptimizationStepper
    extras: dict = field(default_factory=dict)


def validate_config(cfg: DictConfig) -> None:
    """Refuses a bad config before anything is built, with a message that names the fix."""
    task_spec(cfg.env.task)  # ValueError naming known tasks
    if cfg.method not in METHODS:
        raise ValueError(f"Unknown method {cfg.method!r}. Methods: {', '.join(METHODS)}.")
    if not cfg.heuristic.get("source"):
        make_heuristic(cfg.env.task, cfg.heuristic.variant)  # ValueError naming tasks / variants
    if cfg.optim.target_update not in ("auto", "hard", "soft"):
        raise ValueError(f"optim.target_update={cfg.optim.target_update!r}: use auto, hard or soft.")
    if cfg.optim.get("fused", "auto") not in ("auto", True, False):
        raise ValueError(f"optim.fused={cfg.optim.fused!r}: use auto, true or false.")
    if not isinstance(cfg.env.get("continue_on_success", False), bool):
        raise ValueError(
            f"env.continue_on_success={cfg.env.continue_on_success!r}: use true or false."
        )
    spec = task_spec(cfg.env.task)
    n = cfg.relay.num_segments
    if not isinstance(n, int) or n < 1 or n > spec.max_episode_steps:
        raise ValueError(
            f"relay.num_segments={n!r} is impossible for {cfg.env.task}: it must be an integer in "
            f"[1, {spec.max_episode_steps}] (episodes have {spec.max_episode_steps} steps)."
        )
    if cfg.method != "heuristic":
        validate_method_config(cfg)
    if cfg.collector.frames_per_batch % cfg.env.num_envs:
        raise ValueError(
            f"collector.frames_per_batch={cfg.collector.frames_per_batch} is not divisible by "
            f"env.num_envs={cfg.env.num_envs}: use a multiple of {cfg.env.num_envs}."
        )
    if cfg.collector.total_frames < cfg.collector.frames_per_batch:
        raise ValueError("collector.total_frames must be >= collector.frames_per_batch.")
    _check_stop_at(cfg.eval.get("stop_at_success"))


def make_task_heuristic(cfg: DictConfig):
    """The run's heuristic: the built-in one of the task, or ``heuristic.source`` (user code,
    checked on real states of the task by :func:`~torchrl_sherpa.heuristics.validate_heuristic`)."""
    source = cfg.heuristic.get("source")
    if not source:
        heuristic = make_heuristic(cfg.env.task, cfg.heuristic.variant)
    else:
        heuristic = load_heuristic(source)
        probe = make_env(cfg.env.task, seed=int(cfg.seed))
        try:
            validate_heuristic(heuristic, probe)
        finally:
            probe.close()
    if cfg.heuristic.get("compile", False):
        if not hasattr(heuristic, "compile_core"):
            raise ValueError(
                "heuristic.compile=true needs a torchrl_sherpa.heuristics.Heuristic subclass "
                f"(got {type(heuristic).__name__})."
            )
        heuristic.compile_core()
    return heuristic


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def build_run(
    cfg: DictConfig, run_dir: str | os.PathLike, start_frames: int = 0, wandb_id: str | None = None
) -> SherpaRun:
    """Builds envs, networks, relay, buffers, loss, collector, logger and the Trainer with hooks.

    ``start_frames > 0`` builds the run for a resume: the collector collects only the remaining
    frames, the envs are re-seeded with ``seed + start_frames`` (gym envs cannot restore their
    RNG), and the input normaliser is not refitted (its statistics come from the checkpoint).
    """
    validate_config(cfg)
    run_dir = Path(run_dir)
    seed = int(cfg.seed)
    _seed_everything(seed)
    device = torch.device(cfg.device)
    spec = task_spec(cfg.env.task)
    max_steps = spec.max_episode_steps

    heuristic = make_task_heuristic(cfg)
    # +PR: the condition set C_1..C_K is a set of predicates on the state (no heuristic state)
    transforms = [PhaseReward(heuristic)] if cfg.phase_reward else []
    # continue_on_success changes the training episodes only: evaluation plays the task's own
    env = make_env(
        cfg.env.task, num_envs=cfg.env.num_envs, seed=seed, device="cpu", parallel=cfg.env.parallel,
        transforms=transforms, continue_on_success=cfg.env.get("continue_on_success", False),
    )
    eval_env = make_env(cfg.env.task, num_envs=cfg.eval.num_envs, seed=seed + 10_000, device="cpu")

    generator = torch.Generator().manual_seed(seed)
    rb_gen = torch.Generator().manual_seed(seed + 1)

    def fit_norms(modules, heuristic_prob: float) -> int:
        # frozen statistics from a few episodes of random (and, for the methods that use it,
        # heuristic) steps, fitted before the loss copies the networks; a resumed run takes
        # them from its checkpoint. These frames are reported as "norm_frames".
        if not cfg.network.obs_norm or start_frames:
            return 0
        return fit_obs_norm(
            running_norms(*modules), env, heuristic, cfg.network.obs_norm_episodes, max_steps,
            seed, heuristic_prob=heuristic_prob,
        )

    # the method's components: policy, buffers, loss (torchrl_sherpa.training.methods)
    parts = build_method(cfg, env, heuristic, device, generator, rb_gen, fit_norms=fit_norms)
    actor, policy, loss, replay = parts.actor, parts.policy, parts.loss, parts.replay
    norm_frames = parts.norm_frames
    fused = cfg.optim.get("fused", "auto")
    optimizer = make_optimizer(
        parts.base_loss, lr=cfg.optim.lr, alpha_lr=cfg.optim.alpha_lr, fused=None if fused == "auto" else fused
    )
    kind = cfg.optim.target_update
    target_updater = make_target_updater(
        parts.base_loss, default_target_update(cfg.method) if kind == "auto" else kind,
        cfg.optim.hard_update_interval, cfg.optim.tau,
    )
    if start_frames:
        env.set_seed(seed + int(start_frames))
    collector = make_collector(
        env, policy, cfg.collector.frames_per_batch, cfg.collector.total_frames - int(start_frames),
        device=device,
    )
    logger = make_logger(
        cfg.logger.backend,
        str(run_dir),
        exp_name=cfg.logger.exp_name or f"{cfg.method}_{cfg.env.task}_s{seed}",
        project=cfg.logger.project,
        config=OmegaConf.to_container(cfg, resolve=True),
        wandb_id=wandb_id,
    )
    stepper = GuardedOptimizationStepper(cfg.optim.on_nonfinite, parts.delayed_terms)
    optim_steps = max(1, int(round(cfg.collector.frames_per_batch * cfg.optim.utd_ratio)))
    trainer = Trainer(
        collector=collector,
        total_frames=cfg.collector.total_frames,
        frame_skip=1,
        optim_steps_per_batch=optim_steps,
        loss_module=loss,
        optimizer=optimizer,
        optimization_stepper=stepper,
        logger=logger,
        clip_grad_norm=False,
        clip_norm=None,
        progress_bar=bool(cfg.progress_bar),
        log_interval=cfg.logger.log_interval,
        save_trainer_file=None,
    )
    trainer.collected_frames = int(start_frames)
    if parts.schedule is not None:
        # the injection schedule advances with the frames collected (saved with the policy)
        trainer.register_op("batch_process", _ScheduleStep(policy))
    replay.register(trainer)
    # once per gradient step (the Trainer's TargetNetUpdaterHook would step once per batch)
    trainer.register_op("post_optim", target_updater.step)
    eval_hook = EvalHook(
        eval_env, actor, cfg.eval.every_frames, cfg.eval.episodes, max_steps, logger,
        stop_at=cfg.eval.get("stop_at_success"),
    )
    eval_hook.register(trainer)
    if cfg.eval.get("video_every", 0):
        from torchrl_sherpa.video import VideoHook

        VideoHook(cfg.env.task, actor, cfg.eval.video_every, run_dir / "videos", logger).attach(eval_hook)
    return SherpaRun(
        cfg=cfg, run_dir=run_dir, env=env, eval_env=eval_env, actor=actor, heuristic=heuristic,
        policy=policy, loss=loss, optimizer=optimizer, target_updater=target_updater,
        replay=replay, collector=collector, logger=logger, trainer=trainer, eval_hook=eval_hook,
        stepper=stepper, extras={"norm_frames": norm_frames, "parts": parts},
    )


class _ScheduleStep:
    """``batch_process`` hook: advances a step-wise injection schedule by the batch's frames."""

    def __init__(self, policy) -> None:
        self.policy = policy

    def __call__(self, batch: TensorDictBase) -> None:
        mask = batch.get(("collector", "mask"), None)
        self.policy.step(int(mask.sum()) if mask is not None else batch.numel())
        return None


def _wandb_id(logger) -> str | None:
    exp = getattr(logger, "experiment", None)
    return getattr(exp, "id", None) if exp is not None else None


def _state(run: SherpaRun) -> dict[str, Any]:
    return {
        "task": run.cfg.env.task,
        "method": run.cfg.method,
        "seed": int(run.cfg.seed),
        "frames": int(run.trainer.collected_frames),
        "loss": run.loss.state_dict(),
        "policy": run.policy.state_dict(),
        "optimizer": run.optimizer.state_dict(),
        "target_updater_counter": getattr(run.target_updater, "counter", None),
        "stepper": run.stepper.state_dict(),
        "eval": run.eval_hook.state_dict(),
        "routed_frames": run.replay.routed_frames,
        "norm_frames": run.extras.get("norm_frames", 0),
        "wandb_id": _wandb_id(run.logger),
        "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()},
    }


def _buffers(run: SherpaRun) -> dict[str, Any]:
    return run.replay.buffers()


def restore_run(run: SherpaRun, checkpoint: str | os.PathLike) -> dict[str, Any]:
    """Loads a checkpoint into a run built by ``build_run(cfg, run_dir, start_frames=...)``."""
    state = load_checkpoint(checkpoint, buffers=_buffers(run))
    _check_compatible(state, run.cfg, checkpoint)
    run.loss.load_state_dict(state["loss"])
    run.policy.load_state_dict(state["policy"])
    run.optimizer.load_state_dict(state["optimizer"])
    if state.get("target_updater_counter") is not None and hasattr(run.target_updater, "counter"):
        run.target_updater.counter = state["target_updater_counter"]
    run.stepper.load_state_dict(state["stepper"])
    run.eval_hook.load_state_dict(state["eval"])
    run.replay.routed_frames = int(state["routed_frames"])
    run.extras["norm_frames"] = state.get("norm_frames", 0)
    run.trainer.collected_frames = int(state["frames"])
    rng = state["rng"]
    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])
    random.setstate(rng["python"])
    return state


def _check_compatible(state: dict, cfg: DictConfig, where) -> None:
    for key, want in (("task", cfg.env.task), ("method", cfg.method)):
        if state.get(key) != want:
            raise CheckpointError(
                f"Checkpoint {where} is from {key}={state.get(key)!r}, but this run has {key}={want!r}: "
                "resume with the config it was written with, or start a new run directory."
            )


class CheckpointHook:
    """Saves a checkpoint every ``every_frames`` collected frames.

    Registered at ``post_steps_log`` after the :class:`EvalHook`, so a checkpoint written at a
    frame holds that frame's evaluation and a resumed run evaluates on the same frames as an
    uninterrupted one.
    """

    def __init__(self, run: SherpaRun, every_frames: int, keep: int) -> None:
        self.run = run
        self.every_frames = int(every_frames)
        self.keep = int(keep)
        frames = run.trainer.collected_frames
        self.next_save = (frames // self.every_frames + 1) * self.every_frames if self.every_frames > 0 else 0
        self.seconds = 0.0
        self.last: Path | None = None

    def save(self) -> Path:
        t0 = time.perf_counter()
        self.last = save_checkpoint(
            self.run.run_dir / "checkpoints",
            self.run.trainer.collected_frames,
            _state(self.run),
            buffers=_buffers(self.run),
            keep=self.keep,
        )
        self.seconds += time.perf_counter() - t0
        return self.last

    def __call__(self, batch: TensorDictBase | None = None) -> None:
        if self.every_frames > 0 and self.run.trainer.collected_frames >= self.next_save:
            self.save()
            frames = self.run.trainer.collected_frames
            self.next_save = (frames // self.every_frames + 1) * self.every_frames


class TrainingInterrupted(RuntimeError):
    """Raised by :func:`train` after a SIGINT/SIGTERM stop, once the checkpoint is written."""


def _resume_point(cfg: DictConfig, run_dir: Path) -> Path | None:
    resume = cfg.get("resume")
    if not resume:
        return None
    ckpts = list_checkpoints(run_dir / "checkpoints")
    if not ckpts:
        if resume == "auto":
            return None  # nothing to resume: a fresh start
        raise CheckpointError(f"resume={resume}: no checkpoint under {run_dir / 'checkpoints'}.")
    return ckpts[-1]


def _write_summary(run_dir: Path, summary: dict[str, Any]) -> None:
    path = run_dir / "summary.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2))
    os.replace(tmp, path)


def _heuristic_only(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """``method=heuristic``: no learning; the heuristic is evaluated like the actor would be.

    Its success is constant over training, so the curve is that value at frame 0 and at
    ``collector.total_frames`` and the summary has the same fields as a learning run's.
    """
    t0 = time.perf_counter()
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, run_dir / "config.yaml")
    spec = task_spec(cfg.env.task)
    heuristic = make_task_heuristic(cfg)
    env = make_env(cfg.env.task, num_envs=cfg.eval.num_envs, seed=int(cfg.seed) + 10_000)
    try:
        success = evaluate_success(
            env, heuristic, cfg.eval.episodes, spec.max_episode_steps, ExplorationType.RANDOM
        )
    finally:
        env.close()
    frames = [0, int(cfg.collector.total_frames)]
    succ = [success, success]
    summary = {
        "task": cfg.env.task, "method": "heuristic", "label": "heuristic", "variant": cfg.heuristic.variant,
        "num_segments": None, "phase_reward": False, "seed": int(cfg.seed),
        "total_frames": frames[-1], "stopped_at_success": None,
        "eval_curve": {"frames": frames, "success": succ},
        "max_success": 100.0 * success, "final_success": 100.0 * success,
        "auc": auc(frames, succ), "heuristic_success": 100.0 * success, "norm_frames": 0,
        "resumed_from": None, "updates": 0, "skipped_updates": 0, "buffer_sizes": None,
        "wall_time_s": time.perf_counter() - t0, "eval_time_s": time.perf_counter() - t0,
        "checkpoint_time_s": 0.0, "run_dir": str(run_dir),
    }
    _write_summary(run_dir, summary)
    return summary


def train(cfg: DictConfig, run_dir: str | os.PathLike) -> dict[str, Any]:
    """Runs SHERPA as configured and writes ``summary.json`` in ``run_dir``; returns the summary.

    * A run directory that already holds ``summary.json`` returns that summary at once (so a
      re-launched sweep skips finished runs), unless ``force=true``.
    * ``resume=auto`` continues from the latest checkpoint in ``run_dir`` if any;
      ``resume=<run dir>`` continues that run (its directory is used).
    * SIGINT/SIGTERM finish the current batch, write a checkpoint and raise
      :class:`TrainingInterrupted` naming the resume command.
    """
    validate_config(cfg)  # refuse before making anything
    resume = cfg.get("resume")
    run_dir = Path(resume) if resume and resume != "auto" else Path(run_dir)
    summary_path = run_dir / "summary.json"
    if summary_path.is_file() and not cfg.get("force", False):
        log.info("%s exists: this run is complete, returning its summary", summary_path)
        return json.loads(summary_path.read_text())
    if cfg.method == "heuristic":
        return _heuristic_only(cfg, run_dir)
    ckpt_path = _resume_point(cfg, run_dir)
    start_frames, wandb_id = 0, None
    if ckpt_path is not None:
        head = load_checkpoint(ckpt_path)  # validates the file before anything is built
        _check_compatible(head, cfg, ckpt_path)
        start_frames, wandb_id = int(head["frames"]), head.get("wandb_id")
        log.info("resuming %s from %s (frame %d)", run_dir, ckpt_path, start_frames)
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, run_dir / "config.yaml")
    t0 = time.perf_counter()
    run = build_run(cfg, run_dir, start_frames=start_frames, wandb_id=wandb_id)
    if ckpt_path is not None:
        restore_run(run, ckpt_path)
    ckpt = CheckpointHook(run, cfg.checkpoint.every_frames, cfg.checkpoint.keep)
    run.trainer.register_op("post_steps_log", ckpt)  # after the EvalHook (see CheckpointHook)
    spec = task_spec(cfg.env.task)
    heuristic_success = None
    if cfg.eval.heuristic_baseline:
        heuristic_success = evaluate_success(
            run.eval_env, run.heuristic, cfg.eval.episodes, spec.max_episode_steps
        )
    stopped = None
    if run.trainer.collected_frames < cfg.collector.total_frames and run.eval_hook.stopped_at is None:
        # an exception (e.g. NonFiniteLossError) propagates without a new checkpoint: the last
        # periodic one, written before the fault, stays the latest
        with run.trainer.stop_on_signal():
            run.trainer.train()
        # a stop the EvalHook asked for (eval.stop_at_success reached) completes the run
        if run.trainer._stop_training and run.eval_hook.stopped_at is None:
            stopped = run.trainer._stop_reason
    ckpt.save()
    if stopped:
        raise TrainingInterrupted(
            f"Training stopped ({stopped}) at frame {run.trainer.collected_frames}; checkpoint "
            f"{ckpt.last}. Continue with: resume={run_dir}"
        )
    wall = time.perf_counter() - t0
    curve = run.eval_hook.curve
    frames = [f for f, _ in curve]
    succ = [s for _, s in curve]
    summary = {
        "task": cfg.env.task,
        "method": cfg.method,
        "label": run_label(cfg.method, bool(cfg.phase_reward), cfg.relay.num_segments),
        "variant": cfg.heuristic.variant,
        "num_segments": cfg.relay.num_segments,
        "phase_reward": bool(cfg.phase_reward),
        "seed": int(cfg.seed),
        "total_frames": int(run.trainer.collected_frames),
        "stopped_at_success": run.eval_hook.stopped_at,
        "eval_curve": {"frames": frames, "success": succ},
        "max_success": 100.0 * max(succ) if succ else float("nan"),
        "final_success": 100.0 * succ[-1] if succ else float("nan"),
        "auc": auc(frames, succ, t_max=run.trainer.collected_frames) if succ else float("nan"),
        "heuristic_success": None if heuristic_success is None else 100.0 * heuristic_success,
        "norm_frames": run.extras["norm_frames"],
        "resumed_from": None if ckpt_path is None else str(ckpt_path),
        "updates": run.stepper.updates,
        "skipped_updates": run.stepper.skipped,
        "buffer_sizes": run.replay.sizes(),
        "wall_time_s": wall,
        "eval_time_s": run.eval_hook.seconds,
        "checkpoint_time_s": ckpt.seconds,
        "run_dir": str(run_dir),
    }
    _write_summary(run_dir, summary)
    if run.logger is not None:
        for k in ("max_success", "auc", "final_success"):
            run.logger.log_scalar(f"summary/{k}", summary[k], step=summary["total_frames"])
        finish = getattr(getattr(run.logger, "experiment", None), "finish", None)
        if callable(finish) and cfg.logger.backend == "wandb":
            finish()
    return summary
