"""Collectors that hand the run's seed to the policy's RNG, for Ray and other remote workers.

TorchRL's multi-process collectors (``MultiSyncCollector``, ``MultiAsyncCollector``,
``AsyncCollector``) seed each worker's global torch RNG on ``set_seed``, and a relay in a worker
draws from that RNG (see :mod:`torchrl_sherpa.mixing`). A remote collector built by
:class:`~torchrl.collectors.distributed.RayCollector` is a plain
:class:`~torchrl.collectors.Collector` whose ``set_seed`` seeds its envs only: its relay draws
from the RNG its Ray worker seeded at random (measured with ray 2.61, torchrl 0.15), so the
workers' segments are independent but no two runs of one seed agree. :class:`SeedingCollector`
is that collector with the missing step; pass it as
``RayCollector(..., collector_class=SeedingCollector)``.
"""

from __future__ import annotations

import numpy as np
import torch
from torchrl.collectors import Collector

__all__ = ["SeedingCollector"]


class SeedingCollector(Collector):
    """A :class:`~torchrl.collectors.Collector` whose ``set_seed`` also seeds the process's torch
    and NumPy RNGs (what a TorchRL worker process does), and the policy's own generator if it
    has one (``policy.seed``, as :class:`~torchrl_sherpa.relay.RelayPolicy` has).

    ``RayCollector.set_seed(seed)`` calls it on each remote collector in turn with the seed the
    previous one returned, so the workers' draws are independent and reproducible from ``seed``.

    Examples:
        >>> from torchrl.envs.utils import RandomPolicy
        >>> from torchrl_sherpa.envs import make_env
        >>> env = make_env("FetchReach-v4")
        >>> collector = SeedingCollector(env, RandomPolicy(env.action_spec), frames_per_batch=4, total_frames=4)
        >>> _ = collector.set_seed(3)
        >>> next(iter(collector)).shape
        torch.Size([4])
    """

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        torch.manual_seed(int(seed))
        np.random.seed(int(seed) % 2**32)
        seeder = getattr(self.policy, "seed", None)
        if callable(seeder) and getattr(self.policy, "generator", None) is not None:
            seeder(int(seed))
        return super().set_seed(seed, static_seed=static_seed)
