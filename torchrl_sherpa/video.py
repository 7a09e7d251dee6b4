"""Videos of a trained actor and of the heuristic: offscreen rendering, GIF/MP4, eval videos to W&B.

* Fetch tasks render with MuJoCo offscreen: ``MUJOCO_GL=egl`` (libEGL + Mesa's software
  rasteriser, no GPU needed; Debian ``libegl1 libgl1-mesa-dri``) or ``MUJOCO_GL=osmesa``
  (Debian ``libosmesa6``). :func:`ensure_gl` picks one that loads when ``MUJOCO_GL`` is unset,
  and turns a missing or invalid backend into one :class:`GLBackendError` naming the variable
  and the package.
* Panda tasks render with PyBullet's built-in CPU renderer (no GL needed).
* :func:`record_run` loads a run's latest checkpoint and writes deterministic episodes of the
  actor and, side by side (same reset seed) or in their own file, of the heuristic.
* :class:`VideoHook` renders one eval episode every N evaluations of an
  :class:`~torchrl_sherpa.training.EvalHook` (``eval.video_every``) into ``<run>/videos/`` and
  logs it to W&B when the run's logger is W&B.
"""

from __future__ import annotations

import atexit
import ctypes.util
import logging
import os
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

__all__ = ["GLBackendError", "VideoHook", "ensure_gl", "record_run", "render_episode", "write_video"]

log = logging.getLogger(__name__)

#: MuJoCo offscreen backends for a machine without a display: value -> (library, Debian packages)
GL_BACKENDS = {"egl": ("EGL", "libegl1 libgl1-mesa-dri"), "osmesa": ("OSMesa", "libosmesa6")}


class GLBackendError(RuntimeError):
    """No working OpenGL backend for MuJoCo offscreen rendering; the message names the fix."""


def _has_lib(name: str) -> bool:
    return ctypes.util.find_library(name) is not None


def _fix_hint() -> str:
    return ("Set MUJOCO_GL=egl (Debian: apt-get install libegl1 libgl1-mesa-dri) or MUJOCO_GL=osmesa "
            "(Debian: apt-get install libosmesa6); PYOPENGL_PLATFORM must then be unset or the same value.")


def ensure_gl(suite: str = "fetch") -> str | None:
    """Makes sure ``suite`` can render offscreen; returns the MuJoCo backend in use (``None`` for Panda).

    For ``"fetch"``: with ``MUJOCO_GL`` unset it sets the first of ``egl``, ``osmesa`` whose
    library is installed, and ``PYOPENGL_PLATFORM`` to match; then it creates a 16×16 context
    with that backend to prove it works.

    Raises:
        GLBackendError: ``MUJOCO_GL`` is invalid, its library is missing, or no context can be made.
    """
    if suite != "fetch":
        return None  # PyBullet's TinyRenderer runs on the CPU without GL
    gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not gl:
        gl = next((g for g, (lib, _) in GL_BACKENDS.items() if _has_lib(lib)), "")
        if not gl:
            raise GLBackendError("MUJOCO_GL is unset and no offscreen OpenGL library is installed "
                                 "(neither libEGL nor libOSMesa). " + _fix_hint())
        # gymnasium's MuJoCo renderer reads MUJOCO_GL when it creates its context, so this
        # works even after `import mujoco`
        os.environ["MUJOCO_GL"] = gl
    if gl in GL_BACKENDS:
        lib, pkg = GL_BACKENDS[gl]
        if not _has_lib(lib):
            raise GLBackendError(f"MUJOCO_GL={gl} but lib{lib} is not installed (Debian: apt-get install {pkg}). "
                                 + _fix_hint())
        platform = os.environ.setdefault("PYOPENGL_PLATFORM", gl)
        if platform != gl:
            raise GLBackendError(f"MUJOCO_GL={gl} but PYOPENGL_PLATFORM={platform}: unset PYOPENGL_PLATFORM "
                                 f"or set it to {gl}.")
    elif gl != "glfw":
        raise GLBackendError(f"MUJOCO_GL={gl!r} is not an offscreen MuJoCo backend. " + _fix_hint())
    try:
        import importlib

        ctx = importlib.import_module(f"mujoco.{gl}").GLContext(16, 16)
        ctx.make_current()
        ctx.free()
    except Exception as err:  # noqa: BLE001 - any failure here means: no usable backend
        raise GLBackendError(f"MuJoCo cannot create an offscreen context with MUJOCO_GL={gl} "
                             f"({type(err).__name__}: {err}). " + _fix_hint()) from err
    return gl


