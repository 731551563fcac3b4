"""A compiled task x hand scene with every id and index array computed once.

Both simulators read the same `Scene`: the rules, the success predicate and the
command -> control mapping in `control.py` take its arrays, never names.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import mujoco
import numpy as np

from .builder import HAND_BITS, SceneConfig, build_model
from .hands import FINGERS, ChannelMap, HandSpec, channel_map, get_hand
from .rules import GraspRules
from .tasks import TaskSpec, get_task


@dataclass(frozen=True, eq=False)
class Scene:
    task: TaskSpec
    hand: HandSpec
    config: SceneConfig
    rules: GraspRules
    model: mujoco.MjModel
    cmap: ChannelMap
    object_body: int
    object_qpos: np.ndarray  # (7,) qpos addresses of the object's free joint
    object_qvel: np.ndarray  # (6,) linear (world), angular (local)
    hand_body: int
    # mocap mode: (7,) qpos and (6,) qvel addresses of the hand's free joint (position, then w-first
    # quaternion: where a reset or a replay puts the hand); joints mode: empty (wrist_qpos drives it)
    hand_qpos: np.ndarray
    hand_qvel: np.ndarray
    tip_geoms: np.ndarray  # (5,) geom id per finger, -1 where the hand has no such finger
    object_geom_mask: np.ndarray  # (ngeom,) bool
    target_geom_mask: np.ndarray  # (ngeom,) bool
    hand_geom_mask: np.ndarray  # (ngeom,) bool: the hand's colliding geoms (they collide with the object only)
    finger_actuators: np.ndarray  # (n_joints,) actuator ids, in hand.joints order
    finger_qpos: np.ndarray  # (n_joints,) qpos addresses
    wrist_actuators: np.ndarray  # (6,) joints mode: x, y, z, yaw, pitch, roll; else empty
    wrist_qpos: np.ndarray  # (6,) joints mode
    mocap_id: int  # mocap mode, else -1
    grasp_weld: int
    home_key: int

    @property
    def control_period_steps(self) -> int:
        return int(round(self.config.control_period / self.model.opt.timestep))


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise KeyError(f"{obj.name} {name!r} not found in model")
    return i


@functools.lru_cache(maxsize=64)
def make_scene(
    task: str, hand: str = "skeletal", config: SceneConfig = SceneConfig(), rules: GraspRules = GraspRules()
) -> Scene:
    """Build (once per arguments) the scene and its index arrays. Unknown names raise ValueError."""
    t, h = get_task(task), get_hand(hand)
    m = build_model(task, hand, config)
    ob = _id(m, mujoco.mjtObj.mjOBJ_BODY, t.object_name)
    tb = _id(m, mujoco.mjtObj.mjOBJ_BODY, t.target_name)
    jnt = _id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")
    tips = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{f}_tip") for f in FINGERS], dtype=np.int32)
    obj_mask = m.geom_bodyid == ob
    tgt_mask = m.geom_bodyid == tb
    fa = np.array([_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, j.name) for j in h.joints], dtype=np.int32)
    fq = np.array([m.jnt_qposadr[_id(m, mujoco.mjtObj.mjOBJ_JOINT, j.name)] for j in h.joints], dtype=np.int32)
    wrist_names = ("wrist_x", "wrist_y", "wrist_z", "wrist_yaw", "wrist_pitch", "wrist_roll")
    if config.wrist == "joints":
        wa = np.array([_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in wrist_names], dtype=np.int32)
        wq = np.array([m.jnt_qposadr[_id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in wrist_names], dtype=np.int32)
        mocap = -1
        hq = hv = np.zeros(0, dtype=np.int64)
    else:
        wa = wq = np.zeros(0, dtype=np.int32)
        mocap = int(m.body_mocapid[_id(m, mujoco.mjtObj.mjOBJ_BODY, "wrist_target")])
        hj = _id(m, mujoco.mjtObj.mjOBJ_JOINT, "hand_free")
        hq = np.arange(m.jnt_qposadr[hj], m.jnt_qposadr[hj] + 7)
        hv = np.arange(m.jnt_dofadr[hj], m.jnt_dofadr[hj] + 6)
    qadr, vadr = m.jnt_qposadr[jnt], m.jnt_dofadr[jnt]
    return Scene(
        task=t,
        hand=h,
        config=config,
        rules=rules,
        model=m,
        cmap=channel_map(h),
        object_body=ob,
        object_qpos=np.arange(qadr, qadr + 7),
        object_qvel=np.arange(vadr, vadr + 6),
        hand_body=_id(m, mujoco.mjtObj.mjOBJ_BODY, "hand"),
        hand_qpos=hq,
        hand_qvel=hv,
        tip_geoms=tips,
        object_geom_mask=obj_mask,
        target_geom_mask=tgt_mask,
        hand_geom_mask=(m.geom_contype == HAND_BITS[0]) & (m.geom_conaffinity == HAND_BITS[1]),
        finger_actuators=fa,
        finger_qpos=fq,
        wrist_actuators=wa,
        wrist_qpos=wq,
        mocap_id=mocap,
        grasp_weld=_id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "grasp_weld"),
        home_key=_id(m, mujoco.mjtObj.mjOBJ_KEY, "home"),
    )
