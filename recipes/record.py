"""Videos of a trained run: ``python recipes/record.py run=runs/<task>/<label>/<variant>/seed<seed> episodes=4``.

Loads the run's latest checkpoint and renders deterministic episodes of the actor and, side by
side from the same reset seeds (``heuristic=side``, default), separately (``heuristic=separate``)
or not at all (``heuristic=none``), of the run's heuristic, to ``<run>/videos/*.mp4``
(``format=gif`` for GIF). Fetch tasks need a MuJoCo offscreen backend (``MUJOCO_GL=egl`` or
``osmesa``; picked automatically when unset); without one this prints which variable or Debian
package to set and exits with status 3.
"""

from __future__ import annotations

import os
import sys

import hydra
from omegaconf import DictConfig

try:
    from torchrl_sherpa.checkpoint import CheckpointError
    from torchrl_sherpa.training import record_run
    from torchrl_sherpa.video import GLBackendError
except RuntimeError as err:  # `import mujoco` itself refuses an invalid MUJOCO_GL
    if "MUJOCO_GL" not in str(err):
        raise
    print(f"record: MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} is not a MuJoCo backend ({err}). Set "
          "MUJOCO_GL=egl (Debian: apt-get install libegl1 libgl1-mesa-dri) or MUJOCO_GL=osmesa "
          "(Debian: apt-get install libosmesa6).", file=sys.stderr)
    sys.exit(3)


@hydra.main(config_path="config", config_name="record", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        paths = record_run(cfg.run, episodes=cfg.episodes, out=cfg.out, fmt=cfg.format,
                           heuristic=cfg.heuristic, fps=cfg.fps, width=cfg.width, seed=cfg.seed)
    except GLBackendError as err:
        print(f"record: {err}", file=sys.stderr)
        sys.exit(3)
    except (FileNotFoundError, ValueError, CheckpointError) as err:  # bad input: one line, exit 2
        print(f"record: {err}", file=sys.stderr)
        sys.exit(2)
    for p in paths:
        print(f"video: {p}")


if __name__ == "__main__":
    main()
