"""Grids of runs as one Hydra multirun: ``python recipes/sweep.py tasks=[...] methods=[...] seeds=[0,1,2]``.

* ``tasks=[FetchPush-v4,PandaPush-v3]``, ``seeds=[0,1,2]`` (default ``[0]``),
  ``variants=[superior,inferior]`` (default: the config's ``superior``);
* ``methods=[sherpa,sherpa+pr,sherpa-seg5,herpa,heuristic]``: method labels, as run directories
  and reports name them (``+pr`` phase rewards, ``-seg<n>`` a SHERPA relay with n segments);
* every other argument goes to each run (``collector.total_frames=20000``) or to Hydra
  (``hydra/launcher=joblib hydra.launcher.n_jobs=4``, ``hydra/launcher=submitit_slurm ...``,
  ``hydra/launcher=ray hydra.launcher.ray.init.address=HOST:PORT``, ``hydra.sweep.dir=...``).

Runs land in ``runs/<task>/<label>/<variant>/seed<seed>``. Finished runs (``summary.json``) return
at once and interrupted ones resume from their last checkpoint (``resume=auto``), so re-running a
killed sweep continues where it stopped. ``--dry-run`` prints the Hydra command and exits.
``preset=table_i|table_ii|fig3|fig4|fig5`` starts from the grid of the paper's table or figure
(``recipes/sweeps/*.yaml``); arguments given beside it replace its grid keys or add overrides.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path

from torchrl_sherpa.sweep import SweepError, sweep_command

RECIPE = Path(__file__).resolve().parent / "sherpa_sac.py"
PRESETS = Path(__file__).resolve().parent / "sweeps"


def main(argv: list[str]) -> int:
    dry = "--dry-run" in argv
    argv = [a for a in argv if a != "--dry-run"]
    try:
        cmd = sweep_command(argv, RECIPE, write=not dry, presets_dir=PRESETS)
    except SweepError as err:
        print(f"sweep: {err}", file=sys.stderr)
        return 2
    print("sweep:", shlex.join(cmd), flush=True)
    if dry:
        return 0
    return subprocess.call(cmd)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
