"""Rule-based strategies for the built-in tasks, as batched tensor code.

Observation layouts (from the packages' sources):

* Fetch (gymnasium-robotics): ``grip_pos[0:3]``, then for object tasks ``object_pos[3:6]``,
  ``object_rel_pos[6:9]``, ``gripper_state[9:11]``, ... Reach has ``grip_pos[0:3]`` only.
  Actions are ``(dx, dy, dz, gripper)`` with 1 unit = 5 cm of mocap motion.
* Panda (panda-gym): ``ee_pos[0:3]``, ``ee_vel[3:6]``, then (push) ``object_pos[6:9]``.
  Actions are ``(dx, dy, dz)`` (push, reach) with 1 unit = 5 cm.

Each strategy's constructor takes the knobs that its *inferior* variant degrades (paper §IV-C-3):
a move speed, or rule-satisfaction thresholds.
"""

from __future__ import annotations

import torch

from torchrl_sherpa.heuristics.base import Heuristic, exclusive, move_towards

__all__ = ["ReachHeuristic", "PushHeuristic"]


class ReachHeuristic(Heuristic):
    """Move the end effector straight to the goal.

    Condition set: ``C_1`` gripper within ``reach_tol`` of the goal.

    Args:
        action_dim: 4 for Fetch (gripper command 0), 3 for Panda.
        max_speed: cap on each action component (the inferior variant moves slower).
        gain: proportional gain, in action units per metre.
        reach_tol: distance that counts as reached (the env's 5 cm).

    Examples:
        >>> h = ReachHeuristic(action_dim=4)
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"observation": torch.zeros(2, 10), "desired_goal": torch.full((2, 3), 0.01)}, [2])
        >>> h(td)["heuristic_phase"].flatten().tolist()
        [0, 0]
    """

    condition_names = ("gripper_at_goal",)

    def __init__(
        self,
        action_dim: int = 4,
        max_speed: float = 1.0,
        gain: float = 20.0,
        reach_tol: float = 0.05,
        ee_slice: tuple[int, int] = (0, 3),
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.action_dim = action_dim
        self.max_speed = max_speed
        self.gain = gain
        self.reach_tol = reach_tol
        self.ee_slice = ee_slice

    def _ee(self, obs: torch.Tensor) -> torch.Tensor:
        return obs[..., self.ee_slice[0] : self.ee_slice[1]]

    def conditions(self, observation, goal):
        d = (self._ee(observation) - goal[..., :3]).norm(dim=-1)
        return exclusive([d < self.reach_tol])

    def act(self, observation, goal, conditions):
        move = move_towards(self._ee(observation), goal[..., :3], self.gain, self.max_speed)
        if self.action_dim == 3:
            return move
        return torch.cat([move, torch.zeros_like(move[..., :1])], dim=-1)


class PushHeuristic(Heuristic):
    """Push a block to a goal on the table with a closed gripper.

    Rules, in order: rise above the block; move above a point ``offset`` behind the block on the
    goal-block line; descend to block height; push along the line (the behind-point is
    recomputed from the block's current position every step, which corrects lateral drift);
    hold still once the block is at the goal.

    Condition set (mutually exclusive, latest stage wins):
    ``C_1`` gripper above the pre-push point, ``C_2`` gripper aligned behind the block at block
    height (pushing), ``C_3`` block within ``goal_tol`` of the goal.

    Args:
        action_dim: 4 (Fetch, gripper command -1) or 3 (Panda).
        ee_slice, obj_slice: where end effector and block positions sit in the observation.
        offset: distance behind the block centre where pushing starts (metres).
        align_tol: rule-satisfaction threshold for "above the pre-push point" and "aligned".
        height_tol: threshold on the gripper height above the block for "at block height".
        hover: height above the block for the approach.
        gain, max_speed: the proportional controller.
        goal_tol: distance that counts as "at goal" (the env's 5 cm).
        settle_tol: the heuristic keeps pushing until the block is this close.

    Examples:
        >>> h = PushHeuristic()
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"observation": torch.zeros(3, 25), "desired_goal": torch.zeros(3, 3)}, [3])
        >>> h(td)["heuristic_phase"].flatten().tolist()  # block already at goal
        [2, 2, 2]
    """

    condition_names = ("above_prepush_point", "aligned_behind_block", "block_at_goal")

    def __init__(
        self,
        action_dim: int = 4,
        ee_slice: tuple[int, int] = (0, 3),
        obj_slice: tuple[int, int] = (3, 6),
        offset: float = 0.05,
        align_tol: float = 0.012,
        height_tol: float = 0.012,
        hover: float = 0.05,
        gain: float = 20.0,
        max_speed: float = 1.0,
        push_speed: float = 0.6,
        goal_tol: float = 0.05,
        settle_tol: float = 0.015,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.action_dim = action_dim
        self.ee_slice = ee_slice
        self.obj_slice = obj_slice
        self.offset = offset
        self.align_tol = align_tol
        self.height_tol = height_tol
        self.hover = hover
        self.gain = gain
        self.max_speed = max_speed
        self.push_speed = push_speed
        self.goal_tol = goal_tol
        self.settle_tol = settle_tol

    def _geometry(self, observation, goal):
        ee = observation[..., self.ee_slice[0] : self.ee_slice[1]]
        obj = observation[..., self.obj_slice[0] : self.obj_slice[1]]
        to_goal = goal[..., :2] - obj[..., :2]
        dist = to_goal.norm(dim=-1, keepdim=True)
        u = to_goal / dist.clamp_min(1e-6)
        behind = obj[..., :2] - u * self.offset
        rel = ee[..., :2] - obj[..., :2]
        along = (rel * u).sum(-1, keepdim=True)
        lateral = (rel - along * u).norm(dim=-1, keepdim=True)
        height = ee[..., 2:3] - obj[..., 2:3]
        return ee, obj, u, dist, behind, along, lateral, height

    def conditions(self, observation, goal):
        ee, obj, u, dist, behind, along, lateral, height = self._geometry(observation, goal)
        above_pre = ((ee[..., :2] - behind).norm(dim=-1, keepdim=True) < self.align_tol) & (
            height > self.height_tol
        )
        aligned = (along < -0.5 * self.offset) & (lateral < 2 * self.align_tol) & (
            height.abs() < self.height_tol
        )
        at_goal = (obj - goal[..., :3]).norm(dim=-1, keepdim=True) < self.goal_tol
        return exclusive([above_pre.squeeze(-1), aligned.squeeze(-1), at_goal.squeeze(-1)])

    def act(self, observation, goal, conditions):
        ee, obj, u, dist, behind, along, lateral, height = self._geometry(observation, goal)
        c_above, c_aligned, c_goal = conditions.unbind(-1)
        hover_z = obj[..., 2:3] + self.hover
        low_z = obj[..., 2:3]
        # no milestone yet: rise first if low, else go above the pre-push point
        rise = height < 0.5 * self.hover
        xy_none = torch.where(rise, ee[..., :2], behind)
        target_none = torch.cat([xy_none, hover_z], -1)
        target_above = torch.cat([behind, low_z], -1)
        step = dist.clamp(max=self.offset)
        target_push = torch.cat([behind + u * step, low_z], -1)
        pushing = c_aligned | (c_goal & (dist.squeeze(-1) > self.settle_tol) & (lateral.squeeze(-1) < 2 * self.align_tol))
        target = torch.where(c_above.unsqueeze(-1), target_above, target_none)
        target = torch.where(pushing.unsqueeze(-1), target_push, target)
        hold = c_goal & ~pushing
        target = torch.where(hold.unsqueeze(-1), ee, target)
        speed = torch.where(pushing.unsqueeze(-1), self.push_speed, self.max_speed)
        move = (self.gain * (target - ee)).clamp(-1.0, 1.0) * speed
        if self.action_dim == 3:
            return move
        return torch.cat([move, -torch.ones_like(move[..., :1])], dim=-1)
