"""Assembly of a run on TorchRL's :class:`~torchrl.trainers.Trainer`, and the run itself.

The loop is TorchRL's: the collector yields batches, ``batch_process`` routes them into
D_H / D_RL, ``process_optim_batch`` draws the balanced batch, the optimisation stepper applies
the loss, ``post_optim`` steps the target updater once per gradient step, and
``post_steps_log`` evaluates and checkpoints. :func:`build_run` plugs a registered method
(:mod:`~torchrl_sherpa.training.methods`) into it; :func:`train` owns the run's life: its
directory (:class:`~torchrl_sherpa.training.rundir.RunDir`), resume, signals and the summary.
"""

from __future__ import annotations

import logging
import os
import random
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType
from torchrl.trainers import Trainer

from torchrl_sherpa.checkpoint import remove_partial
from torchrl_sherpa.envs import make_env, task_spec
from torchrl_sherpa.evaluation import evaluate
from torchrl_sherpa.heuristics import build_heuristic
from torchrl_sherpa.normalization import RunningNormUpdate, fit_obs_norm
from torchrl_sherpa.training.collection import TrainEnvFactory
from torchrl_sherpa.training.config import SherpaConfig, resolve_device
from torchrl_sherpa.training.levers import autocast_dtype
from torchrl_sherpa.training.factories import make_collector, make_logger, make_optimizer, make_target_updater, running_norms
from torchrl_sherpa.training.hooks import (
    CheckpointHook, EvalHook, GuardedOptimizationStepper, HeuristicCheck, NonFiniteLossError, ScheduleStep,
)
from torchrl_sherpa.training.labels import config_label, heuristic_id
from torchrl_sherpa.training.observers import attach_observers
from torchrl_sherpa.training.signals import GracefulStop
from torchrl_sherpa.training.methods import BuildContext, build_method, get_method
from torchrl_sherpa.training.resume import (extends_finished_run, fresh_start, resume_config, resume_point,
                                           resume_target)
from torchrl_sherpa.training.rundir import RunDir, RunSummary
from torchrl_sherpa.training.state import RunState
from torchrl_sherpa.training.validation import validate_config

__all__ = ["SherpaRun", "TrainingInterrupted", "build_run", "restore_run", "task_heuristic", "train"]

log = logging.getLogger(__name__)


class TrainingInterrupted(RuntimeError):
    """Raised by :func:`train` after a SIGINT/SIGTERM stop, once the checkpoint is written;
    ``signum`` is the signal (a recipe exits with ``128 + signum``: 130, 143)."""

    def __init__(self, message: str, signum: int = signal.SIGINT) -> None:
        super().__init__(message)
        self.signum = int(signum)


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
    state: RunState
    extras: dict = field(default_factory=dict)

    @property
    def rundir(self) -> RunDir:
        return RunDir(self.run_dir)


