"""Rendering: offscreen GL for MuJoCo, episodes to frames, frames to GIF/MP4.

* Fetch tasks render with MuJoCo offscreen: ``MUJOCO_GL=egl`` (libEGL + Mesa's software
  rasteriser, no GPU needed; Debian ``libegl1 libgl1-mesa-dri``) or ``MUJOCO_GL=osmesa``
  (Debian ``libosmesa6``). :func:`ensure_gl` picks one that loads when ``MUJOCO_GL`` is unset,
  and turns a missing or invalid backend into one :class:`GLBackendError` naming the variable
  and the package.
* Panda tasks render with PyBullet's built-in CPU renderer (no GL needed).
* :func:`render_episode` plays one episode through the evaluation path and keeps its frames;
  :func:`write_video` writes GIF/MP4. Recording a trained run
  (:func:`torchrl_sherpa.training.record_run`) and eval videos during training
  (:class:`torchrl_sherpa.training.VideoHook`) are assembled in the training package.
"""

from __future__ import annotations

import ctypes.util
import logging
import os
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["GLBackendError", "caption", "ensure_gl", "make_render_env", "pad", "render_episode", "resize", "write_video"]

#: names that moved to the training package (a run's actor and heuristic are assembled there)
_MOVED = {"record_run": "torchrl_sherpa.training.record_run", "VideoHook": "torchrl_sherpa.training.VideoHook"}


def __getattr__(name: str):
    if name in _MOVED:
        raise ImportError(f"torchrl_sherpa.video.{name} moved: use {_MOVED[name]}.")
    raise AttributeError(f"module 'torchrl_sherpa.video' has no attribute {name!r}")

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


def render_episode(env, policy, max_steps: int, seed: int | None = None) -> tuple[np.ndarray, bool]:
    """Plays one deterministic episode of ``policy`` in a render env (through
    :func:`~torchrl_sherpa.evaluation.evaluate`); returns frames ``[T+1, H, W, 3]`` and success.

    ``seed`` re-seeds the env first, so two policies rendered with one seed start alike.
    """
    from torchrl.envs.utils import ExplorationType

    from torchrl_sherpa.evaluation import evaluate

    if seed is not None:
        env.set_seed(seed)
    frames: list[np.ndarray] = []
    result = evaluate(env, policy, 1, max_steps, ExplorationType.DETERMINISTIC,
                      callback=lambda e, td: frames.append(np.asarray(_gym(e).render())))
    return np.stack(frames), bool(result.outcomes["success"][0])


def caption(frames: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    out = []
    for f in frames:
        img = Image.fromarray(f)
        draw = ImageDraw.Draw(img)
        draw.rectangle([0, 0, 8 + 7 * len(text), 16], fill=(0, 0, 0))
        draw.text((4, 3), text, fill=(255, 255, 255))
        out.append(np.asarray(img))
    return np.stack(out)


def resize(frames: np.ndarray, width: int | None) -> np.ndarray:
    if not width or frames.shape[2] == width:
        return frames
    from PIL import Image

    h = max(2, int(round(frames.shape[1] * width / frames.shape[2])) // 2 * 2)
    return np.stack([np.asarray(Image.fromarray(f).resize((width, h), Image.BILINEAR)) for f in frames])


def pad(frames: np.ndarray, length: int) -> np.ndarray:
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
