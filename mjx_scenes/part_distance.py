"""Signed distances from points to an object's parts (tasks.Part), written once for numpy and jax.numpy.

The geometry fits (record.fit_geometry, record.fit_hand) score kinematic fingertips with these, and the rules
detect a touch within `SceneConfig.touch_distance` with them, in CPU MuJoCo and MJX alike. Why not contact
margins: MJX's sphere-box and sphere-mesh collider reports no distance for a separated pair (1.0 whenever a
face separates them, mujoco/mjx collision_convex.py), and CPU MuJoCo 4.0 ignores geom gaps, so a margin on
the tips made them push the object from `touch_distance` away (measured: a 10 mm sphere with margin = gap =
10 mm, 5 mm above a box, is pushed off it). A distance computed here senses without pushing.

The CPU simulator evaluates the rules every physics step, so the parts are grouped by kind once
(`part_groups`) and each group is one vectorised formula: a few dozen numpy calls per step, not one per part.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import numpy as np

from .frames import quat_normalize, quat_rotate
from .tasks import Part

KINDS = ("sphere", "capsule", "box", "prism")


class PartGroup(NamedTuple):
    """The parts of one kind: points map into each part's frame as `points @ rot[p] - offset[p]`."""

    kind: str
    rot: np.ndarray  # (P, 3, 3): the part's axes in the object frame, as columns
    offset: np.ndarray  # (P, 3): the part's origin, in its own frame
    size: np.ndarray  # (P, 3): the part's sizes, zero-padded


@functools.lru_cache(maxsize=256)
def part_groups(parts: tuple[Part, ...]) -> tuple[PartGroup, ...]:
    """The parts grouped by kind, with their frames precomputed (numpy constants, also under jit)."""
    bad = [p.kind for p in parts if p.kind not in KINDS]
    if bad:
        raise ValueError(f"unknown part kind {bad[0]!r}")
    groups = []
    for kind in KINDS:
        ps = [p for p in parts if p.kind == kind]
        if not ps:
            continue
        rot = np.stack([quat_rotate(quat_normalize(np.asarray(p.quat, float)), np.eye(3)).T for p in ps])  # axes
        offset = np.stack([np.asarray(p.pos, float) @ r for p, r in zip(ps, rot)])
        size = np.array([tuple(p.size) + (0.0,) * (3 - len(p.size)) for p in ps], dtype=float)
        groups.append(PartGroup(kind, rot, offset, size))
    return tuple(groups)


def _norm(v: Any, xp: Any) -> Any:
    return xp.sqrt(xp.sum(v * v, axis=-1))  # np.linalg.norm costs twice as much on these small arrays


def _group_distance(points: Any, g: PartGroup, xp: Any) -> Any:
    """(..., P) signed distances from points (..., 3) in the object frame to each part of one group."""
    local = xp.matmul(points[..., None, None, :], xp.asarray(g.rot))[..., 0, :] - xp.asarray(g.offset)
    s = xp.asarray(g.size)
    if g.kind == "sphere":
        return _norm(local, xp) - s[:, 0]
    if g.kind == "capsule":  # radius, half length along local x
        beyond = xp.maximum(xp.abs(local[..., 0]) - s[:, 1], 0.0)  # past the segment's end, along it
        return xp.sqrt(beyond * beyond + local[..., 1] ** 2 + local[..., 2] ** 2) - s[:, 0]
    if g.kind == "box":  # half sizes
        q = xp.abs(local) - s
        return _norm(xp.maximum(q, 0.0), xp) + xp.minimum(q.max(-1), 0.0)
    # prism: radius, half height along local z, as a cylinder (the builder's PRISM_SIDES-gon has its vertices on
    # the circle and its faces inside it by up to 1 - cos(pi / PRISM_SIDES) of the radius: 0.5 mm on the mug)
    radial = xp.sqrt(local[..., 0] ** 2 + local[..., 1] ** 2) - s[:, 0]
    q = xp.stack([radial, xp.abs(local[..., 2]) - s[:, 1]], -1)
    return _norm(xp.maximum(q, 0.0), xp) + xp.minimum(q.max(-1), 0.0)


def object_distance(points: Any, parts: tuple[Part, ...], xp: Any = np) -> Any:
    """Signed distance from points (..., 3) in the object frame to the nearest of the object's parts."""
    per_group = [_group_distance(points, g, xp).min(-1) for g in part_groups(tuple(parts))]
    out = per_group[0]
    for d in per_group[1:]:
        out = xp.minimum(out, d)
    return out


@functools.lru_cache(maxsize=256)
def bounding_sphere(parts: tuple[Part, ...]) -> tuple[np.ndarray, float]:
    """A sphere (centre in the object frame, radius) that holds every part: about the centre of the parts'
    origins, each part within its own extent (a box's half diagonal, a capsule's radius and half length, a
    prism's radius and half height)."""
    pos = np.array([p.pos for p in parts], dtype=float)
    centre = 0.5 * (pos.min(0) + pos.max(0))
    r = 0.0
    for p, at in zip(parts, pos):
        s = p.size
        ext = {
            "sphere": s[0],
            "capsule": s[0] + s[1],
            "box": float(np.linalg.norm(s[:3])),
            "prism": float(np.hypot(s[0], s[1])),
        }[p.kind]
        r = max(r, float(np.linalg.norm(at - centre)) + float(ext))
    return centre, r
