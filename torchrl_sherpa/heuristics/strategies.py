"""Rule-based strategies for the built-in tasks, as batched tensor code.

Observation layouts (from the packages' sources):

* Fetch (gymnasium-robotics): ``grip_pos[0:3]``, then for object tasks ``object_pos[3:6]``,
  ``object_rel_pos[6:9]``, ``gripper_state[9:11]``, ... Reach has ``grip_pos[0:3]`` only.
  Actions are ``(dx, dy, dz, gripper)`` with 1 unit = 5 cm of mocap motion.
* Panda (panda-gym): ``ee_pos[0:3]``, ``ee_vel[3:6]``, then (push) ``object_pos[6:9]``.
  Actions are ``(dx, dy, dz)`` (push, reach) with 1 unit = 5 cm.

Each strategy's constructor takes the knobs that its *inferior* variant degrades (paper §IV-C-3):
a move speed, or rule-satisfaction thresholds. Positions are per-coordinate tuples
(:mod:`torchrl_sherpa.heuristics.coords`), so a fused call is one vectorized loop over the batch.
"""

from __future__ import annotations

import torch

from torchrl_sherpa.heuristics import coords as C
from torchrl_sherpa.heuristics.base import RuleHeuristic

__all__ = ["ReachHeuristic", "PushHeuristic", "PickAndPlaceHeuristic", "SlideHeuristic", "StackHeuristic"]


class ReachHeuristic(RuleHeuristic):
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

    def _step(self, observation, goal):
        ee, g = C.cols(observation, *self.ee_slice), C.cols(goal, 0, 3)
        move = C.clamp(C.scale(C.sub(g, ee), self.gain), -self.max_speed, self.max_speed)
        action = list(move) if self.action_dim == 3 else [*move, torch.zeros_like(move[0])]
        return action, C.exclusive_parts([C.norm(C.sub(ee, g)) < self.reach_tol])


class PushHeuristic(RuleHeuristic):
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
        ee = C.cols(observation, *self.ee_slice)
        obj = C.cols(observation, *self.obj_slice)
        to_goal = C.sub(C.cols(goal, 0, 2), obj[:2])
        dist = C.norm(to_goal)
        u = C.div(to_goal, dist.clamp_min(1e-6))
        behind = C.sub(obj[:2], C.scale(u, self.offset))
        rel = C.sub(ee[:2], obj[:2])
        along = C.dot(rel, u)
        lateral = C.norm(C.sub(rel, C.scale(u, along)))
        height = ee[2] - obj[2]
        return ee, obj, u, dist, behind, along, lateral, height

    def _push_conditions(self, goal, geometry):
        """The exclusive condition set (above pre-push point, aligned, block at goal)."""
        ee, obj, u, dist, behind, along, lateral, height = geometry
        above_pre = (C.norm(C.sub(ee[:2], behind)) < self.align_tol) & (height > self.height_tol)
        aligned = (along < -0.5 * self.offset) & (lateral < 2 * self.align_tol) & (height.abs() < self.height_tol)
        at_goal = C.norm(C.sub(obj, C.cols(goal, 0, 3))) < self.goal_tol
        return C.exclusive_parts([above_pre, aligned, at_goal])

    def _step(self, observation, goal):
        geometry = self._geometry(observation, goal)
        conditions = self._push_conditions(goal, geometry)
        return self._move(observation, geometry, conditions), conditions

    def _move(self, observation, geometry, conditions):
        ee, obj, u, dist, behind, along, lateral, height = geometry
        c_above, c_aligned, c_goal = conditions
        hover_z = obj[2] + self.hover
        low_z = obj[2]
        # no milestone yet: rise first if low, else go above the pre-push point
        rise = height < 0.5 * self.hover
        target_none = (*C.where(rise, ee[:2], behind), hover_z)
        target_above = (*behind, low_z)
        step = dist.clamp(max=self.offset)
        target_push = (*C.add(behind, C.scale(u, step)), low_z)
        pushing = c_aligned | (c_goal & (dist > self.settle_tol) & (lateral < 2 * self.align_tol))
        target = C.where(c_above, target_above, target_none)
        target = C.where(pushing, target_push, target)
        hold = c_goal & ~pushing
        target = C.where(hold, ee, target)
        speed = torch.where(pushing, self.push_speed, self.max_speed)
        move = [(self.gain * (t - e)).clamp(-1.0, 1.0) * speed for t, e in zip(target, ee)]
        return move if self.action_dim == 3 else [*move, -torch.ones_like(move[0])]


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
    """One pick-and-place on points (:mod:`~torchrl_sherpa.heuristics.coords`): returns
    (move, a point; gripper ``[*B]``; raw conditions dict of ``[*B]`` bools).

    Rules: hover above the block with the gripper open; descend when aligned; close when the
    block is between the fingers; carry it to ``target`` once grasped. With ``release_tol``, open
    and rise once the block is that close to ``target`` (placing it, for stacking).
    """
    rel = C.sub(obj, ee)
    xy = C.norm(rel[:2])
    d = C.norm(rel)
    near = d < grasp_tol
    closed_on_block = (width < block + 0.008) & (width > block - 0.02)
    grasped = (d < grasp_tol + 0.01) & closed_on_block
    aligned = (xy < align_tol) & (ee[2] > obj[2] - 0.005)
    placed = C.norm(C.sub(obj, target)) < (release_tol if release_tol is not None else 0.0)
    hover_pt = (*obj[:2], torch.maximum(ee[2], obj[2] + hover))
    # far in xy: keep height (or rise) while moving over the block
    far_target = C.where(xy > 2 * align_tol, hover_pt, (*obj[:2], obj[2] + hover))
    tgt = C.where(aligned, obj, far_target)
    tgt = C.where(near | grasped, obj, tgt)
    tgt = C.where(grasped, target, tgt)
    grip = torch.where(near | grasped, -1.0, 1.0)
    if release_tol is not None:
        rise = (*ee[:2], ee[2] + 0.05)
        tgt = C.where(placed, rise, tgt)
        grip = torch.where(placed, 1.0, grip)
    move = C.clamp(C.scale(C.sub(tgt, ee), gain), -max_speed, max_speed)
    conds = {"above": aligned & ~near & ~grasped, "grasped": grasped, "placed": placed}
    return move, grip, conds


