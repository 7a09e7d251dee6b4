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

from torchrl_sherpa.heuristics.base import Heuristic, RuleHeuristic, exclusive, move_towards

__all__ = ["ReachHeuristic", "PushHeuristic", "PickAndPlaceHeuristic", "SlideHeuristic", "StackHeuristic"]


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


def _pick_place_rules(
    ee: torch.Tensor,
    width: torch.Tensor,
    obj: torch.Tensor,
    target: torch.Tensor,
    *,
    block: float,
    hover: float,
    align_tol: float,
    grasp_tol: float,
    gain: float,
    max_speed: float,
    release_tol: float | None = None,
):
    """One pick-and-place: returns (move [*B,3], gripper [*B,1], raw conditions dict).

    Rules: hover above the block with the gripper open; descend when aligned; close when the
    block is between the fingers; carry it to ``target`` once grasped. With ``release_tol``, open
    and rise once the block is that close to ``target`` (placing it, for stacking).
    """
    rel = obj - ee
    xy = rel[..., :2].norm(dim=-1, keepdim=True)
    near = rel.norm(dim=-1, keepdim=True) < grasp_tol
    closed_on_block = (width < block + 0.008) & (width > block - 0.02)
    grasped = (rel.norm(dim=-1, keepdim=True) < grasp_tol + 0.01) & closed_on_block
    aligned = (xy < align_tol) & (ee[..., 2:3] > obj[..., 2:3] - 0.005)
    placed = (obj - target).norm(dim=-1, keepdim=True) < (release_tol if release_tol is not None else 0.0)
    hover_pt = torch.cat([obj[..., :2], torch.maximum(ee[..., 2:3], obj[..., 2:3] + hover)], -1)
    # far in xy: keep height (or rise) while moving over the block
    far_target = torch.where(xy > 2 * align_tol, hover_pt, torch.cat([obj[..., :2], obj[..., 2:3] + hover], -1))
    tgt = torch.where(aligned, obj, far_target)
    tgt = torch.where(near | grasped, obj, tgt)
    tgt = torch.where(grasped, target, tgt)
    grip = torch.where(near | grasped, -torch.ones_like(xy), torch.ones_like(xy))
    if release_tol is not None:
        rise = torch.cat([ee[..., :2], ee[..., 2:3] + 0.05], -1)
        tgt = torch.where(placed, rise, tgt)
        grip = torch.where(placed, torch.ones_like(grip), grip)
    move = (gain * (tgt - ee)).clamp(-max_speed, max_speed)
    conds = {"above": aligned & ~near & ~grasped, "grasped": grasped, "placed": placed}
    return move, grip, conds


