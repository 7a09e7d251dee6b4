"""The run's collector: in this process, or in a worker process that overlaps collection with updates.

``collector.asynchronous=false`` (the default) steps the envs and the relay in the learner's
process with TorchRL's :class:`~torchrl.collectors.Collector`: collection and updates take
turns. ``collector.asynchronous=true`` hands the envs and a copy of the collection policy to one
worker process (TorchRL's :class:`~torchrl.collectors.AsyncCollector`), which collects the next
batch while the learner runs its updates on the last one. The worker's policy reads the
learner's weights (and the frozen input normaliser) at the start and after every batch, so the
actor it runs is at most one batch behind; the relay's routing of each transition to D_H or D_RL
is unchanged, since every transition still carries its ``relay_source``.
"""

from __future__ import annotations

from typing import Callable

import torch
from torchrl.collectors import AsyncCollector, Collector
from torchrl.envs import EnvBase
from torchrl.weight_update import SharedMemWeightSyncScheme

from torchrl_sherpa.envs import make_env
from torchrl_sherpa.rewards import PhaseReward

__all__ = ["TrainEnvFactory", "make_collector"]


class TrainEnvFactory:
    """A picklable recipe for the training env, built afresh wherever it is called (a worker).

    Its transforms are made on each call (a TorchRL transform has one parent env), so the phase
    reward's heuristic travels as the heuristic, not as a transform already owned by an env.

    Examples:
        >>> factory = TrainEnvFactory("FetchReach-v4", seed=3)
        >>> env = factory()
        >>> env.batch_size
        torch.Size([])
    """

    def __init__(self, task: str, phase_heuristic=None, **make_env_kwargs) -> None:
        # not ``kwargs``: TorchRL's CloudpickleWrapper copies this object's attributes onto itself
        self.task, self.phase_heuristic, self.make_env_kwargs = task, phase_heuristic, dict(make_env_kwargs)

    def __call__(self) -> EnvBase:
        transforms = [PhaseReward(self.phase_heuristic)] if self.phase_heuristic is not None else []
        return make_env(self.task, transforms=transforms, **self.make_env_kwargs)


def make_collector(
    env: EnvBase,
    policy,
    frames_per_batch: int,
    total_frames: int,
    device: str | torch.device = "cpu",
    init_random_frames: int = 0,
    create_env_fn: Callable[[], EnvBase] | None = None,
    seed: int | None = None,
) -> Collector | AsyncCollector:
    """The run's collector over ``env`` (this process) or over ``create_env_fn()`` (a worker).

    With ``create_env_fn``, ``env`` is only read for its batch size (the worker builds its own
    env, which must have the same one) and the result is an
    :class:`~torchrl.collectors.AsyncCollector` that refreshes its policy's weights at the
    start of the iteration and after every batch, seeded with ``seed`` (its env and the RNG
    from which the worker's relay draws). The policy's primer is attached by the collector
    (``auto_register_policy_transforms=True``) unless the env already carries it.

    Examples:
        >>> from torchrl.envs.utils import RandomPolicy
        >>> env = make_env("FetchReach-v4")
        >>> collector = make_collector(env, RandomPolicy(env.action_spec), 10, 20)
        >>> [b.shape for b in collector]
        [torch.Size([10]), torch.Size([10])]
    """
    num_envs = env.batch_size.numel() if env.batch_size else 1
    if frames_per_batch % num_envs:
        raise ValueError(
            f"collector.frames_per_batch={frames_per_batch} is not divisible by env.num_envs={num_envs}: "
            f"use a multiple of {num_envs}."
        )
    common = dict(frames_per_batch=frames_per_batch, total_frames=total_frames, device=device,
                  storing_device="cpu", init_random_frames=init_random_frames,
                  auto_register_policy_transforms=True, trust_policy=True)
    if create_env_fn is None:
        collector = Collector(env, policy, **common)
        # TorchRL runs a copy of a policy with a tensor off the collector's device: a copy whose
        # generator, schedule and counters the trainer would neither step, check nor save
        if isinstance(policy, torch.nn.Module) and collector.policy is not policy:
            off = sorted({str(t.device) for t in [*policy.parameters(), *policy.buffers()]} - {str(torch.device(device))})
            raise RuntimeError(
                f"The collector would run a copy of the policy {type(policy).__name__}: some of its tensors are on "
                f"{', '.join(off) or 'another device'}, not on device={str(device)!r}. Move the policy (its actor "
                "and heuristic) to that device first."
            )
        return collector
    # atomic: the worker keeps its own copy of the weights and takes the learner's only at
    # update_policy_weights_() (every batch), never a mix of two versions within a step
    collector = AsyncCollector(create_env_fn, policy, update_at_each_batch=True,
                               weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)}, **common)
    if seed is not None:
        collector.set_seed(int(seed))
    return collector
