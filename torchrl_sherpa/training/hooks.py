"""Trainer hooks: the NaN-guarding optimisation stepper, evaluation, the heuristic NaN check,
the injection schedule and periodic checkpoints (eval videos and training metrics:
:mod:`~torchrl_sherpa.training.observers`). Each registers itself on a :class:`~torchrl.trainers.Trainer`
and, where it has state, is registered as a Trainer module so its state travels with the run's
checkpoint (:class:`~torchrl_sherpa.training.state.RunState`).
"""

from __future__ import annotations

import collections
import logging
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType
from torchrl.trainers import DefaultOptimizationStepper, Trainer

from torchrl_sherpa.relay import HEURISTIC
from torchrl_sherpa.training.compiling import compiled_loss, update_function, with_autocast
from torchrl_sherpa.training.validation import check_stop_at
from torchrl_sherpa.training.evaluation import evaluate, milestone_checks

__all__ = [
    "CheckpointHook", "EvalHook", "GuardedOptimizationStepper", "HeuristicCheck", "NonFiniteLossError", "ScheduleStep",
    "eval_seed",
]

log = logging.getLogger(__name__)


class NonFiniteLossError(FloatingPointError):
    """A loss term or a parameter became NaN/inf."""


class GuardedOptimizationStepper(DefaultOptimizationStepper):
    """:class:`~torchrl.trainers.DefaultOptimizationStepper` that refuses non-finite losses.

    Before the backward pass each loss term is checked; a NaN/inf raises
    :class:`NonFiniteLossError` naming the term and the update count (``on_nonfinite="raise"``),
    or the batch is skipped and counted in :attr:`skipped` (``on_nonfinite="skip"``).
    ``delayed_terms`` (``{"loss_actor": 2}`` for TD3) keeps a term out of the gradient except
    on every k-th update; it is still computed and logged. ``autocast`` (``torch.bfloat16``)
    computes the loss forward under :func:`torch.autocast` on ``device_type`` (``optim.autocast``;
    the backward pass follows the forward's dtypes, the parameters and Adam stay float32).
    ``compile`` (the run's ``compile`` section, :mod:`~torchrl_sherpa.training.compiling`):
    ``update`` compiles the loss forward, ``cudagraphs`` runs the whole update as one CUDA graph,
    and ``check_every=k > 1`` checks the losses once every k updates, after the steps, from a flag
    kept on the device (both of these only raise: they cannot skip a batch already stepped).

    Examples:
        >>> stepper = GuardedOptimizationStepper("skip", {"loss_actor": 2})
        >>> stepper.state_dict()
        {'skipped': 0, 'updates': 0, 'recent': []}
    """

    def __init__(self, on_nonfinite: str = "raise", delayed_terms: dict[str, int] | None = None,
                 max_skipped: float = 0.5, window: int = 100, autocast: torch.dtype | None = None,
                 device_type: str = "cpu", compile: Any = None, device: torch.device | str | None = None) -> None:
        super().__init__()
        self.autocast, self.device_type = autocast, str(device_type)
        # where the loss lives: replay samples (stored on the CPU) are moved to a CUDA loss
        self.device = None if device is None or torch.device(device).type == "cpu" else torch.device(device)
        # the run's compile section (a DictConfig) or a CompileConfig
        opts = {} if compile is None else dict(compile) if hasattr(compile, "keys") else vars(compile)
        self.compile_update, self.compile_mode = bool(opts.get("update", False)), opts.get("mode")
        self.cudagraphs, self.warmup = bool(opts.get("cudagraphs", False)), int(opts.get("warmup", 3))
        self.check_every = int(opts.get("check_every", 1))
        if (self.cudagraphs or self.check_every > 1) and on_nonfinite != "raise":
            raise ValueError("compile.cudagraphs and compile.check_every > 1 need on_nonfinite='raise'.")
        if (self.cudagraphs or self.compile_update) and delayed_terms:
            # a captured graph holds one choice of terms; a compiled backward hands zero gradients
            # (not None) to the parameters of a term left out, so Adam would still move them
            what = "compile.cudagraphs=true" if self.cudagraphs else "compile.update=true"
            raise ValueError(f"{what}: the update alternates its terms ({dict(delayed_terms)}, TD3's delayed actor), "
                             f"which the compiled update would not reproduce; use {what.replace('true', 'false')}.")
        self._loss_fn: Callable | None = None
        self._update: Callable | None = None
        self._bad: torch.Tensor | None = None  # NaN/inf seen since the last check (check_every > 1)
        if on_nonfinite not in ("raise", "skip"):
            raise ValueError(f"on_nonfinite must be 'raise' or 'skip', got {on_nonfinite!r}.")
        if not 0.0 <= float(max_skipped) <= 1.0 or int(window) < 1:
            raise ValueError(f"max_skipped={max_skipped} must be in [0, 1] and window={window} >= 1.")
        self.on_nonfinite = on_nonfinite
        self.max_skipped, self.window = float(max_skipped), int(window)
        self._recent: collections.deque[bool] = collections.deque(maxlen=self.window)
        self.delayed_terms = {k: int(v) for k, v in (delayed_terms or {}).items()}
        if any(v < 1 for v in self.delayed_terms.values()):
            raise ValueError(f"update periods must be >= 1, got {self.delayed_terms}.")
        self.skipped = 0
        self.updates = 0

    def _terms(self, losses: TensorDictBase) -> list[str]:
        # a delayed term (TD3's actor) enters the gradient on every k-th update only
        return [k for k in losses.keys() if k.startswith("loss") and self.updates % self.delayed_terms.get(k, 1) == 0]

    def loss_function(self, trainer: Trainer) -> Callable[[TensorDictBase], TensorDictBase]:
        """The loss forward this stepper calls: the Trainer's, or its compiled twin (``compile.update``),
        under autocast when ``optim.autocast`` asks for it."""
        if self._loss_fn is None:
            fn = compiled_loss(trainer.loss_module, self.compile_mode) if self.compile_update else trainer.compute_loss
            self._loss_fn = with_autocast(fn, self.autocast, self.device_type)
        return self._loss_fn

    def _step_then_check(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        if self._update is None:
            self._update = update_function(self.loss_function(trainer), trainer.optimizer, self._terms,
                                           self.cudagraphs, self.warmup)
        out = self._update(sub_batch)
        total = out.pop("_total")
        bad = ~torch.isfinite(total)
        self._bad = bad if self._bad is None else self._bad | bad
        self.updates += 1
        if self.updates % self.check_every == 0:
            self.check_nonfinite(trainer)
        return out

    def check_nonfinite(self, trainer: Trainer) -> None:
        """Raises if a loss was NaN/inf in an update since the last check (``compile.check_every``)."""
        bad, self._bad = self._bad, None
        if bad is not None and bool(bad):
            raise NonFiniteLossError(
                f"Non-finite loss in one of the {self.check_every} updates up to update {self.updates} (frame "
                f"{trainer.collected_frames}); its step has been taken. Use compile.check_every=1 and "
                "compile.cudagraphs=false to stop before the step (or optim.on_nonfinite=skip to skip such batches)."
            )

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        if self.device is not None and sub_batch.device != self.device:
            sub_batch = sub_batch.to(self.device, non_blocking=True)
        if self.cudagraphs or self.check_every > 1:
            return self._step_then_check(trainer, sub_batch)
        losses = self.loss_function(trainer)(sub_batch)
        terms = {k: losses.get(k) for k in self._terms(losses)}
        total = sum(v.float() for v in terms.values())
        finite = bool(torch.isfinite(total))
        self._recent.append(not finite)
        if not finite:
            bad = [k for k, v in terms.items() if not bool(torch.isfinite(v).all())]
            if self.on_nonfinite == "skip":
                self.skipped += 1
                trainer.optimizer.zero_grad(set_to_none=True)
                n_bad = sum(self._recent)
                if len(self._recent) == self.window and n_bad > self.max_skipped * self.window:
                    raise NonFiniteLossError(
                        f"{n_bad} of the last {self.window} updates had a non-finite loss ({', '.join(bad)} "
                        f"at frame {trainer.collected_frames}) and were skipped: more than "
                        f"optim.max_skipped={self.max_skipped:g} of them, so training has stopped "
                        "(the data itself is likely bad: check the heuristic and the env)."
                    )
                return losses.detach()
            raise NonFiniteLossError(
                f"Non-finite loss in {', '.join(bad)} at update {self.updates} "
                f"(frame {trainer.collected_frames}). Set optim.on_nonfinite=skip to skip such batches instead."
            )
        total.backward()
        trainer.optimizer.step()
        trainer.optimizer.zero_grad(set_to_none=True)
        self.updates += 1
        return losses.detach()

    def state_dict(self) -> dict[str, Any]:
        return {"skipped": self.skipped, "updates": self.updates, "recent": list(self._recent)}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.skipped = int(state_dict.get("skipped", 0))
        self.updates = int(state_dict.get("updates", 0))
        self._recent.clear()
        self._recent.extend(bool(b) for b in state_dict.get("recent", ()))


def eval_seed(seed: int, frames: int) -> int:
    """The env seed of the in-run evaluation at ``frames``: a function of ``(seed, frames)`` alone
    (NumPy's ``SeedSequence``: nearby frame counts give unrelated seeds, apart from the plain
    ``seed + k`` of the training envs).

    Examples:
        >>> eval_seed(10_000, 2500) == eval_seed(10_000, 2500) != eval_seed(10_000, 5000)
        True
    """
    return int(np.random.SeedSequence([int(seed), int(frames)]).generate_state(1)[0])


class EvalHook:
    """Evaluates the actor alone, deterministically, every ``every_frames`` collected frames.

    Registered at ``post_steps_log``. Keeps the curve ``[(frames, success), ...]``, logs
    ``eval/success`` at the exact frame count, and shows the latest value on the Trainer's bar.
    With ``milestones`` (the run's heuristic), it also logs ``eval/milestone/<name>``: the share
    of the actor's episodes in which each of its milestone conditions held.
    With ``stop_at`` set, the first evaluation whose success is ``>= stop_at`` asks the Trainer to
    stop (``Trainer.request_stop``) and records its frame count in ``stopped_at``. Plays through
    :func:`~torchrl_sherpa.training.evaluation.evaluate`. With ``seed``, the env is re-seeded
    before each evaluation from ``(seed, frames)`` (:func:`eval_seed`), so the evaluation at a
    frame count plays the same episodes whether or not the run was resumed before it.

    Examples:
        >>> hook = EvalHook(env=None, actor=None, every_frames=500, episodes=20, max_steps=50, stop_at=0.9)
        >>> hook.state_dict()
        {'curve': [], 'next_eval': 0, 'stopped_at': None, 'loads': [], 'seconds': 0.0}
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
        milestones=None,
        seed: int | None = None,
    ) -> None:
        if every_frames < 1 or episodes < 1:
            raise ValueError("eval.every_frames and eval.episodes must be >= 1.")
        check_stop_at(stop_at)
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
        self.callbacks: list[Callable[[int, float], None]] = []  # after each evaluation (VideoHook)
        self.stop_at = None if stop_at is None else float(stop_at)
        self.stopped_at: int | None = None  # frames of the evaluation that reached stop_at
        self.loads: list[float] = []  # the 1-minute load average at each evaluation
        self.milestones = milestone_checks(milestones)
        self.seed = None if seed is None else int(seed)

    def evaluate(self, frames: int) -> float:
        t0 = time.perf_counter()
        if self.seed is not None:
            self.env.set_seed(eval_seed(self.seed, frames))
        played = evaluate(self.env, self.actor, self.episodes, self.max_steps, ExplorationType.DETERMINISTIC,
                          milestones=self.milestones)
        success = played.success
        self.seconds += time.perf_counter() - t0
        self.curve.append((int(frames), success))
        if hasattr(os, "getloadavg"):  # how many processes shared the cores: the wall time's context
            self.loads.append(round(os.getloadavg()[0], 2))
        if self.logger is not None:
            self.logger.log_scalar("eval/success", success, step=int(frames))
            for name, share in zip(getattr(self.milestones, "condition_names", ()), played.milestones_reached or ()):
                self.logger.log_scalar(f"eval/milestone/{name}", share, step=int(frames))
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
        trainer.register_module(name, self)

    def state_dict(self) -> dict[str, Any]:
        return {"curve": list(self.curve), "next_eval": self.next_eval, "stopped_at": self.stopped_at,
                "loads": list(self.loads), "seconds": self.seconds}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.curve = [tuple(x) for x in state["curve"]]
        self.next_eval = int(state["next_eval"])
        self.stopped_at = state.get("stopped_at")
        self.loads = list(state.get("loads", []))
        self.seconds = float(state.get("seconds", 0.0))  # summed over a resumed run's legs


class HeuristicCheck:
    """``batch_process`` hook: stops the run when the collection policy's heuristic acted with
    a non-finite action during the batch (``policy.check_finite()``: one host sync per batch,
    none per step). Registered before the replay buffer's hook, so a bad batch is not stored.
    ``remote=True`` (the policy steps in a collector's worker, whose count this process cannot
    read) checks the batch's heuristic rows instead."""

    def __init__(self, policy, remote: bool = False) -> None:
        self.policy, self.remote = policy, remote

    def __call__(self, batch: TensorDictBase) -> None:
        if self.remote:
            acted = batch.get(self.policy.source_key).reshape(-1) == HEURISTIC
            action = batch.get(self.policy.action_key).reshape(acted.shape[0], -1)
            self.policy.nonfinite_steps += (acted & ~torch.isfinite(action).all(-1)).sum()
        self.policy.check_finite()
        return None


class ScheduleStep:
    """``batch_process`` hook: advances a step-wise injection schedule by the batch's frames.

    Examples:
        >>> class P:
        ...     frames = 0
        ...     def step(self, n): self.frames += n
        >>> from tensordict import TensorDict
        >>> p = P(); ScheduleStep(p)(TensorDict({}, [10])); p.frames
        10
    """

    def __init__(self, policy) -> None:
        self.policy = policy

    def __call__(self, batch: TensorDictBase) -> None:
        mask = batch.get(("collector", "mask"), None)
        self.policy.step(int(mask.sum()) if mask is not None else batch.numel())
        return None


class CheckpointHook:
    """Saves the run's :class:`~torchrl_sherpa.training.state.RunState` every ``every_frames``
    collected frames into ``<run>/checkpoints`` (the last ``keep`` are kept).

    Registered at ``post_steps_log`` after the :class:`EvalHook`, so a checkpoint written at a
    frame holds that frame's evaluation and a resumed run evaluates on the same frames as an
    uninterrupted one. ``run`` is a :class:`~torchrl_sherpa.training.SherpaRun` (its ``state``,
    ``rundir`` and ``trainer``).

    Examples:
        >>> hook = CheckpointHook(run, every_frames=10_000, keep=2)  # doctest: +SKIP
        >>> run.trainer.register_op("post_steps_log", hook)  # doctest: +SKIP
    """

    def __init__(self, run, every_frames: int, keep: int) -> None:
        self.run = run
        self.every_frames = int(every_frames)
        self.keep = int(keep)
        frames = run.trainer.collected_frames
        self.next_save = (frames // self.every_frames + 1) * self.every_frames if self.every_frames > 0 else 0
        self.seconds = 0.0
        self.last: Path | None = None
        self.last_frames: int | None = None

    def save(self) -> Path:
        """Writes a checkpoint at the current frame, unless the last one written is of this frame
        (a run's closing save after its periodic one). A non-finite loss still pending its check
        (``compile.check_every`` > 1) raises first: no checkpoint holds weights it has stepped."""
        frames = self.run.trainer.collected_frames
        if self.last is not None and self.last_frames == frames and self.last.is_dir():
            return self.last
        stepper = self.run.state.parts.get("stepper")
        if callable(getattr(stepper, "check_nonfinite", None)):
            stepper.check_nonfinite(self.run.trainer)
        t0 = time.perf_counter()
        self.last = self.run.state.save(self.run.rundir.checkpoints_dir, frames, self.keep)
        self.last_frames = frames
        self.seconds += time.perf_counter() - t0
        return self.last

    def __call__(self, batch: TensorDictBase | None = None) -> None:
        if self.every_frames > 0 and self.run.trainer.collected_frames >= self.next_save:
            self.save()
            frames = self.run.trainer.collected_frames
            self.next_save = (frames // self.every_frames + 1) * self.every_frames

