"""The per-substep control law shared by CPU MuJoCo and MJX: command -> rules -> actuation.

A `Command` is what the recorder (glove + keyboard) or a policy gives every 0.2 s: a
world wrist pose and 13 glove channels. Everything here is a pure function of arrays
(`xp` = numpy or jax.numpy) and of a `Scene`'s precomputed index arrays.
"""

from __future__ import annotations

import math

from typing import Any, NamedTuple

import numpy as np

from .frames import quat_angle, quat_conj, quat_mul, quat_slerp
from .hands import joint_targets
from .part_distance import bounding_sphere, object_distance
from .rules import GraspState, RuleEvents, mask_touch, pair_touch, update_grasp
from .scene import Scene


class Command(NamedTuple):
    wrist_pos: Any  # (3,) world, metres
    wrist_quat: Any  # (4,) world, w-first
    channels: Any  # (N_CHANNELS,) = (13,) glove values (hands.CHANNEL_NAMES), 0 open .. 1000 closed


def quat_to_yaw_pitch_roll(q: Any, xp: Any = np) -> Any:
    """Intrinsic z-y-x angles (radians) of unit quaternion(s): R = Rz(yaw) Ry(pitch) Rx(roll)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    yaw = xp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    pitch = xp.arcsin(xp.clip(2 * (w * y - z * x), -1.0, 1.0))
    roll = xp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    return xp.stack([yaw, pitch, roll], axis=-1)


def wrist_joint_targets(command: Command, current_angles: Any, xp: Any = np) -> Any:
    """Joints-mode wrist servo targets (x, y, z, yaw, pitch, roll), angles unwrapped near the current ones."""
    ang = quat_to_yaw_pitch_roll(command.wrist_quat, xp)
    ang = current_angles + xp.arctan2(xp.sin(ang - current_angles), xp.cos(ang - current_angles))
    return xp.concatenate([command.wrist_pos, ang], axis=-1)


def tips_in_object_frame(scene: Scene, geom_xpos: Any, body_xpos: Any, body_xmat: Any, xp: Any = np) -> Any:
    """(5, 3) the fingertip spheres' centres in the object's body frame, from a simulator's geom_xpos, xpos and
    xmat (CPU MjData or MJX Data, one forward pass: the same one its contacts come from)."""
    tips = geom_xpos[xp.maximum(xp.asarray(scene.tip_geoms), 0)]
    b = scene.object_body
    return (tips - body_xpos[b]) @ xp.reshape(body_xmat[b], (3, 3))


def fingertip_touch(scene: Scene, contact_geom: Any, contact_dist: Any, xp: Any = np, tips_local: Any = None) -> Any:
    """(5,) bool: fingertips touching the object (the haptic output): a tip sphere overlapping an object geom,
    or, with SceneConfig.touch_distance > 0, its surface within that distance of the object's parts
    (`part_distance`; tips_local from `tips_in_object_frame`), sensed without a contact pushing."""
    touch = pair_touch(contact_geom, contact_dist, scene.tip_geoms, scene.object_geom_mask, 0.0, xp)
    td = scene.config.touch_distance
    if td > 0:
        if tips_local is None:
            raise ValueError("touch_distance > 0 needs the tips in the object frame (tips_in_object_frame)")
        reach = scene.hand.tip_radius + td
        parts = scene.task.object_parts
        if xp is np:  # every tip beyond the parts' bounding sphere: the distances below would give the same
            centre, radius = bounding_sphere(parts)
            d = tips_local - centre
            if float(np.min(np.sum(d * d, axis=-1))) > (radius + reach) ** 2:
                return touch
        near = object_distance(tips_local, parts, xp) <= reach
        touch = touch | (near & (xp.asarray(scene.tip_geoms) >= 0))
    return touch


def object_touches_target(scene: Scene, contact_geom: Any, contact_dist: Any, xp: Any = np) -> Any:
    """Whether the object's geoms and the target's are in contact (overlapping, in both simulators)."""
    return mask_touch(contact_geom, contact_dist, scene.object_geom_mask, scene.target_geom_mask, 0.0, xp)


def wrist_rate_limited(scene: Scene) -> bool:
    """Whether control steps move the wrist target gradually (mocap mode with a finite speed limit, or
    gliding: SceneConfig.wrist_glide); joints mode's wrist servos are compliant already, and infinite
    limits snap."""
    c = scene.config
    finite = not (np.isinf(c.wrist_max_speed) and np.isinf(c.wrist_max_turn_deg))
    return scene.mocap_id >= 0 and (finite or c.wrist_glide)


def period_waypoint(scene: Scene, start_pos: Any, start_quat: Any, command: Command, k: Any, xp: Any = np) -> Command:
    """The wrist target at substep k (0-based) of a control period that started with the target at
    (start_pos, start_quat): gliding (SceneConfig.wrist_glide), the straight line and the short arc to the
    command, a fraction (k + 1) / n of the way, so that it arrives as the period ends; else `wrist_waypoint`
    at the configured speed limits."""
    c, n = scene.config, scene.control_period_steps
    if c.wrist_glide:
        f = (k + 1) / n
        return command._replace(
            wrist_pos=start_pos + f * (command.wrist_pos - start_pos),
            wrist_quat=quat_slerp(start_quat, command.wrist_quat, f, xp),
        )
    dt = float(scene.model.opt.timestep)
    return wrist_waypoint(start_pos, start_quat, command, (k + 1) * dt, c.wrist_max_speed, c.wrist_max_turn_deg, xp)


def wrist_waypoint(
    start_pos: Any,
    start_quat: Any,
    command: Command,
    elapsed: Any,
    max_speed: float,
    max_turn_deg: float,
    xp: Any = np,
) -> Command:
    """The wrist target `elapsed` seconds into a control period: from where the last period left the
    target, straight towards the command at no more than `max_speed` (m/s) and, along the short arc
    (slerp), `max_turn_deg` (deg/s); the command itself once it is reached.

    The thesis set the hand's pose once per 0.2 s iteration (a teleport, harmless with kinematic
    fingers). Here the hand is a body with contacts: a stiff weld snapping to a new target moves it
    at metres per second (10 m/s for a 19 cm step of a policy at the release), which flung thin
    objects (the knife) across the room and drove MJX to non-finite states. The human demos move at
    most about 0.5 m/s and 200 deg/s (99th percentiles of the six shared sets); the evaluator's
    limits are twice that. Infinite limits snap (the recorder's and the demo replays' default)."""
    delta = command.wrist_pos - start_pos
    dist = xp.sqrt(xp.sum(delta * delta))
    f_pos = max_speed * elapsed / xp.maximum(dist, 1e-9)
    pos = xp.where(f_pos >= 1.0, command.wrist_pos, start_pos + xp.minimum(f_pos, 1.0) * delta)  # exact once reached
    angle = quat_angle(quat_mul(quat_conj(start_quat, xp), command.wrist_quat, xp), xp)
    f_rot = math.radians(max_turn_deg) * elapsed / xp.maximum(angle, 1e-9)
    quat = xp.where(
        f_rot >= 1.0, command.wrist_quat, quat_slerp(start_quat, command.wrist_quat, xp.minimum(f_rot, 1.0), xp)
    )
    return command._replace(wrist_pos=pos, wrist_quat=quat)


def glove_targets(scene: Scene, command: Command, xp: Any = np) -> Any:
    """Finger joint angles the glove asks for (constant over a control step, so computed once)."""
    return joint_targets(command.channels, scene.cmap, xp)


# The hand's geom margin while the released object drops clear (clearing_release): a pair's margin is the sum
# of its geoms' and a contact pushes only below it, so with this one the hand's contacts carry no force, in CPU
# MuJoCo and MJX alike. (CPU MuJoCo 4.0 ignores geom gaps.)
NO_FORCE_MARGIN = -1.0  # m


def clearing_release(scene: Scene, state: GraspState, xp: Any = np) -> Any:
    """bool: the object was released at most SceneConfig.release_clear_s ago, and drops clear of the hand."""
    n = int(round(scene.config.release_clear_s / float(scene.model.opt.timestep)))
    return xp.asarray(state.released) & (xp.asarray(state.since_release) <= n)


def hand_geom_margin(scene: Scene, margin: Any, state: GraspState, xp: Any = np) -> Any:
    """The geom margins for the next physics step: the model's (`margin`), the hand's at NO_FORCE_MARGIN while
    `clearing_release`."""
    return xp.where(clearing_release(scene, state, xp) & scene.hand_geom_mask, NO_FORCE_MARGIN, margin)


def rules_step(
    scene: Scene,
    state: GraspState,
    command: Command,
    targets: Any,
    contact_geom: Any,
    contact_dist: Any,
    hand_pose: tuple[Any, Any],
    obj_pose: tuple[Any, Any],
    joint_angles: Any,
    xp: Any = np,
    tips_local: Any = None,
) -> tuple[GraspState, Any, RuleEvents]:
    """Touch detection + the grasp rules; returns the new state and the finger joint targets.

    joint_angles: the finger joints' measured angles (qpos), frozen at the first touch.
    tips_local: `tips_in_object_frame`, needed when SceneConfig.touch_distance > 0.
    """
    # the hand's contacts carry no force while the released object comes clear of it: no touches either
    touch = fingertip_touch(scene, contact_geom, contact_dist, xp, tips_local) & ~clearing_release(scene, state, xp)
    if xp is np and not state.held and not state.released and not touch.any():
        # Nothing can change (no touch, nothing held): the full rules give exactly this.
        return state, targets, RuleEvents(np.bool_(False), np.bool_(False), touch)
    return update_grasp(
        state,
        touch,
        command.channels,
        targets,
        scene.cmap.joint_fingers,
        hand_pose,
        obj_pose,
        scene.rules,
        xp,
        joint_angles,
    )