def task_heuristic(cfg: DictConfig):
    """The run's heuristic (:func:`~torchrl_sherpa.heuristics.build_heuristic` from ``heuristic.*``)."""
    h = cfg.heuristic
    return build_heuristic(cfg.env.task, h.variant, h.get("source"), bool(h.get("compile", False)), int(cfg.seed))


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def build_run(
    cfg: DictConfig, run_dir: str | os.PathLike, start_frames: int = 0, wandb_id: str | None = None
) -> SherpaRun:
    """Builds envs, networks, policy, buffers, loss, collector, logger and the Trainer with hooks.

    ``start_frames > 0`` builds the run for a resume: the collector collects only the remaining
    frames, the envs are re-seeded with ``seed + start_frames`` (gym envs cannot restore their
    RNG), and the input normaliser is not refitted (its statistics come from the checkpoint).
    """
    validate_config(cfg)
    run_dir, seed = Path(run_dir), int(cfg.seed)
    _seed_everything(seed)
    device = resolve_device(cfg.device)
    method = get_method(cfg.method)
    max_steps = task_spec(cfg.env.task).max_episode_steps

    heuristic = task_heuristic(cfg)
    # +PR: the condition set C_1..C_K is a set of predicates on the state (no heuristic state);
    # continue_on_success changes the training episodes only: evaluation plays the task's own
    env_fn = TrainEnvFactory(cfg.env.task, heuristic if cfg.phase_reward else None, num_envs=cfg.env.num_envs,
                             seed=seed, device="cpu", parallel=cfg.env.parallel,
                             continue_on_success=cfg.env.continue_on_success)
    env = env_fn()
    eval_env = make_env(cfg.env.task, num_envs=cfg.eval.num_envs, seed=seed + 10_000, device="cpu")
    generator = torch.Generator().manual_seed(seed)
    rb_gen = torch.Generator().manual_seed(seed + 1)

    def fit_norms(modules, heuristic_share: float) -> int:
        # frozen statistics from a few episodes of random (and, for the methods that use it,
        # heuristic) steps, fitted before the loss copies the networks; a resumed run takes
        # them from its checkpoint. These frames are reported as "norm_frames".
        if not cfg.network.obs_norm or start_frames:
            return 0
        return fit_obs_norm(running_norms(*modules), env, heuristic, cfg.network.obs_norm_episodes, max_steps,
                            seed, heuristic_prob=heuristic_share)

    parts = build_method(BuildContext(cfg, env, heuristic, device, generator, rb_gen, fit_norms, run_dir=run_dir))
    fused = cfg.optim.fused
    # the trained loss: it owns the base loss's parameters and any of its own (an IL discriminator)
    optimizer = make_optimizer(parts.loss, lr=cfg.optim.lr, alpha_lr=cfg.optim.alpha_lr,
                               fused=None if fused == "auto" else fused,
                               **(method.optim_rates(cfg) if method.optim_rates is not None else {}))
    kind = method.target_update if cfg.optim.target_update == "auto" else cfg.optim.target_update
    target_updater = make_target_updater(parts.base_loss, kind, cfg.optim.hard_update_interval, cfg.optim.tau)
    if start_frames:
        env.set_seed(seed + int(start_frames))
    remote = bool(cfg.collector.asynchronous)
    collector = make_collector(env, parts.policy, cfg.collector.frames_per_batch,
                               cfg.collector.total_frames - int(start_frames), device=device,
                               create_env_fn=env_fn if remote else None, seed=seed + int(start_frames))
    ident = _identity(cfg)
    logger = make_logger(
        cfg.logger.backend, str(run_dir),
        exp_name=cfg.logger.exp_name or f"{ident['label']}_{cfg.env.task}_{ident['variant']}_s{seed}",
        project=cfg.logger.project, config=OmegaConf.to_container(cfg, resolve=True), wandb_id=wandb_id,
        init_timeout=cfg.logger.init_timeout, group=cfg.logger.group or f"{cfg.env.task}/{ident['label']}",
        tags=[*cfg.logger.tags, cfg.env.task, ident["label"], ident["variant"]], job_type=cfg.logger.job_type,
    )
    stepper = GuardedOptimizationStepper(cfg.optim.on_nonfinite, parts.delayed_terms, cfg.optim.max_skipped,
                                         cfg.optim.skip_window, autocast_dtype(cfg), device.type, cfg.compile, device)
    trainer = Trainer(
        collector=collector, total_frames=cfg.collector.total_frames, frame_skip=1,
        optim_steps_per_batch=max(1, int(round(cfg.collector.frames_per_batch * cfg.optim.utd_ratio))),
        loss_module=parts.loss, optimizer=optimizer, optimization_stepper=stepper, logger=logger,
        clip_grad_norm=False, clip_norm=None, progress_bar=bool(cfg.progress_bar),
        log_interval=cfg.logger.log_interval, save_trainer_file=None,
    )
    trainer.collected_frames = int(start_frames)
    if callable(getattr(parts.policy, "check_finite", None)):
        # before the replay's hook: a batch in which the heuristic acted with NaN is not stored
        trainer.register_op("batch_process", HeuristicCheck(parts.policy, remote=remote))
    if cfg.network.obs_norm_running:  # before the replay's hook; on every batch, the warm-up's included
        trainer.register_op("batch_process", RunningNormUpdate(parts.actor, parts.base_loss))
    if callable(getattr(parts.policy, "prob", None)):  # a decaying injection schedule (saved with the policy)
        trainer.register_op("batch_process", ScheduleStep(parts.policy))
    if callable(getattr(parts.loss, "set_frames", None)):  # bc.decay_frames: the weight follows the frames
        trainer.register_op("pre_optim_steps", lambda: parts.loss.set_frames(trainer.collected_frames))
    parts.replay.register(trainer)
    # once per gradient step (the Trainer's TargetNetUpdaterHook would step once per batch)
    trainer.register_op("post_optim", target_updater.step)
    eval_hook = EvalHook(eval_env, parts.actor, cfg.eval.every_frames, cfg.eval.episodes, max_steps, logger,
                         stop_at=cfg.eval.stop_at_success, milestones=heuristic, seed=seed + 10_000)
    eval_hook.register(trainer)
    critics = attach_observers(trainer, cfg, method, parts, logger, stepper, eval_hook, RunDir(run_dir).videos_dir)
    # every stateful part once, by name: a checkpoint saves and restores exactly these
    state = RunState(
        cfg,
        parts={"loss": parts.loss, "optimizer": optimizer, "policy": parts.policy, "stepper": stepper,
               "eval": eval_hook},
        attrs={"target_updater": (target_updater, "counter"), "replay": (parts.replay, "routed_frames"),
               # TorchRL's own counters: the optim_steps scalar and the logging schedule go on
               "trainer": (trainer, "_optim_count", "_last_log"),
               **({} if critics is None else {"critics": (critics, "next_frames", "outside_since", "first_outside")})},
        generators={"relay": generator, "replay": rb_gen},
        buffers=parts.replay.buffers(), meta={"critic_outside_frame": lambda: getattr(critics, "first_outside", None)},
        optional=("trainer", "critics"),
    )
    for name in ("policy", "stepper"):
        trainer.register_module(name, state.parts[name])
    return SherpaRun(
        cfg=cfg, run_dir=run_dir, env=env, eval_env=eval_env, actor=parts.actor, heuristic=heuristic,
        policy=parts.policy, loss=parts.loss, optimizer=optimizer, target_updater=target_updater,
        replay=parts.replay, collector=collector, logger=logger, trainer=trainer, eval_hook=eval_hook,
        stepper=stepper, state=state, extras={"norm_frames": parts.norm_frames, "parts": parts, "critics": critics},
    )