def make_render_env(task: str, seed: int, **gym_kwargs):
    """A single :func:`~torchrl_sherpa.envs.make_env` env with ``render_mode="rgb_array"``."""
    from torchrl_sherpa.envs import make_env, task_spec

    ensure_gl(task_spec(task).suite)
    return make_env(task, num_envs=1, seed=seed, render_mode="rgb_array", **gym_kwargs)


def _gym(env):
    base = env.base_env
    return base._env


@torch.no_grad()
def render_episode(env, policy, max_steps: int, seed: int | None = None) -> tuple[np.ndarray, bool]:
    """Plays one deterministic episode of ``policy`` in a render env; returns frames ``[T+1, H, W, 3]`` and success."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    if seed is not None:
        env.set_seed(seed)
    frames = []
    success = False
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset()
        frames.append(np.asarray(_gym(env).render()))
        for _ in range(max_steps):
            td = env.step(policy(td))
            frames.append(np.asarray(_gym(env).render()))
            success = bool(td["next", "is_success"].any())
            if bool(td["next", "done"].any()):
                break
            td = step_mdp(td)
    return np.stack(frames), success


def _caption(frames: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    out = []
    for f in frames:
        img = Image.fromarray(f)
        draw = ImageDraw.Draw(img)
        draw.rectangle([0, 0, 8 + 7 * len(text), 16], fill=(0, 0, 0))
        draw.text((4, 3), text, fill=(255, 255, 255))
        out.append(np.asarray(img))
    return np.stack(out)


def _resize(frames: np.ndarray, width: int | None) -> np.ndarray:
    if not width or frames.shape[2] == width:
        return frames
    from PIL import Image

    h = max(2, int(round(frames.shape[1] * width / frames.shape[2])) // 2 * 2)
    return np.stack([np.asarray(Image.fromarray(f).resize((width, h), Image.BILINEAR)) for f in frames])


def _pad(frames: np.ndarray, length: int) -> np.ndarray:
    if len(frames) >= length:
        return frames
    return np.concatenate([frames, np.repeat(frames[-1:], length - len(frames), 0)])


def write_video(frames: Sequence[np.ndarray] | np.ndarray, path: str | os.PathLike, fps: int = 25) -> Path:
    """Writes ``[T, H, W, 3]`` uint8 frames as ``.gif`` (PIL) or ``.mp4`` (imageio-ffmpeg)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = np.asarray(frames, dtype=np.uint8)
    if path.suffix == ".gif":
        from PIL import Image

        imgs = [Image.fromarray(f) for f in frames]
        imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    elif path.suffix == ".mp4":
        try:
            import imageio.v2 as imageio
            import imageio_ffmpeg  # noqa: F401
        except ImportError as err:
            raise RuntimeError("MP4 needs imageio and imageio-ffmpeg: pip install imageio imageio-ffmpeg "
                               "(or `pip install -e .[video]`), or write a .gif.") from err
        with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=2, quality=7) as w:
            for f in frames:
                w.append_data(f)
    else:
        raise ValueError(f"Unknown video format {path.suffix!r}: use .gif or .mp4.")
    return path


