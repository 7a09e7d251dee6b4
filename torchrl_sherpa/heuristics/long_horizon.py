"""Heuristics of the long-horizon Fetch tasks (FetchStack-v0, FetchClean-v0, FetchBoxPlace-v0).

Each chains the Fetch pick-and-place rules (:func:`~torchrl_sherpa.heuristics.strategies._pick_place_rules`)
over the task's objects, as batched tensor code. Which sub-task is active is read from the state
alone (which blocks are already where they belong), so the heuristics keep no memory across
steps and a restart after a disturbance picks the right sub-task again. Two additions over the
single pick-and-place:

* a **carry waypoint**: a grasped object first rises in place to ``lift`` above its target,
  moves over the target at that height, and only then descends (so it never drags through
  other blocks or the box walls);
* an explicit **release**: within ``place_tol`` of the final target the gripper opens and rises.

Observation layout: see :mod:`torchrl_sherpa.envs.long_horizon` (robot 0:10, then 15 entries per
object, position first). Inferior variants are the superior ones at a lower move velocity
(paper §IV-C-3).
"""

from __future__ import annotations

import torch

from torchrl_sherpa.heuristics import coords as C
from torchrl_sherpa.heuristics.base import RuleHeuristic
from torchrl_sherpa.heuristics.strategies import _pick_place_rules, width_of

__all__ = ["FetchStackHeuristic", "FetchCleanHeuristic", "FetchBoxPlaceHeuristic"]

_TABLE_Z = 0.4
_BLOCK_HALF = 0.025


def _carry_waypoint(obj: C.Point, target: C.Point, lift_z: torch.Tensor, xy_tol: float) -> C.Point:
    """Where to carry a grasped ``obj``: up in place to ``lift_z``, over ``target``, then down."""
    far = C.norm(C.sub(obj[:2], target[:2])) > xy_tol
    low = obj[2] < lift_z - 0.02
    up = (*obj[:2], lift_z)
    over = (*target[:2], lift_z)
    return C.where(far & low, up, C.where(far, over, target))


def _within(p: C.Point, centre: C.Point, half: tuple[float, ...]) -> torch.Tensor:
    """Whether ``p`` lies inside the box ``centre ± half`` (strictly), ``[*B]``."""
    inside = None
    for x, c, h in zip(p, centre, half):
        ok = (x - c).abs() < h
        inside = ok if inside is None else inside & ok
    return inside


