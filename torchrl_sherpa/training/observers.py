"""Trainer hooks that only observe: eval videos (:class:`VideoHook`) and training metrics
(:class:`TrainMetrics`) for the run's logger."""

from __future__ import annotations

import atexit
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.trainers import Trainer

from torchrl_sherpa.envs import task_spec
from torchrl_sherpa.training.hooks import EvalHook
from torchrl_sherpa.video import caption, make_render_env, render_episode, resize, write_video

__all__ = ["TrainMetrics", "VideoHook"]


class VideoHook:
    """Renders one deterministic eval episode every ``every`` evaluations; GIF to disk, W&B when enabled.

    Wiring: ``hook.attach(eval_hook)`` appends it to ``eval_hook.callbacks``, which
    :class:`EvalHook` calls as ``callback(frames, success)`` after each evaluation (the first is
    the untrained actor at frame 0, which is evaluation 0).

    Args:
        task: the run's task (its own render env is built lazily, seed ``seed``).
        actor: the learned actor (the one the EvalHook evaluates).
        every: a video at evaluations 0, every, 2·every, …
        out_dir: where ``eval_<frames>.gif`` go.
        logger: a torchrl logger; a W&B one also gets ``eval/video`` at the eval frame.

    Examples:
        >>> hook = VideoHook("FetchReach-v4", actor=None, every=4, out_dir="/tmp/v")
        >>> hook.due(0), hook.due(1), hook.due(4)
        (True, False, True)
    """

    def __init__(self, task: str, actor, every: int, out_dir, logger=None, seed: int = 30_000,
                 fps: int = 25, width: int = 240) -> None:
        if every < 1:
            raise ValueError("eval.video_every must be >= 1 (0 turns the hook off: do not build it).")
        self.task, self.actor, self.every = task, actor, int(every)
        self.out_dir, self.logger, self.seed, self.fps, self.width = Path(out_dir), logger, seed, fps, width
        self.eval_hook: EvalHook | None = None
        self.env = None
        self.written: list[Path] = []

    def due(self, index: int) -> bool:
        return index % self.every == 0

    def attach(self, eval_hook: EvalHook) -> "VideoHook":
        self.eval_hook = eval_hook
        eval_hook.callbacks.append(self)
        return self

    def __call__(self, frames: int, success: float) -> None:
        # the evaluation's index is its place in the eval curve (so it survives a resume)
        index = len(self.eval_hook.curve) - 1 if self.eval_hook is not None else len(self.written) * self.every
        if not self.due(index):
            return
        if self.env is None:
            self.env = make_render_env(self.task, self.seed)
            atexit.register(self.close)  # before interpreter teardown, while the GL display lives
        clip, ok = render_episode(self.env, self.actor, task_spec(self.task).max_episode_steps, seed=self.seed)
        clip = caption(resize(clip, self.width), f"{frames} frames {'success' if ok else 'fail'}")
        path = write_video(clip, self.out_dir / f"eval_{int(frames):09d}.gif", self.fps)
        self.written.append(path)
        exp = getattr(self.logger, "experiment", None)
        if exp is not None and type(self.logger).__name__ == "WandbLogger":
            import wandb

            payload = {"eval/video": wandb.Video(str(path), format="gif")}
            if hasattr(self.logger, "_log_payload"):  # keeps torchrl's step axis
                self.logger._log_payload(payload, step=int(frames))
            else:
                exp.log(payload)

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None


class TrainMetrics:
    """Training scalars every ``every_frames`` collected frames (``post_steps`` hook).

    Logs ``train/heuristic_share`` (the share of collected steps the heuristic took, from
    ``relay_source``), ``train/episode_return`` and ``train/success`` (over the training
    episodes that ended since the last log), ``train/buffer_<name>`` (each replay buffer's size),
    ``train/updates`` (real gradient steps: warm-up batches that ran none do not count), and
    ``time/env_steps_per_s`` and ``time/updates_per_s`` (wall clock since the last log).

    Examples:
        >>> TrainMetrics(logger=None, stepper=None, replay=None, every_frames=1000).every_frames
        1000
    """

    def __init__(self, logger, stepper, replay, every_frames: int) -> None:
        self.logger, self.stepper, self.replay, self.every_frames = logger, stepper, replay, int(every_frames)
        self.trainer: Trainer | None = None
        self._reset_window()
        self._returns: torch.Tensor | None = None  # running return of each env's current episode

    def _reset_window(self) -> None:
        self.t0, self.frames0 = time.perf_counter(), None
        self.updates0 = self.stepper.updates if self.stepper is not None else 0
        self.steps = self.heuristic_steps = 0
        self.ended: list[float] = []
        self.successes: list[bool] = []

    def register(self, trainer: Trainer) -> None:
        self.trainer = trainer
        # the first window opens when training starts: after a resume's restore, so its update
        # count (and clock) are the resumed run's, not the freshly built stepper's 0
        trainer.register_op("setup", self._reset_window)
        trainer.register_op("pre_steps_log", self)

    def __call__(self, batch: TensorDictBase) -> None:
        frames = self.trainer.collected_frames
        if self.frames0 is None:
            self.frames0 = frames - batch.numel()
        mask = batch.get(("collector", "mask"), None)
        valid = mask.reshape(*batch.shape) if mask is not None else torch.ones(batch.shape, dtype=torch.bool)
        self.steps += int(valid.sum())
        source = batch.get("relay_source", None)
        if source is not None:
            self.heuristic_steps += int((source.reshape(*batch.shape) == 1)[valid].sum())
        self._episodes(batch)
        if frames - self.frames0 >= self.every_frames:
            self._log(frames)

    def _episodes(self, batch: TensorDictBase) -> None:
        """Returns and successes of the episodes that ended in ``batch`` (``[N, T]`` or ``[T]``)."""
        b = batch if batch.ndim > 1 else batch.unsqueeze(0)
        reward = b.get(("next", "reward")).reshape(*b.shape).double()
        done = b.get(("next", "done")).reshape(*b.shape)
        success = b.get(("next", "is_success"), torch.zeros_like(done)).reshape(*b.shape)
        if self._returns is None or self._returns.shape[0] != b.shape[0]:
            self._returns = torch.zeros(b.shape[0], dtype=torch.float64)
        for t in range(b.shape[1]):
            self._returns += reward[:, t]
            for i in done[:, t].nonzero().flatten().tolist():
                self.ended.append(float(self._returns[i]))
                self.successes.append(bool(success[i, t]))
                self._returns[i] = 0.0

    def _log(self, frames: int) -> None:
        dt = max(time.perf_counter() - self.t0, 1e-9)
        scalars = {"time/env_steps_per_s": (frames - self.frames0) / dt,
                   "train/updates": float(self.stepper.updates),
                   "time/updates_per_s": (self.stepper.updates - self.updates0) / dt}
        if self.steps:
            scalars["train/heuristic_share"] = self.heuristic_steps / self.steps
        if self.ended:
            scalars["train/episode_return"] = sum(self.ended) / len(self.ended)
            scalars["train/success"] = sum(self.successes) / len(self.successes)
        for name, size in (self.replay.sizes() or {}).items():
            scalars[f"train/buffer_{name}"] = float(size)
        for k, v in scalars.items():
            self.logger.log_scalar(k, v, step=int(frames))
        self._reset_window()
