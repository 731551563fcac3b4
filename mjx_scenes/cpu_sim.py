"""One environment in CPU MuJoCo, driven by `Command`s through the shared rules (numpy).

The recorder and the CPU reference evaluator use this; `mjx_sim.py` is its batched twin.
"""

from __future__ import annotations

import copy
from typing import NamedTuple

import mujoco
import numpy as np

from .control import (
    Command,
    glove_targets,
    hand_geom_margin,
    object_touches_target,
    period_waypoint,
    rules_step,
    tips_in_object_frame,
    wrist_joint_targets,
    wrist_rate_limited,
)
from .frames import HAND_REST_QUAT
from .hands import N_CHANNELS
from .rules import GraspState, RuleEvents, carried_pose, initial_grasp_state, sum_sensors, weld_relpose
from .scene import Scene
from .success import GoalCheck, check_goal


class StepReport(NamedTuple):
    """What one 0.2 s control step did (events aggregated over its substeps)."""

    grasped: bool
    released: bool
    touch: np.ndarray  # (5,) at the last substep
    touch_any: np.ndarray  # (5,) touched at any substep
    numerical_failure: bool


def home_command(scene: Scene) -> Command:
    pos = np.add(scene.task.object_pos, scene.task.hand_start_offset)
    return Command(pos, np.array(HAND_REST_QUAT), np.zeros(N_CHANNELS))