def restore_run(run: SherpaRun, checkpoint: str | os.PathLike) -> dict[str, Any]:
    """Loads a checkpoint into a run built by ``build_run(cfg, run_dir, start_frames=...)``."""
    state = run.state.restore(checkpoint)
    run.extras["norm_frames"] = state.get("norm_frames", 0)
    if run.extras.get("critics") is not None:  # the checkpoint's value: None if never left, or older than the field
        run.extras["critics"].first_outside = state.get("critic_outside_frame")
    run.trainer.collected_frames = int(state["frames"])
    return state


def _wandb_id(logger) -> str | None:
    exp = getattr(logger, "experiment", None)
    return getattr(exp, "id", None) if exp is not None else None


def _finished(rundir: RunDir) -> RunSummary | None:
    try:
        return rundir.read_summary()
    except ValueError as err:
        raise ValueError(f"{rundir.summary_path} is no run summary ({err}); rerun with force=true, "
                         "or remove the file.") from None


def _identity(cfg: DictConfig) -> dict[str, Any]:
    """The summary fields that name the run (task, method, label, heuristic, segments, seed)."""
    return {
        "task": cfg.env.task, "method": cfg.method,
        "label": config_label(cfg),
        "variant": heuristic_id(cfg.heuristic.variant, cfg.heuristic.get("source")),
        "heuristic_source": cfg.heuristic.get("source"), "seed": int(cfg.seed),
    }


def _heuristic_only(cfg: DictConfig, rundir: RunDir) -> RunSummary:
    """``method=heuristic``: no learning; the heuristic is evaluated like the actor would be.

    Its success is constant over training, so the curve is that value at frame 0 and at
    ``collector.total_frames`` and the summary has the same fields as a learning run's.
    """
    t0 = time.perf_counter()
    rundir.write_config(cfg)
    heuristic = task_heuristic(cfg)
    env = make_env(cfg.env.task, num_envs=cfg.eval.num_envs, seed=int(cfg.seed) + 10_000)
    try:
        success = evaluate(env, heuristic, cfg.eval.episodes, task_spec(cfg.env.task).max_episode_steps,
                           ExplorationType.RANDOM).success
    finally:
        env.close()
    wall = time.perf_counter() - t0
    summary = RunSummary.from_curve(
        [0, int(cfg.collector.total_frames)], [success, success], **_identity(cfg),
        heuristic_success=100.0 * success, wall_time_s=wall, eval_time_s=wall,
    )
    rundir.write_summary(summary)
    return summary