def width_of(observation: torch.Tensor, width_slice: tuple[int, int]) -> torch.Tensor:
    """Finger opening ``[*B]``: the sum of the observation entries in ``width_slice``."""
    parts = C.cols(observation, *width_slice)
    width = parts[0]
    for p in parts[1:]:
        width = width + p
    return width


class PickAndPlaceHeuristic(RuleHeuristic):
    """Grasp a block and carry it to a goal (possibly in the air).

    Condition set (latest stage wins): ``C_1`` gripper above the block, ``C_2`` block grasped,
    ``C_3`` block within ``goal_tol`` of the goal.

    Args:
        ee_slice, obj_slice: positions in the observation.
        width_slice: the observation entries whose sum is the finger opening (Fetch: the two
            finger joints, ``9:11``; Panda: its ``fingers_width`` entry, ``6:7``).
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

    def _step(self, observation, goal):
        ee, obj = C.cols(observation, *self.ee_slice), C.cols(observation, *self.obj_slice)
        g = C.cols(goal, 0, 3)
        move, grip, c = _pick_place_rules(
            ee, width_of(observation, self.width_slice), obj, g, block=self.block, hover=self.hover,
            align_tol=self.align_tol, grasp_tol=self.grasp_tol, gain=self.gain, max_speed=self.max_speed,
        )
        at_goal = C.norm(C.sub(obj, g)) < self.goal_tol
        return [*move, grip], C.exclusive_parts([c["above"], c["grasped"], at_goal])


class StackHeuristic(RuleHeuristic):
    """Stack two blocks: place block 1 on its goal, release and rise, then block 2 on top.

    Condition set: ``C_1`` block 1 grasped, ``C_2`` block 1 placed (and released), ``C_3`` block 2
    grasped, ``C_4`` stacked: the env's own success test (panda-gym's Stack: the norm of both
    blocks' offsets from their goals, one 6-vector, under ``success_tol`` = its 0.1 m threshold).
    The env ends the episode the step that holds, so a stricter test of each block would never be
    reached (it was ``goal_tol`` per block, and ``C_4`` held in 0% of the heuristic's 79% successes).

    Args:
        obj1_slice, obj2_slice: block positions in the observation (panda-gym: 7:10 and 19:22).
        place_tol: how close block 1 must be to its goal before the gripper lets go.
        success_tol: ``C_4``'s threshold on the joint offset; ``None``: each block within ``goal_tol``.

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
        success_tol: float | None = 0.1,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.ee_slice, self.width_slice = ee_slice, width_slice
        self.obj1_slice, self.obj2_slice = obj1_slice, obj2_slice
        self.kw = dict(block=block, hover=hover, align_tol=align_tol, grasp_tol=grasp_tol, gain=gain, max_speed=max_speed)
        self.max_speed = max_speed
        self.place_tol, self.goal_tol, self.success_tol = place_tol, goal_tol, success_tol

    def _step(self, observation, goal):
        ee, width = C.cols(observation, *self.ee_slice), width_of(observation, self.width_slice)
        o1, o2 = C.cols(observation, *self.obj1_slice), C.cols(observation, *self.obj2_slice)
        g1, g2 = C.cols(goal, 0, 3), C.cols(goal, 3, 6)
        m1, gr1, c1 = _pick_place_rules(ee, width, o1, g1, release_tol=self.place_tol, **self.kw)
        # block 2 is carried to a point just above its goal and let go there
        m2, gr2, c2 = _pick_place_rules(ee, width, o2, (*g2[:2], g2[2] + 0.005), release_tol=self.place_tol, **self.kw)
        on_goal1 = C.norm(C.sub(o1, g1)) < self.place_tol + 0.01
        released = on_goal1 & (C.norm(C.sub(o1, ee)) > 0.03)
        stage2 = released | c2["grasped"]
        move = C.where(stage2, m2, m1)
        grip = torch.where(stage2, gr2, gr1)
        d1, d2 = C.norm(C.sub(o1, g1)), C.norm(C.sub(o2, g2))
        if self.success_tol is None:
            stacked = (d1 < self.goal_tol) & (d2 < self.goal_tol)
        else:  # |(o1 - g1, o2 - g2)| < tol, the env's test
            stacked = (d1 * d1 + d2 * d2).sqrt() < self.success_tol
        return [*move, grip], C.exclusive_parts([c1["grasped"], released, c2["grasped"] & released, stacked])


class SlideHeuristic(PushHeuristic):
    """Strike a puck so it slides to a goal beyond reach (FetchSlide).

    Align behind the puck on the puck-goal line (as :class:`PushHeuristic`), then drive through
    it at a speed that grows with the distance to cover, and stop once the puck slides away.
    ``angle_correction`` keeps re-aiming the strike through the puck centre toward the goal
    while approaching; without it the strike direction is the one seen at the start of the
    approach's last rule and is never corrected laterally.

    Strike speed: ``strike_gain × distance`` (clamped to [0.2, 1]), or with ``strike_reach``
    ``sqrt(distance / strike_reach)`` (a free puck slides ``v0² / 2a``: full speed for a goal
    ``strike_reach`` away). With ``follow_through`` a moving puck still touching the gripper
    (``contact`` behind it) is carried while it is farther than ``release_dist`` from the goal,
    then let go (goals beyond one strike's reach); ``carry_reach`` sets the carrying speed to
    ``distance / carry_reach`` (clamped to [0.2, 1]; ``None``: the strike's speed): the speed
    at which it is let go sets how far it slides (linear measured better than the root). The
    registry's superior FetchSlide variant uses all of them (63.2% on 500 episodes, against
    34.6% for the plain strike; docs/heuristics.md).

    Condition set: as :class:`PushHeuristic` (``above_prepush_point``, ``aligned_behind_block``,
    ``block_at_goal``).

    Examples:
        >>> SlideHeuristic().condition_names[1]
        'aligned_behind_block'
    """

    def __init__(self, strike_gain: float = 6.0, angle_correction: bool = True, follow_through: bool = False,
                 release_dist: float = 0.40, contact: float = 0.045, strike_reach: float | None = None,
                 carry_reach: float | None = None, **kwargs) -> None:
        kwargs.setdefault("offset", 0.06)
        kwargs.setdefault("align_tol", 0.008)
        super().__init__(action_dim=4, **kwargs)
        self.strike_gain = strike_gain
        self.angle_correction = angle_correction
        self.follow_through = follow_through
        self.release_dist = release_dist
        self.contact = contact
        self.strike_reach = strike_reach
        self.carry_reach = carry_reach

    def _move(self, observation, geometry, conditions):
        ee, obj, u, dist, behind, along, lateral, height = geometry
        c_above, c_aligned, c_goal = conditions
        # puck speed (Fetch stores object_velp relative to the gripper's, both times dt)
        puck_v = C.norm(C.add(C.cols(observation, 14, 16), C.cols(observation, 20, 22)))
        moving = puck_v > 0.004
        hover_z = obj[2] + self.hover
        low_z = obj[2]
        rise = height < 0.5 * self.hover
        target_none = (*C.where(rise, ee[:2], behind), hover_z)
        target_above = (*behind, low_z)
        move = C.clamp(C.scale(C.sub(C.where(c_above, target_above, target_none), ee), self.gain), -1, 1)
        if self.angle_correction:
            strike_dir = u
        else:
            to_obj = C.sub(obj[:2], ee[:2])
            strike_dir = C.div(to_obj, C.norm(to_obj).clamp_min(1e-6))
        if self.strike_reach is None:
            speed = (self.strike_gain * dist).clamp(0.2, 1.0)
        else:  # a free puck slides v0²/(2a): the launch speed grows with the root of the distance
            speed = (dist / self.strike_reach).clamp_min(0.0).sqrt().clamp(0.2, 1.0)
        strike = (*C.scale(strike_dir, speed), (self.gain * (low_z - ee[2])).clamp(-1, 1))
        if self.angle_correction:
            lat = C.sub(behind, ee[:2])
            lat = C.sub(lat, C.scale(u, C.dot(lat, u)))
            strike = (*C.add(strike[:2], C.clamp(C.scale(lat, self.gain), -0.3, 0.3)), strike[2])
        if self.follow_through:
            # a goal beyond one strike's reach: carry the puck (in contact, behind it) until it
            # is release_dist from the goal, then let it slide the rest
            follow = moving & (dist > self.release_dist) & (along < 0) & (along > -self.contact)
            carry = strike
            if self.carry_reach is not None:  # carried along strike_dir at a speed linear in dist
                cs = (dist / self.carry_reach).clamp(0.2, 1.0)
                carry = (*C.scale(strike_dir, cs), strike[2])
            move = C.where(follow, carry, C.where(c_aligned & ~moving, strike, move))
            stop = (moving & ~follow) | c_goal
        else:
            move = C.where(c_aligned & ~moving, strike, move)
            stop = moving | c_goal
        move = C.where(stop, (torch.zeros_like(low_z),) * 3, move)
        return [*move, -torch.ones_like(low_z)]
