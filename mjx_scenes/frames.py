"""Frame and quaternion conventions of the whole project (their single owner).

MuJoCo frame: z up, right-handed, metres. Quaternions are w-first (w, x, y, z).
The thesis' Unity data are y-up and left-handed; `unity_*_to_mujoco` convert them
(thesis-system.md §0). Every function takes an array module `xp` (numpy or
jax.numpy) so the same code runs in the CPU recorder and inside `jax.jit`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)


def _one_f64(*arrays: Any) -> bool:
    """Single float64 vectors in numpy: the CPU sim's per-substep case, where numpy's per-call overhead on
    4-element arrays costs more than the arithmetic. Those go through Python floats, the same IEEE double
    operations in the same order, so the results are bit-identical (tests/test_rules.py checks it)."""
    return all(type(a) is np.ndarray and a.ndim == 1 and a.dtype == np.float64 for a in arrays)


def quat_mul(a: Any, b: Any, xp: Any = np) -> Any:
    """Hamilton product a ⊗ b of w-first quaternions (broadcasts over leading axes)."""
    if xp is np and _one_f64(a, b):
        (aw, ax, ay, az), (bw, bx, by, bz) = a.tolist(), b.tolist()
        return np.array(
            [
                aw * bw - ax * bx - ay * by - az * bz,
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
            ]
        )
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return xp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q: Any, xp: Any = np) -> Any:
    """Conjugate (the inverse of a unit quaternion)."""
    return q * xp.asarray([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: Any, xp: Any = np) -> Any:
    return q / xp.linalg.norm(q, axis=-1, keepdims=True)


def cross(a: Any, b: Any, xp: Any = np) -> Any:
    """a x b over the last axis (written out: np.cross costs ~20 us per call on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return xp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def quat_rotate(q: Any, v: Any, xp: Any = np) -> Any:
    """Rotate vector(s) v by unit quaternion(s) q."""
    if xp is np and _one_f64(q, v):
        (w, u0, u1, u2), (v0, v1, v2) = q.tolist(), v.tolist()
        t0, t1, t2 = 2.0 * (u1 * v2 - u2 * v1), 2.0 * (u2 * v0 - u0 * v2), 2.0 * (u0 * v1 - u1 * v0)
        return np.array(
            [
                v0 + w * t0 + (u1 * t2 - u2 * t1),
                v1 + w * t1 + (u2 * t0 - u0 * t2),
                v2 + w * t2 + (u0 * t1 - u1 * t0),
            ]
        )
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * cross(u, v, xp)
    return v + w * t + cross(u, t, xp)


def axis_angle_quat(axis: Any, angle: Any, xp: Any = np) -> Any:
    """Quaternion of a rotation by `angle` (radians) about unit `axis`."""
    axis = xp.asarray(axis)
    half = 0.5 * xp.asarray(angle)
    return xp.concatenate([xp.cos(half)[..., None], xp.sin(half)[..., None] * axis], axis=-1)


def yaw_quat(yaw: Any, xp: Any = np) -> Any:
    """Rotation about world +z by `yaw` radians."""
    yaw = xp.asarray(yaw)
    zeros = xp.zeros_like(yaw)
    return xp.stack([xp.cos(0.5 * yaw), zeros, zeros, xp.sin(0.5 * yaw)], axis=-1)


def quat_angle(q: Any, xp: Any = np) -> Any:
    """Rotation angle (radians, 0..pi) of unit quaternion(s) q."""
    w = xp.clip(xp.abs(q[..., 0]), 0.0, 1.0)
    return 2.0 * xp.arccos(w)


def quat_slerp(a: Any, b: Any, t: Any, xp: Any = np) -> Any:
    """The rotation a fraction t (0..1) of the way from unit quaternion a to b along the short arc, at
    constant angular speed (nlerp where they nearly coincide, where the two agree)."""
    dot = xp.sum(a * b, axis=-1, keepdims=True)
    b = xp.where(dot < 0, -b, b)
    dot = xp.clip(xp.abs(dot), 0.0, 1.0)
    half = xp.arccos(dot)  # half the rotation angle between them
    near = half < 1e-4
    s = xp.sin(xp.where(near, 1.0, half))
    wa = xp.where(near, 1.0 - t, xp.sin((1.0 - t) * half) / s)
    wb = xp.where(near, t, xp.sin(t * half) / s)
    return quat_normalize(wa * a + wb * b, xp)


def quat_mean(qs: np.ndarray) -> np.ndarray:
    """Average rotation of unit quaternions (n, 4) (Markley): principal eigenvector of sum q qᵀ, w >= 0."""
    w, v = np.linalg.eigh(qs.T @ qs)
    q = v[:, np.argmax(w)]
    return q if q[0] >= 0 else -q


# --- Unity (thesis) <-> MuJoCo -------------------------------------------------


def unity_pos_to_mujoco(p: Any, xp: Any = np) -> Any:
    """Unity (x right, y up, z forward) -> MuJoCo (X right, Y forward, Z up): swap y and z."""
    return xp.stack([p[..., 0], p[..., 2], p[..., 1]], axis=-1)


def unity_quat_to_mujoco(q_xyzw: Any, xp: Any = np) -> Any:
    """Unity quaternion (x, y, z, w) -> MuJoCo w-first: (w, -x, -z, -y). Preserves products."""
    x, y, z, w = q_xyzw[..., 0], q_xyzw[..., 1], q_xyzw[..., 2], q_xyzw[..., 3]
    return xp.stack([w, -x, -z, -y], axis=-1)


def mujoco_quat_to_unity(q_wxyz: Any, xp: Any = np) -> Any:
    """Inverse of `unity_quat_to_mujoco`."""
    w, a, b, c = q_wxyz[..., 0], q_wxyz[..., 1], q_wxyz[..., 2], q_wxyz[..., 3]
    return xp.stack([-a, -c, -b, w], axis=-1)


# Wrist rest orientation of the thesis rig: +90 deg about Z (fingers forward, palm down).
HAND_REST_QUAT = (float(np.cos(np.pi / 4)), 0.0, 0.0, float(np.sin(np.pi / 4)))