class CpuSim:
    """A CPU MuJoCo environment: reset to a spawn, then `control_step(command)` every 0.2 s."""

    def __init__(self, scene: Scene, pin_until_grasp: bool = False):
        """pin_until_grasp: the object cannot be pushed before the grasp (open-loop replays of human
        demos, whose hand our hand model only approximates, would otherwise knock it away)."""
        self.scene = scene
        self.pin_until_grasp = pin_until_grasp
        self.model = copy.copy(scene.model)  # owns its eq_data (the per-env grasp weld)
        self.data = mujoco.MjData(self.model)
        self.reset()

    def reset(self, obj_pos: np.ndarray | None = None, obj_quat: np.ndarray | None = None) -> None:
        s, m, d = self.scene, self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, s.home_key)
        if obj_pos is not None:
            d.qpos[s.object_qpos[:3]] = obj_pos
        if obj_quat is not None:
            d.qpos[s.object_qpos[3:]] = obj_quat
        d.eq_active[s.grasp_weld] = 0
        self._pin = d.qpos[s.object_qpos].copy()
        self.state: GraspState = initial_grasp_state(len(s.finger_actuators))
        self.numerical_failure = False
        self.substeps = 0
        self.grasp_snap: dict[str, np.ndarray] | None = None  # the contacts the grasp fired on (world)
        mujoco.mj_forward(m, d)

    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        c = self.data.contact
        return np.asarray(c.geom).reshape(-1, 2), np.asarray(c.dist).reshape(-1)

    def contact_snapshot(self) -> dict[str, np.ndarray]:
        """The current contacts (world frame) and the object's centre of mass and orientation, the
        CPU twin of MJX's ContactSnap (grasp-quality measures read either)."""
        d, b = self.data, self.scene.object_body
        c, n = d.contact, d.ncon
        return dict(
            pos=np.array(c.pos[:n]),
            normal=np.array(c.frame[:n, :3]),
            geom=np.array(c.geom[:n]),
            dist=np.array(c.dist[:n]),
            com=d.xipos[b].copy(),
            rot=d.ximat[b].reshape(3, 3).copy(),
        )

    def hand_pose(self) -> tuple[np.ndarray, np.ndarray]:
        b = self.scene.hand_body
        return self.data.xpos[b].copy(), self.data.xquat[b].copy()

    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        q = self.data.qpos[self.scene.object_qpos]
        return q[:3].copy(), q[3:].copy()

    def tip_distances(self) -> np.ndarray:
        """(5,) each fingertip sphere's surface distance to the object (m; inf for a finger the hand lacks,
        negative when they overlap), up to 0.1 m: MuJoCo's own distance to the object's geoms (the prism as the
        polygon it is), for the fingers a grasp forced at the recorded row freezes (record.replay). The rules' touch
        reads mjx_scenes.part_distance instead, the one that also runs in MJX."""
        s, m, d = self.scene, self.model, self.data
        obj = np.flatnonzero(s.object_geom_mask & (m.geom_contype | m.geom_conaffinity).astype(bool))
        out = np.full(len(s.tip_geoms), np.inf)
        for k, t in enumerate(s.tip_geoms):
            if t >= 0:
                out[k] = min(mujoco.mj_geomDistance(m, d, int(t), int(g), 0.1, None) for g in obj)
        return out

    def force_grasp(self, fingers: np.ndarray, channels: np.ndarray) -> None:
        """Hold the object now, where it is, with `fingers` (5,) frozen at their angles and S0 their channel
        sum: the grasp put where a recording says it happened (`record.replay`'s grasp_at="recorded"),
        whatever our hand's fingertips touch. The release rule then runs as usual."""
        s, d = self.scene, self.data
        f = np.asarray(fingers, dtype=bool)
        self.state = GraspState(
            held=np.bool_(True),
            released=np.bool_(False),
            frozen=f,
            grip_ref=sum_sensors(np.asarray(channels, dtype=float), f),
            frozen_targets=d.qpos[s.finger_qpos].copy(),
            weld_relpose=weld_relpose(*self.hand_pose(), *self.object_pose()),
            since_release=np.int32(0),
        )
        self.grasp_snap = self.contact_snapshot()

    def substep(self, command: Command, targets: np.ndarray | None = None) -> RuleEvents:
        """One physics step with the rules evaluated first; `targets` = glove_targets(command)."""
        s, m, d = self.scene, self.model, self.data
        targets = glove_targets(s, command, np) if targets is None else targets
        geom, dist = self.contacts()
        tips = tips_in_object_frame(s, d.geom_xpos, d.xpos, d.xmat) if s.config.touch_distance > 0 else None
        self.state, finger_targets, events = rules_step(
            s,
            self.state,
            command,
            targets,
            geom,
            dist,
            self.hand_pose(),
            self.object_pose(),
            d.qpos[s.finger_qpos],
            np,
            tips,
        )
        if events.grasped and self.grasp_snap is None:
            self.grasp_snap = self.contact_snapshot()
        d.ctrl[s.finger_actuators] = finger_targets
        if s.mocap_id >= 0:
            d.mocap_pos[s.mocap_id] = command.wrist_pos
            d.mocap_quat[s.mocap_id] = command.wrist_quat
        else:
            d.ctrl[s.wrist_actuators] = wrist_joint_targets(command, d.qpos[s.wrist_qpos[3:]], np)
        held, kinematic = bool(self.state.held), s.config.carry == "kinematic"
        d.eq_active[s.grasp_weld] = held and not kinematic
        m.eq_data[s.grasp_weld, 3:10] = self.state.weld_relpose
        m.geom_margin[:] = hand_geom_margin(s, s.model.geom_margin, self.state, np)
        mujoco.mj_step(m, d)
        if held and kinematic:  # the held object rides on the hand, at rest relative to it (SceneConfig.carry)
            d.qpos[s.object_qpos] = carried_pose(*self.hand_pose(), np.asarray(self.state.weld_relpose), np)
            d.qvel[s.object_qvel] = 0.0
        if self.pin_until_grasp and not bool(self.state.held) and not bool(self.state.released):
            d.qpos[s.object_qpos] = self._pin  # immovable until the grasp (replay assumption)
            d.qvel[s.object_qvel] = 0.0
        self.substeps += 1
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            self.numerical_failure = True
        return events

    def control_step(self, command: Command, n_substeps: int | None = None) -> StepReport:
        n = self.scene.control_period_steps if n_substeps is None else n_substeps
        grasped = released = False
        touch_any = np.zeros(5, dtype=bool)
        ev = None
        s, d = self.scene, self.data
        targets = glove_targets(s, command, np)
        limited = wrist_rate_limited(s)
        start = (d.mocap_pos[s.mocap_id].copy(), d.mocap_quat[s.mocap_id].copy()) if limited else None
        cmd = command
        for k in range(n):
            if self.numerical_failure:
                break
            if limited:  # once the waypoint is the command it stays so (elapsed only grows): no need to ask again
                cmd = period_waypoint(s, *start, command, k, np)
                if np.array_equal(cmd.wrist_pos, command.wrist_pos) and np.array_equal(
                    cmd.wrist_quat, command.wrist_quat
                ):
                    limited = False
            ev = self.substep(cmd, targets)
            grasped |= bool(ev.grasped)
            released |= bool(ev.released)
            touch_any |= np.asarray(ev.touch)
        touch = np.zeros(5, dtype=bool) if ev is None else np.asarray(ev.touch)
        return StepReport(grasped, released, touch, touch_any, self.numerical_failure)

    def goal(self) -> GoalCheck:
        s, d = self.scene, self.data
        pos, quat = self.object_pose()
        v = d.qvel[s.object_qvel]
        geom, dist = self.contacts()
        return check_goal(
            s.task, pos, quat, v[:3], v[3:], bool(self.state.held), bool(object_touches_target(s, geom, dist, np)), np
        )
