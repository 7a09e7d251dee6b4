"""Long-horizon Fetch tasks no package ships: FetchStack, FetchClean, FetchBoxPlace (MuJoCo).

All three are gymnasium goal envs on the Fetch robot of gymnasium-robotics: robot control
(``_set_action``, the mocap, the gripper), stepping, rendering and the reset machinery are those
of :class:`gymnasium_robotics.envs.fetch.MujocoFetchEnv`. The model is the installed
``fetch/shared.xml`` and ``fetch/robot.xml`` (included by absolute path, never copied), the table
of the Fetch tasks, plus each task's own bodies. The MJCF is generated at construction, written
to a temporary file only for MuJoCo to read it, and removed at once.

Observation layout (every task, float64 as in gymnasium-robotics):

* ``[0:3]`` gripper position, ``[3:5]`` finger joints (their sum is the opening),
  ``[5:8]`` gripper linear velocity × dt, ``[8:10]`` finger velocities × dt;
* then 15 entries per movable object ``i`` (at ``10 + 15 i``): position (3), position relative
  to the gripper (3), Euler rotation (3), linear velocity relative to the gripper × dt (3),
  angular velocity × dt (3) — the per-block layout of the public FetchStack envs;
* FetchBoxPlace appends the box position (3).

Goals, success criteria and episode lengths are in ``docs/tasks.md`` and in each class. Every
``compute_reward`` is vectorised over any leading batch shape and needs only
``(achieved_goal, desired_goal)``, so HER can relabel.

Examples:
    >>> import gymnasium as gym
    >>> import torchrl_sherpa  # registers the ids
    >>> env = gym.make("FetchStack-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs["observation"].shape, obs["desired_goal"].shape
    ((40,), (6,))
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from gymnasium.utils import EzPickle

__all__ = [
    "FetchStackEnv",
    "FetchCleanEnv",
    "FetchBoxPlaceEnv",
    "ROBOT_DIM",
    "OBJECT_DIM",
    "object_slice",
]

#: robot entries at the start of every observation
ROBOT_DIM = 10
#: entries per movable object
OBJECT_DIM = 15
#: table top height (the Fetch table: centre z 0.2, half height 0.2)
TABLE_Z = 0.4
#: block half edge (the Fetch block, 5 cm)
BLOCK_HALF = 0.025

def object_slice(i: int, start: int = 0, stop: int = 3) -> tuple[int, int]:
    """Slice of entries ``[start:stop]`` of object ``i`` in the observation (default: its position).

    Examples:
        >>> object_slice(1)
        (25, 28)
    """
    base = ROBOT_DIM + OBJECT_DIM * i
    return base + start, base + stop


def _fetch_assets() -> Path:
    import gymnasium_robotics

    return Path(gymnasium_robotics.__file__).parent / "envs" / "assets"


def _mjcf(bodies: str, sites: str) -> str:
    assets = _fetch_assets()
    return f"""<?xml version="1.0" encoding="utf-8"?>
<mujoco>
  <compiler angle="radian" meshdir="{assets / 'stls' / 'fetch'}" texturedir="{assets / 'textures'}"/>
  <option timestep="0.002"><flag warmstart="enable"/></option>
  <include file="{assets / 'fetch' / 'shared.xml'}"/>
  <worldbody>
    <geom name="floor0" pos="0.8 0.75 0" size="0.85 0.7 1" type="plane" condim="3" material="floor_mat"/>
    <body name="floor0" pos="0.8 0.75 0"/>
    <include file="{assets / 'fetch' / 'robot.xml'}"/>
    <body pos="1.3 0.75 0.2" name="table0">
      <geom size="0.25 0.35 0.2" type="box" mass="2000" material="table_mat"/>
    </body>
{bodies}
{sites}
    <light directional="true" ambient="0.2 0.2 0.2" diffuse="0.8 0.8 0.8" specular="0.3 0.3 0.3"
           castshadow="false" pos="0 0 4" dir="0 0 -1" name="light0"/>
  </worldbody>
  <actuator>
    <position ctrllimited="true" ctrlrange="0 0.2" joint="robot0:l_gripper_finger_joint" kp="30000"
              name="robot0:l_gripper_finger_joint" user="1"/>
    <position ctrllimited="true" ctrlrange="0 0.2" joint="robot0:r_gripper_finger_joint" kp="30000"
              name="robot0:r_gripper_finger_joint" user="1"/>
  </actuator>