def train(cfg: DictConfig, run_dir: str | os.PathLike, overrides: Sequence[str] | None = None) -> dict[str, Any]:
    """Runs the configured method and writes ``summary.json`` in ``run_dir``; returns the summary.

    * A run directory that already holds ``summary.json`` returns that summary at once (so a
      re-launched sweep skips finished runs), unless ``force=true``, or a ``resume`` asks for a
      larger ``collector.total_frames``: then it goes on from its last checkpoint, and the old
      summary is kept as ``summary_<frames>frames.json``.
    * ``resume=auto`` continues from the newest loadable checkpoint in ``run_dir`` if any;
      ``resume=<run dir>`` continues that run, ``resume=<run dir>/checkpoints/ckpt_<frames>``
      that checkpoint. The config is the checkpoint's, with the user's ``overrides`` (the Hydra
      command line; ``None``: every key of ``cfg`` is compared) applied where they are safe
      (:func:`~torchrl_sherpa.training.resume.resume_config`).
    * The run directory is locked while the run works in it (a second process is refused).
    * SIGINT/SIGTERM finish the current batch, write a checkpoint and raise
      :class:`TrainingInterrupted` naming the signal and the resume command.
    """
    validate_config(cfg)  # refuse before making anything
    rundir, explicit = resume_target(cfg.get("resume"), run_dir)
    done = None if cfg.get("force", False) else _finished(rundir)
    more = None if done is None else extends_finished_run(cfg, done.total_frames, overrides)
    if done is not None and more is None:
        log.info("%s exists: this run is complete, returning its summary", rundir.summary_path)
        return done.to_dict()
    with rundir.lock():
        for partial in remove_partial(rundir.checkpoints_dir):
            log.warning("removed %s, a checkpoint whose writing was cut off", partial)
        ckpt_path, head = resume_point(rundir, cfg.get("resume"), explicit)
        if head is not None and "config" in head:
            cfg = OmegaConf.merge(OmegaConf.structured(SherpaConfig), resume_config(head["config"], cfg, overrides))
            validate_config(cfg)
        if head is not None:
            RunState(cfg).check_config(head, ckpt_path)
        # only once the resume is accepted: a refused one leaves a finished run as it was
        if more is not None:  # the old summary is kept beside, and the run reads as in progress
            rundir.keep_summary_aside(done.total_frames)
            log.info("%s finished at %d frames: going on to %d", rundir.path, done.total_frames, more)
        if not get_method(cfg.method).learns:
            return _heuristic_only(cfg, rundir).to_dict()
        if head is not None:
            log.info("resuming %s from %s (frame %d)", rundir.path, ckpt_path, int(head["frames"]))
            if explicit is not None:
                for moved in rundir.set_aside_newer(int(head["frames"])):
                    log.warning("resuming from the older %s: the newer %s is set aside, so that resume=auto "
                                "goes on with this timeline", ckpt_path.name, moved)
        else:
            fresh_start(cfg, rundir)
        rundir.write_config(cfg, fresh=head is None)
        return _run(cfg, rundir, ckpt_path, head or {}).to_dict()


def _mean(xs: list[float]) -> float | None:
    return round(sum(xs) / len(xs), 2) if xs else None


