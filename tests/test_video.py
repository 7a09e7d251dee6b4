"""Rendering: real frames from MuJoCo (offscreen GL) and PyBullet, clear GL errors, eval videos."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageSequence

from torchrl_sherpa import video
from torchrl_sherpa.training import record_run
from torchrl_sherpa.video import GLBackendError, ensure_gl

ROOT = Path(__file__).resolve().parents[1]


def _gif_frames(path: Path) -> np.ndarray:
    return np.stack([np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(Image.open(path))])


def test_record_actor_and_heuristic_side_by_side(tiny_sweep, tmp_path):
    run = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed0"
    (path,) = record_run(run, episodes=1, out=tmp_path, fmt="gif", width=160)
    assert path.name == "sherpa_seed0_200frames_actor_vs_heuristic.gif"
    frames = _gif_frames(path)
    # reset + 50 steps, two 160 px panels (a GIF merges identical consecutive frames: <= 51)
    assert frames.shape[1:] == (160, 320, 3) and 10 < frames.shape[0] <= 51
    assert frames.std() > 20  # a rendered scene, not a blank buffer
    actor, heur = frames[:, 20:, :160], frames[:, 20:, 160:]
    assert np.abs(heur[-1].astype(int) - heur[0].astype(int)).mean() > 0.5  # the heuristic's arm moved
    assert not np.array_equal(actor[-1], heur[-1])


def test_record_cli_writes_mp4(tiny_sweep, tmp_path):
    run = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed1"
    out = subprocess.run([sys.executable, str(ROOT / "recipes" / "record.py"), f"run={run}", "episodes=1",
                          "heuristic=none", f"out={tmp_path}"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    (mp4,) = tmp_path.glob("*.mp4")
    import imageio.v2 as imageio

    reader = imageio.get_reader(mp4)
    assert reader.count_frames() == 51 and reader.get_data(0).shape == (320, 320, 3)


def test_record_cli_truncated_checkpoint_is_one_line(tiny_sweep, tmp_path):
    run = shutil.copytree(tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed1", tmp_path / "run",
                          ignore=shutil.ignore_patterns("videos"))
    state = sorted((run / "checkpoints").glob("ckpt_*"))[-1] / "state.pt"
    state.write_bytes(state.read_bytes()[: state.stat().st_size // 2])
    out = subprocess.run([sys.executable, str(ROOT / "recipes" / "record.py"), f"run={run}", "episodes=1",
                          "heuristic=none", f"out={tmp_path}"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr[-3000:]
    assert "record: " in out.stderr and "truncated" in out.stderr


@pytest.mark.parametrize("kwargs,says", [
    ({"episodes": 0}, "episodes=0: must be an integer >= 1."),  # was numpy's "need at least one array to concatenate"
    ({"fps": 0}, "fps=0: must be a number > 0."),  # was a video written at 0 frames per second
    ({"width": -5}, "width=-5: must be an integer >= 1 (or null)."),  # was the renderer's, naming no field
    ({"seed": -1}, "seed=-1: must be an integer >= 0."),  # was a traceback from the env's seeding
    ({"fmt": "avi"}, "format='avi': use mp4 or gif."),  # was refused only after every episode was rendered
])
def test_record_refuses_bad_values_before_rendering(tiny_sweep, tmp_path, kwargs, says):
    run = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed1"
    with pytest.raises(ValueError) as err:
        record_run(run, out=tmp_path, **{"episodes": 1, **kwargs})
    assert str(err.value) == says and not list(tmp_path.iterdir())


def test_pybullet_renders_panda_without_gl(tmp_path):
    from hydra import compose, initialize_config_dir

    from torchrl_sherpa.training import train

    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base="1.3"):
        cfg = compose("sherpa_sac", overrides=["env.task=PandaReach-v3", "method=heuristic", "eval.episodes=1",
                                               "eval.num_envs=1", "progress_bar=false"])
    train(cfg, tmp_path / "run")
    (path,) = record_run(tmp_path / "run", episodes=1, out=tmp_path, fmt="gif", width=120)
    frames = _gif_frames(path)
    # panda-gym ends PandaReach on success: a few steps
    assert path.name.endswith("_heuristic.gif") and frames.shape[0] >= 2 and frames.std() > 10


def test_invalid_mujoco_gl_is_a_message_not_a_crash(tmp_path):
    env = dict(os.environ, MUJOCO_GL="bogus")
    out = subprocess.run([sys.executable, str(ROOT / "recipes" / "record.py"), f"run={tmp_path}"],
                         capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 3
    assert "MUJOCO_GL='bogus'" in out.stderr and "libegl1" in out.stderr and "Traceback" not in out.stderr


def test_missing_gl_library_names_the_package(monkeypatch):
    monkeypatch.setattr(video, "_has_lib", lambda name: False)
    monkeypatch.setenv("MUJOCO_GL", "egl")
    with pytest.raises(GLBackendError, match=r"libEGL is not installed \(Debian: apt-get install libegl1"):
        ensure_gl("fetch")
    monkeypatch.delenv("MUJOCO_GL")
    with pytest.raises(GLBackendError, match="MUJOCO_GL is unset and no offscreen OpenGL library"):
        ensure_gl("fetch")
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setenv("PYOPENGL_PLATFORM", "egl")
    monkeypatch.setattr(video, "_has_lib", lambda name: True)
    with pytest.raises(GLBackendError, match="PYOPENGL_PLATFORM=egl"):
        ensure_gl("fetch")
    assert ensure_gl("panda") is None  # PyBullet renders on the CPU


def test_eval_videos_every_n_evaluations_go_to_disk_and_wandb(tmp_path):
    from test_training import TINY, cfg_with

    from torchrl_sherpa.training import train

    cfg = cfg_with(*TINY, "eval.video_every=2", "logger.backend=wandb")
    summary = train(cfg, tmp_path)
    assert summary["eval_curve"]["frames"] == [0, 100, 200]
    names = sorted(p.name for p in (tmp_path / "videos").glob("eval_*.gif"))
    assert names == ["eval_000000000.gif", "eval_000000200.gif"]  # evaluations 0 and 2
    assert 10 < _gif_frames(tmp_path / "videos" / names[1]).shape[0] <= 51
    media = list((tmp_path / "wandb").rglob("media/videos/**/*.gif"))
    assert len(media) == 2