</mujoco>
"""


_COLOURS = ("0.8 0.2 0.2 1", "0.2 0.3 0.8 1", "0.2 0.7 0.2 1")


def _block(i: int, pos: tuple[float, float]) -> str:
    return f"""    <body name="object{i}" pos="{pos[0]} {pos[1]} {TABLE_Z + BLOCK_HALF}">
      <joint name="object{i}:joint" type="free" damping="0.01"/>
      <geom size="{BLOCK_HALF} {BLOCK_HALF} {BLOCK_HALF}" type="box" condim="3" name="object{i}" rgba="{_COLOURS[i]}" mass="2"/>
      <site name="object{i}" pos="0 0 0" size="0.02 0.02 0.02" rgba="1 0 0 0" type="sphere"/>
    </body>"""


def _load_base():
    from gymnasium_robotics.envs.fetch.fetch_env import MujocoFetchEnv

    return MujocoFetchEnv


class _LongHorizonFetchEnv(_load_base(), EzPickle):
    """Shared machinery: model generation, per-object observations, vectorised sparse reward.

    Subclasses set ``objects`` (names of the free bodies, observed in that order), implement
    ``_mjcf_parts``, ``_place_objects``, ``_sample_goal``, ``_achieved_goal`` and
    ``success_batch``.
    """

    objects: tuple[str, ...] = ()
    #: start height of the gripper above the Fetch default (0.2 as FetchPickAndPlace)
    gripper_extra_height = 0.2
    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 25}

    def __init__(self, reward_type: str = "sparse", **kwargs) -> None:
        if reward_type != "sparse":
            raise ValueError(f"only reward_type='sparse' is defined for {type(self).__name__}, got {reward_type!r}.")
        bodies, sites = self._mjcf_parts()
        fd, path = tempfile.mkstemp(suffix=".xml", prefix=f"{type(self).__name__}_")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(_mjcf(bodies, sites))
            initial_qpos = {"robot0:slide0": 0.405, "robot0:slide1": 0.48, "robot0:slide2": 0.0}
            super().__init__(
                model_path=path,
                has_object=True,
                block_gripper=False,
                n_substeps=20,
                gripper_extra_height=self.gripper_extra_height,
                target_in_the_air=False,
                target_offset=0.0,
                obj_range=0.15,
                target_range=0.15,
                distance_threshold=0.05,
                initial_qpos=initial_qpos,
                reward_type=reward_type,
                **kwargs,
            )
        finally:
            os.remove(path)
        EzPickle.__init__(self, reward_type=reward_type, **kwargs)

    # --- to implement -------------------------------------------------------------------
    def _mjcf_parts(self) -> tuple[str, str]:
        raise NotImplementedError

    def _place_objects(self) -> None:
        raise NotImplementedError

    def _achieved_goal(self) -> np.ndarray:
        raise NotImplementedError

    def success_batch(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        """Bool success of each row of a batch of (achieved, desired) goals."""
        raise NotImplementedError

    # --- goal env -----------------------------------------------------------------------
    def compute_reward(self, achieved_goal, desired_goal, info):
        """Sparse reward: 0 on success, -1 otherwise, for any leading batch shape (float32)."""
        ok = self.success_batch(np.asarray(achieved_goal), np.asarray(desired_goal))
        return -(~ok).astype(np.float32)

    def _is_success(self, achieved_goal, desired_goal):
        return self.success_batch(np.asarray(achieved_goal), np.asarray(desired_goal)).astype(np.float32)

    # --- simulation ---------------------------------------------------------------------
    def _set_free(self, name: str, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
        qpos = np.concatenate([np.asarray(pos, dtype=np.float64), np.asarray(quat, dtype=np.float64)])
        self._utils.set_joint_qpos(self.model, self.data, f"{name}:joint", qpos)
        self._utils.set_joint_qvel(self.model, self.data, f"{name}:joint", np.zeros(6))

    def _reset_sim(self):
        self._mujoco.mj_resetData(self.model, self.data)
        self.data.time = self.initial_time
        self.data.qpos[:] = np.copy(self.initial_qpos)
        self.data.qvel[:] = np.copy(self.initial_qvel)
        if self.model.na != 0:
            self.data.act[:] = None
        self._place_objects()
        self._mujoco.mj_forward(self.model, self.data)
        return True

    def _env_setup(self, initial_qpos):
        super()._env_setup(initial_qpos)
        self.height_offset = TABLE_Z + BLOCK_HALF

    def _object_obs(self, name: str, grip_pos: np.ndarray, grip_velp: np.ndarray, dt: float) -> np.ndarray:
        from gymnasium_robotics.utils import rotations

        u = self._utils
        pos = u.get_site_xpos(self.model, self.data, name).copy()
        rot = rotations.mat2euler(u.get_site_xmat(self.model, self.data, name))
        velp = u.get_site_xvelp(self.model, self.data, name) * dt - grip_velp
        velr = u.get_site_xvelr(self.model, self.data, name) * dt
        return np.concatenate([pos, pos - grip_pos, rot, velp, velr])

    def _robot_obs(self):
        u = self._utils
        dt = self.n_substeps * self.model.opt.timestep
        grip_pos = u.get_site_xpos(self.model, self.data, "robot0:grip").copy()
        grip_velp = u.get_site_xvelp(self.model, self.data, "robot0:grip") * dt
        robot_qpos, robot_qvel = u.robot_get_obs(self.model, self.data, self._model_names.joint_names)
        return grip_pos, grip_velp, robot_qpos[-2:], robot_qvel[-2:] * dt, dt

    def _extra_obs(self) -> np.ndarray:
        return np.zeros(0)

    def _get_obs(self):
        grip_pos, grip_velp, gripper_state, gripper_vel, dt = self._robot_obs()
        parts = [grip_pos, gripper_state, grip_velp, gripper_vel]
        parts += [self._object_obs(n, grip_pos, grip_velp, dt) for n in self.objects]
        parts.append(self._extra_obs())
        return {
            "observation": np.concatenate(parts).copy(),
            "achieved_goal": self._achieved_goal().copy(),
            "desired_goal": np.asarray(self.goal, dtype=np.float64).copy(),
        }

    def _object_pos(self, name: str) -> np.ndarray:
        return self._utils.get_site_xpos(self.model, self.data, name).copy()

    def _set_site(self, name: str, pos) -> None:
        sid = self._mujoco.mj_name2id(self.model, self._mujoco.mjtObj.mjOBJ_SITE, name)
        self.model.site_pos[sid] = pos

    def _render_callback(self):
        self._mujoco.mj_forward(self.model, self.data)

    def _sample_xy(self, low, high, avoid: list[np.ndarray], min_dist: float) -> np.ndarray:
        """Uniform xy in the box ``[low, high]`` at least ``min_dist`` from every point in ``avoid``."""
        for _ in range(1000):
            xy = self.np_random.uniform(low, high)
            if all(np.linalg.norm(xy - a[:2]) >= min_dist for a in avoid):
                return xy
        raise RuntimeError("could not sample a free object position")  # pragma: no cover


class FetchStackEnv(_LongHorizonFetchEnv):
    """FetchStack-v0: put block A on a table target and block B on top of it.

    * observation (40): robot (10), block A (15), block B (15) — see the module docstring;
    * ``achieved_goal`` (6): positions of A and B; ``desired_goal`` (6): A's target on the table
      (block-centre height) and B's target 5 cm above it;
    * success iff A is within 5 cm of its target **and** B within 5 cm of its own;
    * episode length 100. Blocks and target are sampled uniformly in a 24 × 30 cm square around
      the gripper's start, at least 10 cm apart.

    Examples:
        >>> env = FetchStackEnv()
        >>> obs, _ = env.reset(seed=0)
        >>> env.compute_reward(obs["desired_goal"][None], obs["desired_goal"][None], {}).tolist() == [0.0]
        True
    """

    objects = ("object0", "object1")
    xy_low = np.array([1.22, 0.60])
    xy_high = np.array([1.46, 0.90])

    def _mjcf_parts(self):
        bodies = "\n".join([_block(0, (1.25, 0.6)), _block(1, (1.25, 0.9))])
        sites = "\n".join(
            f'    <site name="target{i}" pos="1.3 0.75 {TABLE_Z + BLOCK_HALF + 0.05 * i}" size="{BLOCK_HALF} {BLOCK_HALF} {BLOCK_HALF}" '
            f'rgba="{_COLOURS[i][:-1]}0.3" type="box"/>'
            for i in range(2)
        )
        return bodies, sites

    def _place_objects(self):
        avoid = [self.initial_gripper_xpos[:2]]
        self._goal_xy = self._sample_xy(self.xy_low, self.xy_high, [], 0.0)
        avoid = [self._goal_xy]
        for name in self.objects:
            xy = self._sample_xy(self.xy_low, self.xy_high, avoid, 0.1)
            avoid.append(xy)
            self._set_free(name, [xy[0], xy[1], TABLE_Z + BLOCK_HALF])

    def _sample_goal(self):
        z = TABLE_Z + BLOCK_HALF
        g = np.array([self._goal_xy[0], self._goal_xy[1], z, self._goal_xy[0], self._goal_xy[1], z + 2 * BLOCK_HALF])
        self._set_site("target0", g[:3])
        self._set_site("target1", g[3:])
        return g

    def _achieved_goal(self):
        return np.concatenate([self._object_pos(n) for n in self.objects])

    def success_batch(self, achieved_goal, desired_goal):
        d = achieved_goal.reshape(*achieved_goal.shape[:-1], 2, 3) - desired_goal.reshape(*desired_goal.shape[:-1], 2, 3)
        return (np.linalg.norm(d, axis=-1) < self.distance_threshold).all(-1)


class FetchCleanEnv(_LongHorizonFetchEnv):
    """FetchClean-v0: three blocks scattered on the table go into one zone at the table's side edge.

    * observation (55): robot (10), blocks 0, 1, 2 (15 each);
    * ``achieved_goal`` (9): the three block positions; ``desired_goal`` (9): the zone centre (at
      block-centre height) repeated three times;
    * success iff every block is inside the zone: ``|dx| < 0.11``, ``|dy| < 0.05`` (the zone's
      half extents, :attr:`zone_half`) and ``|dz| < 0.02`` (on the table, not held above it),
      each block against its copy of the centre; pushing or carrying both count;
    * episode length 150. The zone (22 × 10 cm, drawn green) lies along the table's near-side
      edge (y ≈ 0.50–0.56), its x uniform in [1.22, 1.38]; the blocks start uniformly in
      x ∈ [1.15, 1.45], y ∈ [0.68, 1.00], at least 10 cm apart.

    Examples:
        >>> env = FetchCleanEnv()
        >>> obs, _ = env.reset(seed=0)
        >>> obs["achieved_goal"].shape
        (9,)
    """

    objects = ("object0", "object1", "object2")
    zone_half = np.array([0.11, 0.05, 0.02])
    block_low = np.array([1.15, 0.68])
    block_high = np.array([1.45, 1.00])

    def _mjcf_parts(self):
        bodies = "\n".join(_block(i, (1.2 + 0.1 * i, 0.9)) for i in range(3))
        sites = (
            f'    <site name="zone" pos="1.3 0.53 {TABLE_Z + 0.001}" size="{self.zone_half[0]} {self.zone_half[1]} 0.001" '
            f'rgba="0.1 0.7 0.1 0.5" type="box"/>'
        )
        return bodies, sites

    def _place_objects(self):
        self._zone_xy = np.array([self.np_random.uniform(1.22, 1.38), self.np_random.uniform(0.50, 0.56)])
        avoid: list[np.ndarray] = []
        for name in self.objects:
            xy = self._sample_xy(self.block_low, self.block_high, avoid, 0.1)
            avoid.append(xy)
            self._set_free(name, [xy[0], xy[1], TABLE_Z + BLOCK_HALF])

    def _sample_goal(self):
        centre = np.array([self._zone_xy[0], self._zone_xy[1], TABLE_Z + BLOCK_HALF])
        self._set_site("zone", [centre[0], centre[1], TABLE_Z + 0.001])
        return np.tile(centre, 3)

    def _achieved_goal(self):
        return np.concatenate([self._object_pos(n) for n in self.objects])

    def success_batch(self, achieved_goal, desired_goal):
        d = achieved_goal.reshape(*achieved_goal.shape[:-1], 3, 3) - desired_goal.reshape(*desired_goal.shape[:-1], 3, 3)
        return (np.abs(d) < self.zone_half).all(-1).all(-1)


class FetchBoxPlaceEnv(_LongHorizonFetchEnv):
    """FetchBoxPlace-v0: take the lid off a box (lift it by its handle, or slide it) and put a block in.

    The box is fixed to the table (its position is sampled each reset): a 1 cm floor, four 1 cm
    walls 5 cm high, 13 × 13 cm inside. The lid (17 × 17 × 1 cm, 0.3 kg) is a free body resting
    on the walls, with a 2.4 × 4 × 5 cm handle on top.

    * observation (43): robot (10), block (15), lid (15, its "position" is the handle centre),
      box position (3, centre of its base on the table);
    * ``achieved_goal`` (3): block position; ``desired_goal`` (3): where a block resting on the
      box floor has its centre (box centre, 3.5 cm above the table);
    * success iff the block is inside the box volume: ``|dx|, |dy| < 0.05`` (inner half width
      6.5 cm less 1.5 cm) and ``|dz| < 0.02`` (below the wall tops, i.e. resting inside);
    * episode length 100. Box centre uniform in x ∈ [1.25, 1.35], y ∈ [0.70, 0.80]; block
      uniform in x ∈ [1.15, 1.45], y ∈ [0.50, 0.58]; the free table area at ``y + 0.2`` of the
      box (:attr:`lid_rest_offset`) is where the heuristic puts the lid.

    Examples:
        >>> env = FetchBoxPlaceEnv()
        >>> obs, _ = env.reset(seed=0)
        >>> obs["observation"].shape
        (43,)
    """

    objects = ("object0", "lid")
    gripper_extra_height = 0.25  # starts 5 cm higher, clear of the lid's handle
    inner_half = 0.065
    wall = 0.01
    wall_height = 0.05
    floor = 0.01
    success_half = np.array([0.05, 0.05, 0.02])
    lid_half = 0.085
    handle_half = (0.012, 0.02, 0.025)
    #: where the heuristic puts the lid, relative to the box centre (a free table area)
    lid_rest_offset = np.array([0.0, 0.2])
    _box_xy = np.array([1.3, 0.75])  # the model's own until the first reset samples one

    @property
    def lid_z(self) -> float:
        """Height of the lid plate's centre when it rests on the walls."""
        return TABLE_Z + self.floor + self.wall_height + 0.005

    def _mjcf_parts(self):
        h, t, fl, wh = self.inner_half, self.wall, self.floor, self.wall_height
        o = h + t  # outer half width
        wz = fl + wh / 2
        walls = "\n".join(
            f'      <geom name="box_wall{k}" type="box" pos="{x} {y} {wz}" size="{sx} {sy} {wh / 2}" rgba="0.55 0.35 0.2 1" condim="3"/>'
            for k, (x, y, sx, sy) in enumerate(
                [(o - t / 2, 0, t / 2, o), (-(o - t / 2), 0, t / 2, o), (0, o - t / 2, h, t / 2), (0, -(o - t / 2), h, t / 2)]
            )
        )
        hx, hy, hz = self.handle_half
        bodies = f"""{_block(0, (1.3, 0.54))}
    <body name="box" pos="1.3 0.75 {TABLE_Z}">
      <geom name="box_floor" type="box" pos="0 0 {fl / 2}" size="{o} {o} {fl / 2}" rgba="0.55 0.35 0.2 1" condim="3"/>
{walls}
    </body>
    <body name="lid" pos="1.3 0.75 {self.lid_z + 0.005 + hz}">
      <joint name="lid:joint" type="free" damping="0.01"/>
      <geom name="lid_plate" type="box" pos="0 0 {-(0.005 + hz)}" size="{self.lid_half} {self.lid_half} 0.005" rgba="0.7 0.5 0.3 1" mass="0.3" condim="3"/>
      <geom name="lid_handle" type="box" pos="0 0 0" size="{hx} {hy} {hz}" rgba="0.3 0.3 0.3 1" mass="0.05" condim="3"/>
      <site name="lid" pos="0 0 0" size="0.01 0.01 0.01" rgba="1 0 0 0" type="sphere"/>
    </body>"""
        sites = f'    <site name="target0" pos="1.3 0.75 {TABLE_Z + 0.035}" size="0.015 0.015 0.015" rgba="1 0 0 0.5" type="sphere"/>'
        return bodies, sites

    def _place_objects(self):
        bxy = np.array([self.np_random.uniform(1.25, 1.35), self.np_random.uniform(0.70, 0.80)])
        bid = self._model_names.body_name2id["box"]
        self.model.body_pos[bid] = [bxy[0], bxy[1], TABLE_Z]
        self._box_xy = bxy
        hz = self.handle_half[2]
        self._set_free("lid", [bxy[0], bxy[1], self.lid_z + 0.005 + hz])
        xy = self._sample_xy(np.array([1.15, 0.50]), np.array([1.45, 0.58]), [], 0.0)
        self._set_free("object0", [xy[0], xy[1], TABLE_Z + BLOCK_HALF])

    def _sample_goal(self):
        g = np.array([self._box_xy[0], self._box_xy[1], TABLE_Z + self.floor + BLOCK_HALF])
        self._set_site("target0", g)
        return g

    def _achieved_goal(self):
        return self._object_pos("object0")

    def _extra_obs(self):
        return np.array([self._box_xy[0], self._box_xy[1], TABLE_Z])

    def success_batch(self, achieved_goal, desired_goal):
        return (np.abs(achieved_goal - desired_goal) < self.success_half).all(-1)
