"""Trainer hooks that only observe: eval videos (:class:`VideoHook`), training metrics
(:class:`TrainMetrics`) for the run's logger, and the critics' values against the return range
(:class:`CriticRange`)."""

from __future__ import annotations

import atexit
import logging
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.trainers import Trainer

from torchrl_sherpa.critics import OUTSIDE_MARGIN, critic_values, range_stats
from torchrl_sherpa.envs import task_spec
from torchrl_sherpa.relay import ACTOR, HEURISTIC
from torchrl_sherpa.training.hooks import EvalHook
from torchrl_sherpa.training.levers import target_clip_range
from torchrl_sherpa.video import caption, make_render_env, render_episode, resize, write_video

__all__ = ["CriticRange", "TrainMetrics", "VideoHook", "attach_observers"]

log = logging.getLogger(__name__)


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


class CriticRange:
    """The critics' values on the latest update's batch against the range every return lies in.

    Every ``every_frames`` collected frames, after the batch's updates (``post_steps_log``), the
    loss's critics value the rows the last update trained on (kept by ``post_optim_log``: no
    extra sample, so the replay's random draws are those of a run without it) and the run's
    logger gets ``critic/q_mean``, ``critic/q_min``, ``critic/q_max``, ``critic/share_above``,
    ``critic/share_below`` and ``critic/share_outside`` (:func:`~torchrl_sherpa.critics.range_stats`,
    over all critics and rows), and ``critic/q_mean_heuristic`` / ``critic/q_mean_actor`` where the
    rows carry ``relay_source``.

    A value counts as outside more than half the range's width past an edge (or not finite). Once
    more than ``warn_share`` of the values have been outside at every measurement for
    ``patience_frames`` frames, :attr:`first_outside` takes the frame that spell began and a warning
    names it: the critic has likely diverged (``value.target_clip=true`` clamps its targets). The
    patience is there because a SAC critic's soft values carry the entropy bonus, ``-α log π``
    summed over the horizon, which early in a run (α near its initial 1) lifts them above the
    ceiling for a while: a FetchStack critic reached 9.8 at 7,000 env steps and fell back under 6
    by 10,000. Healthy FetchStack and PandaStack critics at 200,000 env steps have no value
    outside; the one diverged FetchStack critic measured had 13–17% outside at 190k–200k.

    Args:
        loss: the run's SAC-family or TD3 loss (``qvalue_network`` with stacked
            ``qvalue_network_params``).
        low, high: the return range (:func:`~torchrl_sherpa.training.levers.target_clip_range`).
        every_frames: frames between two measurements (``logger.log_interval``).
        logger: a torchrl logger, or ``None`` (the warning and :attr:`first_outside` still work).
        warn_share: the share of values outside that counts as left.
        patience_frames: how long the critic must stay outside before it counts as diverged.

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.training.factories import make_qvalue, make_sac_actor, make_sac_loss
        >>> env = make_env("FetchReach-v4")
        >>> loss = make_sac_loss(make_sac_actor(env, (32,)), make_qvalue(env, (32,)))
        >>> sorted(CriticRange(loss, -20.0, 0.0, every_frames=1000).measure(env.rollout(4)))[:3]
        ['q_max', 'q_mean', 'q_min']
    """

    def __init__(self, loss, low: float, high: float, every_frames: int, logger=None,
                 warn_share: float = 0.01, patience_frames: int = 10_000) -> None:
        if not low < high:
            raise ValueError(f"CriticRange needs a range with low < high, got [{low}, {high}].")
        if not 0.0 <= float(warn_share) < 1.0:
            raise ValueError(f"CriticRange's warn_share must lie in [0, 1), got {warn_share}.")
        if int(patience_frames) < 0:
            raise ValueError(f"CriticRange's patience_frames must be >= 0, got {patience_frames}.")
        self.loss, self.low, self.high = loss, float(low), float(high)
        self.every_frames, self.logger, self.warn_share = int(every_frames), logger, float(warn_share)
        self.patience_frames = int(patience_frames)
        self.trainer: Trainer | None = None
        self.rows: TensorDictBase | None = None
        self.next_frames = 0
        self.outside_since: int | None = None  #: the frame the current spell outside began
        self.first_outside: int | None = None  #: the frame the first spell outside that lasted began

    def register(self, trainer: Trainer) -> None:
        self.trainer = trainer
        trainer.register_op("post_optim_log", self._keep)
        trainer.register_op("post_steps_log", self)

    def _keep(self, sub_batch: TensorDictBase) -> None:
        self.rows = sub_batch

    def measure(self, rows: TensorDictBase) -> dict[str, float]:
        """:func:`~torchrl_sherpa.critics.range_stats` of every critic's values on ``rows``, with
        the mean per source where they carry ``relay_source``."""
        device = next(iter(self.loss.qvalue_network_params.values(True, True))).device
        rows = rows.reshape(-1).select(*self.loss.qvalue_network.in_keys, "relay_source", strict=False).to(device)
        q = critic_values(self.loss, rows)
        stats = range_stats(q, self.low, self.high)
        source = rows.get("relay_source", None)
        if source is not None:
            source = source.reshape(1, -1).expand_as(q)
            for name, value in (("heuristic", HEURISTIC), ("actor", ACTOR)):
                if bool((source == value).any()):
                    stats[f"q_mean_{name}"] = float(q[source == value].mean())
        return stats

    def __call__(self, batch: TensorDictBase | None = None) -> None:
        frames = int(self.trainer.collected_frames) if self.trainer is not None else 0
        if self.rows is None or frames < self.next_frames:
            return
        self.next_frames = frames + self.every_frames
        stats, self.rows = self.measure(self.rows), None
        if self.logger is not None:
            for k, v in stats.items():
                self.logger.log_scalar(f"critic/{k}", v, step=frames)
        if not stats["share_outside"] > self.warn_share:
            self.outside_since = None
            return
        if self.outside_since is None:
            self.outside_since = frames
        if self.first_outside is None and frames - self.outside_since >= self.patience_frames:
            self.first_outside = self.outside_since
            log.warning(
                "frames %d-%d: more than %.0f%% of the critics' values on the update batches lie more than %g past "
                "the return range [%g, %g] (now %.1f%%, max %.1f, mean %.1f): the critic has likely diverged. "
                "value.target_clip=true clamps its targets to the range.", self.outside_since, frames,
                100 * self.warn_share, OUTSIDE_MARGIN * (self.high - self.low), self.low, self.high,
                100 * stats["share_outside"], stats["q_max"], stats["q_mean"])


def attach_observers(trainer: Trainer, cfg, method, parts, logger, stepper, eval_hook: EvalHook,
                     videos_dir) -> CriticRange | None:
    """The observing hooks of a run: :class:`TrainMetrics` (with a logger), :class:`VideoHook`
    (``eval.video_every``) and, for a method whose critics learn the env's rewards (SAC or TD3,
    not the IL methods' learned rewards), :class:`CriticRange`, which it returns (else ``None``)."""
    if logger is not None:
        TrainMetrics(logger, stepper, parts.replay, cfg.logger.log_interval).register(trainer)
    if cfg.eval.video_every:
        VideoHook(cfg.env.task, parts.actor, cfg.eval.video_every, videos_dir, logger).attach(eval_hook)
    bounded = 0.0 <= cfg.optim.gamma < 1.0 and cfg.value.reward_floor < cfg.value.reward_ceiling
    if method.make_loss is not None or not bounded or not hasattr(parts.base_loss, "qvalue_network_params"):
        return None
    critics = CriticRange(parts.base_loss, *target_clip_range(cfg), cfg.logger.log_interval, logger)
    critics.register(trainer)
    return critics