def record_run(
    run_dir: str | os.PathLike,
    episodes: int = 4,
    out: str | os.PathLike | None = None,
    fmt: str = "mp4",
    heuristic: str = "side",
    fps: int = 25,
    width: int | None = 320,
    seed: int = 20_000,
) -> list[Path]:
    """Renders ``episodes`` deterministic episodes of a run's actor (and its heuristic) to video.

    Args:
        run_dir: a run directory (``config.yaml``, ``checkpoints/``); a ``method=heuristic`` run
            records the heuristic alone.
        episodes: episodes per video; episode ``i`` starts from reset seed ``seed + i`` for both.
        out: output directory (default ``<run_dir>/videos``).
        fmt: ``"mp4"`` or ``"gif"``.
        heuristic: ``"side"`` (actor | heuristic side by side), ``"separate"`` (two files),
            ``"none"`` (actor only).
        fps: frames per second.
        width: width of each panel in pixels (``None``: the renderer's size).
        seed: reset seed of the first episode (eval envs of training use ``seed + 10_000``).

    Returns:
        The written files.
    """
    from omegaconf import OmegaConf

    from torchrl_sherpa.envs import task_spec
    from torchrl_sherpa.training.run_eval import load_actor
    from torchrl_sherpa.training.trainer import make_task_heuristic, run_label

    if heuristic not in ("side", "separate", "none"):
        raise ValueError(f"heuristic={heuristic!r}: use side, separate or none.")
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise FileNotFoundError(f"{run_dir} is not a run directory (no config.yaml).")
    cfg = OmegaConf.load(run_dir / "config.yaml")
    task, max_steps = cfg.env.task, task_spec(cfg.env.task).max_episode_steps
    out = Path(out) if out else run_dir / "videos"
    env = make_render_env(task, seed)
    try:
        pi_h = make_task_heuristic(cfg)
        actor, frames_trained = (None, 0) if cfg.method == "heuristic" else load_actor(run_dir, env, cfg.device)
        label = run_label(cfg.method, bool(cfg.get("phase_reward", False)), cfg.relay.num_segments)
        players = ([] if actor is None else [("actor", actor)]) + (
            [("heuristic", pi_h)] if heuristic != "none" or actor is None else [])
        clips: dict[str, list[np.ndarray]] = {name: [] for name, _ in players}
        for i in range(int(episodes)):
            for name, policy in players:
                f, ok = render_episode(env, policy, max_steps, seed=seed + i)
                text = f"{name} ep{i} {'success' if ok else 'fail'}"
                clips[name].append(_caption(_resize(f, width), text))
                log.info("%s episode %d: %s (%d frames)", name, i, "success" if ok else "fail", len(f))
    finally:
        env.close()
    stem = f"{label}_seed{cfg.seed}_{frames_trained}frames"
    written = []
    if heuristic == "side" and len(players) == 2:
        eps = []
        for a, h in zip(clips["actor"], clips["heuristic"]):
            n = max(len(a), len(h))
            eps.append(np.concatenate([_pad(a, n), _pad(h, n)], axis=2))
        written.append(write_video(np.concatenate(eps), out / f"{stem}_actor_vs_heuristic.{fmt}", fps))
    else:
        for name, eps in clips.items():
            written.append(write_video(np.concatenate(eps), out / f"{stem}_{name}.{fmt}", fps))
    return written


class VideoHook:
    """Renders one deterministic eval episode every ``every`` evaluations; GIF to disk, W&B when enabled.

    Wiring: ``hook.attach(eval_hook)`` appends it to ``eval_hook.callbacks``, which
    :class:`~torchrl_sherpa.training.EvalHook` calls as ``callback(frames, success)`` after each
    evaluation (the first is the untrained actor at frame 0, which is evaluation 0).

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
        self.eval_hook = None
        self.env = None
        self.written: list[Path] = []

    def due(self, index: int) -> bool:
        return index % self.every == 0

    def attach(self, eval_hook) -> "VideoHook":
        self.eval_hook = eval_hook
        eval_hook.callbacks.append(self)
        return self

    def __call__(self, frames: int, success: float) -> None:
        # the evaluation's index is its place in the eval curve (so it survives a resume)
        index = len(self.eval_hook.curve) - 1 if self.eval_hook is not None else len(self.written) * self.every
        if not self.due(index):
            return
        from torchrl_sherpa.envs import task_spec

        if self.env is None:
            self.env = make_render_env(self.task, self.seed)
            atexit.register(self.close)  # before interpreter teardown, while the GL display lives
        clip, ok = render_episode(self.env, self.actor, task_spec(self.task).max_episode_steps, seed=self.seed)
        clip = _caption(_resize(clip, self.width), f"{frames} frames {'success' if ok else 'fail'}")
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
