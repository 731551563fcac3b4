"""Signed distances from points to an object's parts (tasks.Part), written once for numpy and jax.numpy.

The geometry fits (record.fit_geometry, record.fit_hand) score kinematic fingertips with these, and the rules
detect a touch within `SceneConfig.touch_distance` with them, in CPU MuJoCo and MJX alike. Why not contact
margins: MJX's sphere-box and sphere-mesh collider reports no distance for a separated pair (1.0 whenever a
face separates them, mujoco/mjx collision_convex.py), and CPU MuJoCo 4.0 ignores geom gaps, so a margin on
the tips made them push the object from `touch_distance` away (measured: a 10 mm sphere with margin = gap =
10 mm, 5 mm above a box, is pushed off it). A distance computed here senses without pushing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .frames import quat_conj, quat_rotate
from .tasks import Part


def part_distance(points: Any, part: Part, xp: Any = np) -> Any:
    """Signed distance from points (..., 3) in the object frame to one part (prisms as cylinders: the 20-gon's
    faces lie within 1.2 % of the radius inside the circle, 0.5 mm on the mug)."""
    local = quat_rotate(quat_conj(xp.asarray(part.quat), xp), points - xp.asarray(part.pos), xp)
    s = part.size
    if part.kind == "sphere":
        return xp.linalg.norm(local, axis=-1) - s[0]
    if part.kind == "capsule":
        x = xp.clip(local[..., 0], -s[1], s[1])
        return xp.linalg.norm(local - xp.stack([x, 0 * x, 0 * x], -1), axis=-1) - s[0]
    if part.kind == "box":
        q = xp.abs(local) - xp.asarray(s[:3])
        return xp.linalg.norm(xp.maximum(q, 0.0), axis=-1) + xp.minimum(q.max(-1), 0.0)
    if part.kind == "prism":
        q = xp.stack([xp.linalg.norm(local[..., :2], axis=-1) - s[0], xp.abs(local[..., 2]) - s[1]], -1)
        return xp.linalg.norm(xp.maximum(q, 0.0), axis=-1) + xp.minimum(q.max(-1), 0.0)
    raise ValueError(f"unknown part kind {part.kind!r}")


def object_distance(points: Any, parts: tuple[Part, ...], xp: Any = np) -> Any:
    """Signed distance from points (..., 3) in the object frame to the nearest of the object's parts."""
    return xp.min(xp.stack([part_distance(points, p, xp) for p in parts]), axis=0)