class _ChainedPickPlace(RuleHeuristic):
    """Shared knobs and one pick-carry-release step towards a final target (points of
    :mod:`~torchrl_sherpa.heuristics.coords`)."""

    action_dim = 4

    def __init__(
        self,
        *,
        ee_slice=(0, 3),
        width_slice=(3, 5),
        block: float = 0.05,
        hover: float = 0.04,
        align_tol: float = 0.01,
        grasp_tol: float = 0.012,
        gain: float = 20.0,
        max_speed: float = 1.0,
        place_tol: float = 0.015,
        lift: float = 0.08,
        xy_tol: float = 0.01,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.ee_slice, self.width_slice = ee_slice, width_slice
        self.block, self.hover, self.align_tol, self.grasp_tol = block, hover, align_tol, grasp_tol
        self.gain, self.max_speed, self.place_tol, self.lift, self.xy_tol = gain, max_speed, place_tol, lift, xy_tol

    def _robot(self, observation):
        return C.cols(observation, *self.ee_slice), width_of(observation, self.width_slice)

    def _pick_place(self, ee, width, obj, final, lift_z, block=None):
        """(move, grip, grasped, placed) for carrying ``obj`` to ``final`` and letting go there."""
        target = _carry_waypoint(obj, final, lift_z, self.xy_tol)
        move, grip, c = _pick_place_rules(
            ee, width, obj, target, block=self.block if block is None else block, hover=self.hover,
            align_tol=self.align_tol, grasp_tol=self.grasp_tol, gain=self.gain, max_speed=self.max_speed,
        )
        placed = C.norm(C.sub(obj, final)) < self.place_tol
        zero = torch.zeros_like(grip)
        rise = (zero, zero, C.const(grip, self.max_speed))
        # low and away from the object, not holding it: straight up first (never sweep sideways
        # through blocks that were just placed)
        low_far = ~c["grasped"] & (C.norm(C.sub(obj[:2], ee[:2])) > 0.03) & (
            ee[2] < obj[2] + 2 * self.hover - 0.015
        )
        move = C.where(placed | low_far, rise, move)
        grip = torch.where(placed | low_far, 1.0, grip)
        return move, grip, c["grasped"], placed

    def _hold(self, move, grip, done):
        """Once the task is done: stay put with the gripper open."""
        zero = torch.zeros_like(grip)
        return C.where(done, (zero,) * 3, move), torch.where(done, 1.0, grip)


class FetchStackHeuristic(_ChainedPickPlace):
    """FetchStack-v0: block A to its table target, release and rise, then block B on top of it.

    Condition set (latest stage wins): ``C_1`` A grasped, ``C_2`` A placed on its target and
    released, ``C_3`` B grasped (A placed), ``C_4`` both blocks within ``goal_tol`` of their
    targets (the env's success).

    Args:
        obj1_slice, obj2_slice: positions of A and B in the observation.
        goal_tol: the env's 5 cm.
        **kwargs: the shared pick-and-place knobs (``max_speed``, ``place_tol``, ``lift``, ...).

    Examples:
        >>> h = FetchStackHeuristic()
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"observation": torch.zeros(2, 40), "desired_goal": torch.zeros(2, 6)}, [2])
        >>> h(td)["heuristic_phase"].flatten().tolist()  # both blocks at their (zero) targets
        [3, 3]
    """

    condition_names = ("blockA_grasped", "blockA_placed", "blockB_grasped", "stacked")

    def __init__(self, obj1_slice=(10, 13), obj2_slice=(25, 28), goal_tol: float = 0.05, **kwargs) -> None:
        super().__init__(**kwargs)
        self.obj1_slice, self.obj2_slice, self.goal_tol = obj1_slice, obj2_slice, goal_tol

    def _step(self, observation, goal):
        ee, width = self._robot(observation)
        o1, o2 = C.cols(observation, *self.obj1_slice), C.cols(observation, *self.obj2_slice)
        g1, g2 = C.cols(goal, 0, 3), C.cols(goal, 3, 6)
        m1, gr1, grasped1, _ = self._pick_place(ee, width, o1, (*g1[:2], g1[2] + 0.005), g1[2] + self.lift)
        m2, gr2, grasped2, _ = self._pick_place(ee, width, o2, (*g2[:2], g2[2] + 0.005), g2[2] + self.lift)
        on_goal1 = C.norm(C.sub(o1, g1)) < self.place_tol + 0.01
        released = on_goal1 & (C.norm(C.sub(o1, ee)) > 0.03)
        stage2 = released | grasped2
        stacked = (C.norm(C.sub(o1, g1)) < self.goal_tol) & (C.norm(C.sub(o2, g2)) < self.goal_tol)
        move = C.where(stage2, m2, m1)
        grip = torch.where(stage2, gr2, gr1)
        move, grip = self._hold(move, grip, stacked & ~grasped2)
        return [*move, grip], C.exclusive_parts([grasped1, released, grasped2 & released, stacked])


class FetchCleanHeuristic(_ChainedPickPlace):
    """FetchClean-v0: carry the blocks one by one into the zone, each to its own slot.

    The active block is the first (in observation order) not yet inside the zone; block ``i``
    goes to slot ``i`` (zone centre + ``slot_dx[i]`` along x, the zone's long side, so the
    opening fingers, which move along y, never touch a block already there).

    Condition set (latest stage wins): ``C_1`` a block grasped, none in the zone; ``C_2`` one in
    the zone; ``C_3`` a block grasped, one in; ``C_4`` two in; ``C_5`` a block grasped, two in;
    ``C_6`` all three in (the env's success).

    Args:
        zone_half: the env's zone half extents (x, y, z).
        slot_dx: slot offsets along x from the zone centre.
        **kwargs: the shared pick-and-place knobs.

    Examples:
        >>> h = FetchCleanHeuristic()
        >>> h.num_conditions
        6
    """

    condition_names = (
        "grasped_0_in", "one_in_zone", "grasped_1_in", "two_in_zone", "grasped_2_in", "all_in_zone",
    )

    def __init__(self, zone_half=(0.11, 0.05, 0.02), slot_dx=(-0.065, 0.0, 0.065), **kwargs) -> None:
        super().__init__(**kwargs)
        self.zone_half = tuple(zone_half)
        self.slot_dx = tuple(slot_dx)

    def _step(self, observation, goal):
        ee, width = self._robot(observation)
        centre = C.cols(goal, 0, 3)
        blocks = [C.cols(observation, 10 + 15 * i, 13 + 15 * i) for i in range(3)]
        inside = [_within(o, centre, self.zone_half) for o in blocks]
        lift = centre[2] + self.lift
        zero = torch.zeros_like(lift)
        move, grip = (zero,) * 3, torch.ones_like(lift)
        grasped_any = torch.zeros_like(inside[0])
        earlier_out = torch.zeros_like(inside[0])
        for i, o in enumerate(blocks):
            active = ~inside[i] & ~earlier_out  # the first block not in the zone
            earlier_out = earlier_out | ~inside[i]
            slot = (centre[0] + self.slot_dx[i], centre[1], centre[2] + 0.005)
            m, g, grasped, _ = self._pick_place(ee, width, o, slot, lift)
            move = C.where(active, m, move)
            grip = torch.where(active, g, grip)
            grasped_any = grasped_any | (active & grasped)
        n_in = inside[0].long() + inside[1].long() + inside[2].long()
        g = grasped_any
        return [*move, grip], C.exclusive_parts(
            [g & (n_in == 0), n_in == 1, g & (n_in == 1), n_in == 2, g & (n_in == 2), n_in == 3]
        )


class FetchBoxPlaceHeuristic(_ChainedPickPlace):
    """FetchBoxPlace-v0: lift the lid by its handle and set it down beside the box, then drop the block in.

    The lid goes to the box centre + ``lid_rest_offset`` on the table (a free area by the env's
    layout); the block is carried above the box centre, clear of the walls, and let go.

    Condition set (latest stage wins): ``C_1`` handle grasped, ``C_2`` lid off the box (resting
    on the table, ``lid_off_dist`` from the box centre) and released, ``C_3`` block grasped with
    the lid off, ``C_4`` block inside the box (the env's success).

    Args:
        block_slice, lid_slice, box_slice: positions in the observation.
        handle: handle width (for "closed on the handle").
        lid_rest_offset: the env's lid rest offset (x, y) from the box centre.
        success_half: the env's success half extents around the desired goal.
        **kwargs: the shared pick-and-place knobs.

    Examples:
        >>> FetchBoxPlaceHeuristic().condition_names
        ('handle_grasped', 'lid_off', 'block_grasped', 'block_in_box')
    """

    condition_names = ("handle_grasped", "lid_off", "block_grasped", "block_in_box")

    def __init__(
        self,
        block_slice=(10, 13),
        lid_slice=(25, 28),
        box_slice=(40, 43),
        handle: float = 0.04,
        lid_rest_offset=(0.0, 0.2),
        success_half=(0.05, 0.05, 0.02),
        lid_off_dist: float = 0.12,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.block_slice, self.lid_slice, self.box_slice = block_slice, lid_slice, box_slice
        self.handle, self.lid_rest_offset, self.success_half = handle, tuple(lid_rest_offset), tuple(success_half)
        self.lid_off_dist = lid_off_dist

    def _step(self, observation, goal):
        ee, width = self._robot(observation)
        blk = C.cols(observation, *self.block_slice)
        lid = C.cols(observation, *self.lid_slice)
        box = C.cols(observation, *self.box_slice)
        # handle centre of a lid lying on the table: plate 1 cm + handle half height 2.5 cm (+5 mm drop)
        lid_final = (
            box[0] + self.lid_rest_offset[0], box[1] + self.lid_rest_offset[1], box[2] + 0.01 + 0.025 + 0.005,
        )
        m1, g1, handle_grasped, _ = self._pick_place(ee, width, lid, lid_final, box[2] + 0.15, block=self.handle)
        # above the box centre, block bottom 2 cm over the wall tops (floor 1 cm + walls 5 cm)
        drop = (goal[..., 0], goal[..., 1], box[2] + 0.06 + _BLOCK_HALF + 0.02)
        m2, g2, block_grasped, _ = self._pick_place(ee, width, blk, drop, drop[2] + 0.02)
        lid_off = (C.norm(C.sub(lid[:2], box[:2])) > self.lid_off_dist) & (lid[2] < box[2] + 0.05)
        released = lid_off & (C.norm(C.sub(lid, ee)) > 0.03)
        in_box = _within(blk, C.cols(goal, 0, 3), self.success_half)
        stage2 = released | block_grasped
        move = C.where(stage2, m2, m1)
        grip = torch.where(stage2, g2, g1)
        move, grip = self._hold(move, grip, in_box)
        return [*move, grip], C.exclusive_parts([handle_grasped & ~lid_off, released, block_grasped & released, in_box])
