"""Heuristic demonstrations on disk: collect, save, load, and the replay the IL methods sample.

The imitation-learning baselines of the paper's Table I learn from "500 successful trajectories
per task collected via heuristics" (§IV-B-3). :func:`collect_demos` plays a heuristic on the
task (the one evaluation path, :mod:`torchrl_sherpa.evaluation`), keeps the episodes that
succeed until it has the number asked for, and :func:`save_demos` writes them as a TorchRL
replay buffer (memmap storage, TED layout: ``observation``, ``achieved_goal``,
``desired_goal``, ``observation_goal``, ``action``, ``("next", ...)`` with ``reward``,
``done``/``terminated``/``truncated``, plus ``episode`` and ``relay_source``) beside a JSON
manifest (task, heuristic, seed, the success rate met on the way, counts, observation layout,
package versions). :func:`load_demos` is the one call that reads them back and refuses a file
from another task or observation layout.

:func:`export_minari` and :func:`import_minari` move them to and from Minari, the Farama
dataset format (the ``minari`` extra), so demonstrations from elsewhere train here too.

The failed heuristic episodes (and, if asked, episodes of uniformly random actions) are kept
in a second buffer, ``suboptimal``: DemoDICE's union dataset is the demonstrations plus these.

:class:`DemoReplay` is the IL methods' replay: it samples half of each batch from the
demonstrations (rows tagged ``relay_source == HEURISTIC``, the expert rows every IL loss
reads) and half from the online buffer (online methods) or the suboptimal data (DemoDICE), or
the whole batch from the demonstrations (BC).

Examples:
    >>> import tempfile
    >>> from torchrl_sherpa.envs import make_env
    >>> from torchrl_sherpa.heuristics import make_heuristic
    >>> env = make_env("FetchReach-v4", num_envs=2, seed=0)
    >>> demos = collect_demos(env, make_heuristic("FetchReach-v4"), "FetchReach-v4", episodes=4, seed=0)
    >>> demos.episodes, demos.data.shape[0], demos.manifest["success_rate"]
    (4, 200, 1.0)
    >>> path = save_demos(demos, tempfile.mkdtemp())
    >>> rb = load_demos(path, task="FetchReach-v4")
    >>> len(rb), rb.sample(8)["relay_source"].unique().tolist()
    (200, [1])
"""

from torchrl_sherpa.demos.data import (
    DEMO_FORMAT, DemoError, Demos, check_demo_dir_free, collect_demos, demo_buffer, first_episode_mask, load_demos,
    load_manifest, observation_layout, save_demos,
)
from torchrl_sherpa.demos.minari import export_minari, import_minari
from torchrl_sherpa.demos.replay import DemoReplay

__all__ = [
    "DEMO_FORMAT", "DemoError", "DemoReplay", "Demos", "check_demo_dir_free", "collect_demos", "demo_buffer", "export_minari", "import_minari",
    "first_episode_mask", "load_demos", "load_manifest", "observation_layout", "save_demos",
]
