"""Transforms that change how a built-in task's episodes end."""

from __future__ import annotations

from tensordict import TensorDictBase
from torchrl.envs import Transform

__all__ = ["ContinueOnSuccess"]


class ContinueOnSuccess(Transform):
    """Lets an episode go on after the task is solved, to its step limit.

    panda-gym (and PandaStack) end an episode on the first successful step
    (``terminated = is_success``); gymnasium-robotics' Fetch tasks never do. Where a step both
    terminates and succeeds, this transform clears ``terminated`` and recomputes ``done`` from
    what is left (``truncated``, or a termination that is not a success), so the episode runs
    until :class:`~torchrl.envs.StepCounter` truncates it. A learner trained so sees the sparse
    reward keep paying ``0`` only while the object *stays* at the goal, as on Fetch, instead of
    being paid for merely passing through it. Put it before :class:`~torchrl.envs.StepCounter`
    (``make_env(..., continue_on_success=True)`` does); evaluate on envs without it, so success
    rates stay those of the task itself.

    Args:
        success_key: the bool success entry of ``"next"`` (``make_env``'s ``"is_success"``).

    Examples:
        >>> from torchrl_sherpa.envs import make_env
        >>> from torchrl_sherpa.heuristics import make_heuristic
        >>> env = make_env("PandaReach-v3", seed=0, continue_on_success=True)
        >>> ro = env.rollout(50, make_heuristic("PandaReach-v3"))
        >>> bool(ro["next", "is_success"].any()), ro.shape[0]   # solved, and it went on to step 50
        (True, 50)
    """

    def __init__(self, success_key: str = "is_success") -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.success_key = success_key

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        success = next_tensordict.get(self.success_key, None)
        if success is None:
            raise KeyError(
                f"ContinueOnSuccess needs the success entry {self.success_key!r} in every step; "
                f"the step gave {sorted(map(str, next_tensordict.keys()))}."
            )
        terminated = next_tensordict.get("terminated", None)
        if terminated is None:
            return next_tensordict
        terminated = terminated & ~success.reshape(terminated.shape).bool()
        next_tensordict.set("terminated", terminated)
        truncated = next_tensordict.get("truncated", None)
        done = terminated if truncated is None else terminated | truncated
        next_tensordict.set("done", done)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(f"{type(self).__name__} only works inside an env (TransformedEnv).")
