import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ.get("PYTEST_XDIST_WORKER"):
    # one pytest-xdist worker per core (README's test command: -n 2): one intra-op thread each,
    # inherited by the recipes the tests start as subprocesses
    os.environ["OMP_NUM_THREADS"] = "1"
    import torch

    torch.set_num_threads(1)
sys.path.insert(0, str(Path(__file__).parent))
from sweeps import tiny_sweep  # noqa: E402,F401  (session fixture: a tiny real sweep)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under ``-n 2 --dist loadgroup`` the tests of the session's tiny sweep share one worker.

    A session fixture is made once per xdist worker: grouped, the sweep runs once, not twice.
    Tests marked ``long`` (learning runs of many minutes each) are deselected, and counted as
    such in pytest's summary, unless a marker expression is given: ``pytest -m long``.
    """
    if not config.getoption("markexpr", ""):
        long = [i for i in items if i.get_closest_marker("long")]
        if long:
            config.hook.pytest_deselected(items=long)
            items[:] = [i for i in items if not i.get_closest_marker("long")]
    for item in items:
        if "tiny_sweep" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("tiny_sweep"))