class PickAndPlaceHeuristic(RuleHeuristic):
    """Grasp a block and carry it to a goal (possibly in the air).

    Condition set (latest stage wins): ``C_1`` gripper above the block, ``C_2`` block grasped,
    ``C_3`` block within ``goal_tol`` of the goal.

    Args:
        ee_slice, obj_slice: positions in the observation.
        width_fn: ``obs -> [*B, 1]`` finger opening (Fetch: sum of the two finger joints; Panda:
            its ``fingers_width`` entry).
        block: block edge (Fetch 0.05, Panda 0.04).
        max_speed: the inferior variant moves slower.

    Examples:
        >>> h = PickAndPlaceHeuristic()
        >>> h.condition_names
        ('above_block', 'block_grasped', 'block_at_goal')
    """

    condition_names = ("above_block", "block_grasped", "block_at_goal")
    action_dim = 4

    def __init__(
        self,
        ee_slice=(0, 3),
        obj_slice=(3, 6),
        width_slice=(9, 11),
        block: float = 0.05,
        hover: float = 0.04,
        align_tol: float = 0.01,
        grasp_tol: float = 0.012,
        gain: float = 20.0,
        max_speed: float = 1.0,
        goal_tol: float = 0.05,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.ee_slice, self.obj_slice, self.width_slice = ee_slice, obj_slice, width_slice
        self.block, self.hover, self.align_tol, self.grasp_tol = block, hover, align_tol, grasp_tol
        self.gain, self.max_speed, self.goal_tol = gain, max_speed, goal_tol

    def _parts(self, observation):
        ee = observation[..., self.ee_slice[0] : self.ee_slice[1]]
        obj = observation[..., self.obj_slice[0] : self.obj_slice[1]]
        width = observation[..., self.width_slice[0] : self.width_slice[1]].sum(-1, keepdim=True)
        return ee, obj, width

    def _rules(self, observation, goal):
        ee, obj, width = self._parts(observation)
        return _pick_place_rules(
            ee, width, obj, goal[..., :3], block=self.block, hover=self.hover, align_tol=self.align_tol,
            grasp_tol=self.grasp_tol, gain=self.gain, max_speed=self.max_speed,
        )

    def _conditions_of(self, rules, observation, goal):
        ee, obj, _ = self._parts(observation)
        c = rules[2]
        at_goal = (obj - goal[..., :3]).norm(dim=-1) < self.goal_tol
        return exclusive([c["above"].squeeze(-1), c["grasped"].squeeze(-1), at_goal])


class StackHeuristic(RuleHeuristic):
    """Stack two blocks: place block 1 on its goal, release and rise, then block 2 on top.

    Condition set: ``C_1`` block 1 grasped, ``C_2`` block 1 placed (and released), ``C_3`` block 2
    grasped, ``C_4`` both blocks at their goals.

    Args:
        obj1_slice, obj2_slice: block positions in the observation (panda-gym: 7:10 and 19:22).
        place_tol: how close block 1 must be to its goal before the gripper lets go.

    Examples:
        >>> StackHeuristic().num_conditions
        4
    """

    condition_names = ("block1_grasped", "block1_placed", "block2_grasped", "stacked")
    action_dim = 4

    def __init__(
        self,
        ee_slice=(0, 3),
        width_slice=(6, 7),
        obj1_slice=(7, 10),
        obj2_slice=(19, 22),
        block: float = 0.04,
        hover: float = 0.05,
        align_tol: float = 0.008,
        grasp_tol: float = 0.012,
        gain: float = 20.0,
        max_speed: float = 1.0,
        place_tol: float = 0.015,
        goal_tol: float = 0.04,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.ee_slice, self.width_slice = ee_slice, width_slice
        self.obj1_slice, self.obj2_slice = obj1_slice, obj2_slice
        self.kw = dict(block=block, hover=hover, align_tol=align_tol, grasp_tol=grasp_tol, gain=gain, max_speed=max_speed)
        self.max_speed = max_speed
        self.place_tol, self.goal_tol = place_tol, goal_tol

    def _parts(self, observation, goal):
        ee = observation[..., self.ee_slice[0] : self.ee_slice[1]]
        width = observation[..., self.width_slice[0] : self.width_slice[1]].sum(-1, keepdim=True)
        o1 = observation[..., self.obj1_slice[0] : self.obj1_slice[1]]
        o2 = observation[..., self.obj2_slice[0] : self.obj2_slice[1]]
        return ee, width, o1, o2, goal[..., :3], goal[..., 3:6]

    def _rules(self, observation, goal):
        ee, width, o1, o2, g1, g2 = self._parts(observation, goal)
        m1, gr1, c1 = _pick_place_rules(ee, width, o1, g1, release_tol=self.place_tol, **self.kw)
        # block 2 is carried to a point just above its goal and let go there
        m2, gr2, c2 = _pick_place_rules(ee, width, o2, g2 + g2.new_tensor([0.0, 0.0, 0.005]), release_tol=self.place_tol, **self.kw)
        on_goal1 = (o1 - g1).norm(dim=-1, keepdim=True) < self.place_tol + 0.01
        released = on_goal1 & ((o1 - ee).norm(dim=-1, keepdim=True) > 0.03)
        stage2 = released | c2["grasped"]
        move = torch.where(stage2, m2, m1)
        grip = torch.where(stage2, gr2, gr1)
        return move, grip, c1, c2, released, (o1, o2, g1, g2)

    def _conditions_of(self, rules, observation, goal):
        _, _, c1, c2, released, (o1, o2, g1, g2) = rules
        stacked = ((o1 - g1).norm(dim=-1) < self.goal_tol) & ((o2 - g2).norm(dim=-1) < self.goal_tol)
        return exclusive([c1["grasped"].squeeze(-1), released.squeeze(-1), c2["grasped"].squeeze(-1) & released.squeeze(-1), stacked])


class SlideHeuristic(PushHeuristic):
    """Strike a puck so it slides to a goal beyond reach (FetchSlide).

    Align behind the puck on the puck-goal line (as :class:`PushHeuristic`), then drive through
    it at a speed that grows with the distance to cover, and stop once the puck slides away.
    ``angle_correction`` keeps re-aiming the strike through the puck centre toward the goal
    while approaching; without it (the inferior variant) the strike direction is the one seen
    at the start of the approach's last rule and is never corrected laterally.

    Condition set: as :class:`PushHeuristic` (``above_prepush_point``, ``aligned_behind_block``,
    ``block_at_goal``).

    Examples:
        >>> SlideHeuristic().condition_names[1]
        'aligned_behind_block'
    """

    def __init__(self, strike_gain: float = 6.0, angle_correction: bool = True, **kwargs) -> None:
        kwargs.setdefault("offset", 0.06)
        kwargs.setdefault("align_tol", 0.008)
        super().__init__(action_dim=4, **kwargs)
        self.strike_gain = strike_gain
        self.angle_correction = angle_correction

    def act(self, observation, goal, conditions):
        ee, obj, u, dist, behind, along, lateral, height = self._geometry(observation, goal)
        c_above, c_aligned, c_goal = conditions.unbind(-1)
        # puck speed (Fetch stores object_velp relative to the gripper's, both times dt)
        puck_v = (observation[..., 14:16] + observation[..., 20:22]).norm(dim=-1, keepdim=True)
        moving = puck_v > 0.004
        hover_z = obj[..., 2:3] + self.hover
        low_z = obj[..., 2:3]
        rise = height < 0.5 * self.hover
        target_none = torch.cat([torch.where(rise, ee[..., :2], behind), hover_z], -1)
        target_above = torch.cat([behind, low_z], -1)
        move = (self.gain * (torch.where(c_above.unsqueeze(-1), target_above, target_none) - ee)).clamp(-1, 1)
        strike_dir = u if self.angle_correction else (obj[..., :2] - ee[..., :2]) / (obj[..., :2] - ee[..., :2]).norm(dim=-1, keepdim=True).clamp_min(1e-6)
        speed = (self.strike_gain * dist).clamp(0.2, 1.0)
        strike = torch.cat([strike_dir * speed, (self.gain * (low_z - ee[..., 2:3])).clamp(-1, 1)], -1)
        if self.angle_correction:
            lat = behind - ee[..., :2]
            lat = lat - (lat * u).sum(-1, keepdim=True) * u
            strike = strike + torch.cat([(self.gain * lat).clamp(-0.3, 0.3), torch.zeros_like(low_z)], -1)
        move = torch.where((c_aligned & ~moving.squeeze(-1)).unsqueeze(-1), strike, move)
        stop = moving | c_goal.unsqueeze(-1)
        move = torch.where(stop, torch.zeros_like(move), move)
        return torch.cat([move, -torch.ones_like(move[..., :1])], dim=-1)
