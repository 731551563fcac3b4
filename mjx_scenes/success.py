"""Task success as a pure function of the final state (object pose, velocities, contacts).

Same `xp` convention as rules.py: numpy for CPU MuJoCo, jax.numpy inside jit/vmap.
Tolerances live in each task's `Goal` (tasks.py); this module only evaluates them.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .frames import quat_conj, quat_rotate
from .tasks import TABLE_CENTER, TABLE_HALF, TABLE_TOP_Z, TaskSpec

FELL_OFF_DROP = 0.05  # an object this far below the table top has left the table


class GoalCheck(NamedTuple):
    success: Any
    in_position: Any
    orientation_ok: Any
    at_rest: Any
    released: Any
    touching_target: Any
    fell_off: Any
    position_error: Any  # metres, the object's goal centre to the goal (target frame)
    tilt_deg: Any
    offset: Any  # (3,) metres: the object's goal centre minus the goal, target frame (position_error's vector)


def fell_off_table(obj_pos: Any, xp: Any = np) -> Any:
    """Below the table top or outside its footprint."""
    below = obj_pos[..., 2] < TABLE_TOP_Z - FELL_OFF_DROP
    outside = (xp.abs(obj_pos[..., 0] - TABLE_CENTER[0]) > TABLE_HALF[0]) | (
        xp.abs(obj_pos[..., 1] - TABLE_CENTER[1]) > TABLE_HALF[1]
    )
    return below | outside


def goal_origin(task: TaskSpec, obj_quat: Any) -> np.ndarray:
    """Where the object's origin is when its goal centre sits on the goal, at orientation obj_quat."""
    c = np.asarray(task.target_pos) + quat_rotate(np.asarray(task.target_quat), np.asarray(task.goal.pos))
    return c - quat_rotate(np.asarray(obj_quat), np.asarray(task.goal.center))


def check_goal(
    task: TaskSpec,
    obj_pos: Any,
    obj_quat: Any,
    obj_linvel: Any,
    obj_angvel: Any,
    held: Any,
    touching_target: Any,
    xp: Any = np,
) -> GoalCheck:
    """Evaluate the task's goal; every input may carry leading batch axes."""
    g = task.goal
    tgt_pos = xp.asarray(task.target_pos)
    tgt_quat = xp.asarray(task.target_quat)
    center = obj_pos + quat_rotate(obj_quat, xp.broadcast_to(xp.asarray(g.center), obj_quat.shape[:-1] + (3,)), xp)
    rel = quat_rotate(quat_conj(tgt_quat, xp), center - tgt_pos, xp)
    err = rel - xp.asarray(g.pos)
    in_position = xp.all(xp.abs(err) <= xp.asarray(g.pos_tol), axis=-1)
    axis_world = quat_rotate(obj_quat, xp.broadcast_to(xp.asarray(g.axis), obj_quat.shape[:-1] + (3,)), xp)
    cos = axis_world[..., 2]
    if g.axis_either_way:
        cos = xp.abs(cos)
    if g.face_axes:  # the face normal nearest vertical, either way
        ups = [
            quat_rotate(obj_quat, xp.broadcast_to(xp.asarray(a), obj_quat.shape[:-1] + (3,)), xp)[..., 2]
            for a in g.face_axes
        ]
        cos = xp.max(xp.abs(xp.stack(ups, axis=-1)), axis=-1)
    tilt = xp.degrees(xp.arccos(xp.clip(cos, -1.0, 1.0)))
    orientation_ok = (tilt >= g.min_tilt_deg) & (tilt <= g.max_tilt_deg)
    at_rest = (xp.linalg.norm(obj_linvel, axis=-1) <= g.max_lin_speed) & (
        xp.linalg.norm(obj_angvel, axis=-1) <= g.max_ang_speed
    )
    released = ~xp.asarray(held)
    contact_ok = xp.asarray(touching_target) | (not g.need_target_contact)
    fell = fell_off_table(center, xp)
    success = in_position & orientation_ok & at_rest & released & contact_ok & ~fell
    return GoalCheck(
        success,
        in_position,
        orientation_ok,
        at_rest,
        released,
        xp.asarray(touching_target),
        fell,
        xp.linalg.norm(err, axis=-1),
        tilt,
        err,
    )


def failed_tests(task: TaskSpec, check: GoalCheck) -> list[str]:
    """The names of the goal's tests one (unbatched) GoalCheck fails: why an episode that is not a success
    is not one (a "misplaced" object may be in place but tilted, or still rolling)."""
    contact_ok = bool(check.touching_target) or not task.goal.need_target_contact
    tests = (
        ("position", bool(check.in_position)),
        ("orientation", bool(check.orientation_ok)),
        ("at_rest", bool(check.at_rest)),
        ("released", bool(check.released)),
        ("touching_target", contact_ok),
        ("on_table", not bool(check.fell_off)),
    )
    return [name for name, ok in tests if not ok]


def classify_outcome(success: bool, grasped: bool, released: bool, touching: bool, fell: bool, numerical: bool) -> str:
    """One outcome per episode, the same words for replays, reproductions and reports."""
    if numerical:
        return "numerical"
    if success:
        return "success"
    if not grasped:
        return "never_grasped"
    if fell:
        return "fell_off"
    if not released:
        return "never_released"
    if not touching:
        return "dropped"
    return "misplaced"