def _run(cfg: DictConfig, rundir: RunDir, ckpt_path: Path | None, head: dict) -> RunSummary:
    t0, before = time.perf_counter(), float(head.get("wall_time_s", 0.0))
    # this process's CPU, all threads (not collector workers); None if a leg's checkpoint predates it
    c0, cpu_before = time.process_time(), head.get("cpu_time_s", None if head.get("frames") else 0.0)
    cpu = lambda: None if cpu_before is None else float(cpu_before) + time.process_time() - c0  # noqa: E731
    run = build_run(cfg, rundir.path, start_frames=int(head.get("frames", 0)), wandb_id=head.get("wandb_id"))
    if ckpt_path is not None:
        restore_run(run, ckpt_path)
    run.state.meta.update(norm_frames=run.extras["norm_frames"], wandb_id=_wandb_id(run.logger),
                          wall_time_s=lambda: before + time.perf_counter() - t0, cpu_time_s=cpu)
    ckpt = CheckpointHook(run, cfg.checkpoint.every_frames, cfg.checkpoint.keep)
    ckpt.seconds = float(head.get("checkpoint_time_s", 0.0))  # summed over the legs, as the wall time
    run.state.meta.update(checkpoint_time_s=lambda: ckpt.seconds)
    run.trainer.register_op("post_steps_log", ckpt)  # after the EvalHook (see CheckpointHook)
    heuristic_success = None
    if cfg.eval.heuristic_baseline:
        heuristic_success = evaluate(run.eval_env, run.heuristic, cfg.eval.episodes,
                                     task_spec(cfg.env.task).max_episode_steps, ExplorationType.RANDOM).success
        if run.logger is not None:  # a constant line beside eval/success, at every evaluation
            run.eval_hook.callbacks.append(
                lambda frames, _: run.logger.log_scalar("eval/heuristic_success", heuristic_success, step=frames))
    with GracefulStop(run.trainer) as stop:
        if run.trainer.collected_frames < cfg.collector.total_frames and run.eval_hook.stopped_at is None:
            try:
                run.trainer.train()
            except NonFiniteLossError as err:
                last = rundir.latest_checkpoint()
                raise NonFiniteLossError(f"{err} {'The latest checkpoint, ' + str(last) + ', is kept.' if last else 'No checkpoint has been written yet.'}") from None
        ckpt.save()  # a signal during the write is only acknowledged (see GracefulStop)
    if stop.signum is not None and run.eval_hook.stopped_at is None:
        raise TrainingInterrupted(
            f"Training stopped (received {signal.Signals(stop.signum).name}) at frame {run.trainer.collected_frames}; "
            f"checkpoint {ckpt.last}. Continue with: python recipes/sherpa_sac.py resume={rundir.path}",
            signum=stop.signum,
        )
    curve = run.eval_hook.curve
    summary = RunSummary.from_curve(
        [f for f, _ in curve], [s for _, s in curve], **_identity(cfg), total_frames=int(run.trainer.collected_frames),
        t_max=max(int(cfg.collector.total_frames), int(run.trainer.collected_frames)),  # eq. 12: the budget
        num_segments=cfg.relay.num_segments, phase_reward=bool(cfg.phase_reward), stopped_at_success=run.eval_hook.stopped_at,
        switch_horizon=getattr(run.extras["parts"].policy, "switch_horizon", None),
        heuristic_success=None if heuristic_success is None else 100.0 * heuristic_success,
        norm_frames=run.extras["norm_frames"], resumed_from=None if ckpt_path is None else str(ckpt_path),
        updates=run.stepper.updates, skipped_updates=run.stepper.skipped, buffer_sizes=run.replay.sizes(),
        critic_outside_frame=getattr(run.extras["critics"], "first_outside", None),
        wall_time_s=before + time.perf_counter() - t0, cpu_time_s=cpu(),
        eval_time_s=run.eval_hook.seconds,
        checkpoint_time_s=ckpt.seconds, load_avg=_mean(run.eval_hook.loads), host_cpus=os.cpu_count() or 0,
    )
    rundir.write_summary(summary)
    if run.logger is not None:
        for k in ("max_success", "auc", "final_success"):
            run.logger.log_scalar(f"summary/{k}", getattr(summary, k), step=summary.total_frames)
        finish = getattr(getattr(run.logger, "experiment", None), "finish", None)
        if callable(finish) and cfg.logger.backend == "wandb":
            finish()
    return summary


#: names this module had before the split, and where each is now
_MOVED = {
    "METHODS": "torchrl_sherpa.training.method_names() (or the registry torchrl_sherpa.training.METHODS)",
    "make_task_heuristic": "torchrl_sherpa.training.task_heuristic",
    "register_resolvers": "torchrl_sherpa.training.register_resolvers",
}


def __getattr__(name: str):
    if name in _MOVED:
        raise ImportError(f"torchrl_sherpa.training.trainer.{name} moved: use {_MOVED[name]}.")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
