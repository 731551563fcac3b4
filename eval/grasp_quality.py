"""Grasp quality: force closure and the Ferrari-Canny epsilon, from contacts on an object.

A contact (point p, inward unit normal n) with Coulomb friction mu can push along any force in its
friction cone; the cone is approximated by k edges f_j = n + mu (cos a_j t1 + sin a_j t2) (unit
normal component: the L1 / "sum of normal forces <= 1" model). Each edge gives a primitive wrench
w = (f, lambda (p - c) x f) in the object frame, c the centre of mass and lambda a torque scale
(default 1 / the object's characteristic radius, so forces and torques are comparable). The grasp is
force closure when the origin lies strictly inside the convex hull of all primitive wrenches; the
Ferrari-Canny epsilon (L1) is the distance from the origin to the nearest hull facet (0 when not
force closure), the hull volume a second measure. A wrench set of rank below the dimension has a
flat hull: it is not force closure, and is reported so, never raised. The LP test (a strictly
positive convex combination of the wrenches that sums to zero, on a full-dimensional set) is an
independent cross-check of Qhull.

Planar grasps (2-D contacts, wrenches (fx, fy, tau_z), 2 edges per cone) use the same routines.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

THESIS_MU = 0.5
THESIS_EDGES = 4


@dataclass(frozen=True)
class Closure:
    force_closure: bool
    epsilon: float  # Ferrari-Canny L1: distance from the origin to the nearest facet (0 if not closure)
    volume: float  # hull volume (0 when the set is rank-deficient)
    rank: int  # affine rank of the wrench set
    dim: int
    reason: str  # why not force closure ("" when it is)


def tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to each unit normal (..., 3)."""
    a = np.where(np.abs(n[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    return t1, np.cross(n, t1)


def primitive_wrenches(
    points: np.ndarray,
    normals: np.ndarray,
    com: np.ndarray,
    mu: float = THESIS_MU,
    k: int = THESIS_EDGES,
    torque_scale: float = 1.0,
) -> np.ndarray:
    """Contacts (m, 3) or planar (m, 2) with inward normals -> (m * k, 6) or (m * k, 3) wrenches.
    mu = 0 gives one edge per contact (the normal itself, frictionless)."""
    p, n = np.atleast_2d(np.asarray(points, float)), np.atleast_2d(np.asarray(normals, float))
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    r = p - np.asarray(com, float)
    if p.shape[1] == 2:
        t = np.stack([-n[:, 1], n[:, 0]], -1)
        f = n[:, None] if mu == 0 else np.stack([n + mu * t, n - mu * t], 1)  # (m, e, 2)
        tau = r[:, None, 0] * f[..., 1] - r[:, None, 1] * f[..., 0]
        return np.concatenate([f, torque_scale * tau[..., None]], -1).reshape(-1, 3)
    if mu == 0:
        f = n[:, None]
    else:
        t1, t2 = tangent_basis(n)
        a = 2 * np.pi * np.arange(k) / k
        f = n[:, None] + mu * (np.cos(a)[None, :, None] * t1[:, None] + np.sin(a)[None, :, None] * t2[:, None])
    tau = np.cross(r[:, None], f)
    return np.concatenate([f, torque_scale * tau], -1).reshape(-1, 6)


def affine_rank(w: np.ndarray, tol: float = 1e-9) -> int:
    if len(w) < 2:
        return 0
    x = w - w.mean(0)
    s = np.linalg.svd(x, compute_uv=False)
    return int(np.sum(s > tol * max(1.0, s[0])))


def hull_closure(w: np.ndarray, tol: float = 1e-9) -> Closure:
    """Qhull: the origin strictly inside conv(w), epsilon and volume."""
    from scipy.spatial import ConvexHull
    from scipy.spatial import QhullError

    w = np.atleast_2d(np.asarray(w, float))
    dim = w.shape[1]
    if not np.all(np.isfinite(w)):
        return Closure(False, 0.0, 0.0, 0, dim, "non-finite wrenches")
    rank = affine_rank(w, tol)
    if len(w) < dim + 1 or rank < dim:
        return Closure(False, 0.0, 0.0, rank, dim, f"wrench set of rank {rank} < {dim}: a flat hull")
    try:
        hull = ConvexHull(w)
    except QhullError:
        try:  # near-duplicate wrenches (two contacts a fraction of a mm apart) break Qhull's merging:
            hull = ConvexHull(w, qhull_options="QJ")  # joggle the input, Qhull's remedy for precision errors
        except QhullError as e:
            return Closure(False, 0.0, 0.0, rank, dim, f"qhull: {str(e).splitlines()[0]}")
    # facets: a.x + b <= 0 inside, |a| = 1, so -b is the origin's distance to each facet plane
    dist = -hull.equations[:, -1]
    eps = float(dist.min())
    if eps <= tol:
        return Closure(False, 0.0, float(hull.volume), rank, dim, "the origin is outside or on the hull")
    return Closure(True, eps, float(hull.volume), rank, dim, "")


def lp_closure(w: np.ndarray, tol: float = 1e-9) -> bool:
    """LP cross-check: max t s.t. sum l_i w_i = 0, sum l_i = 1, l_i >= t; closure iff t > 0 on a
    full-dimensional set (then 0 is a strictly positive combination: an interior point)."""
    from scipy.optimize import linprog

    w = np.atleast_2d(np.asarray(w, float))
    m, dim = w.shape
    if m < dim + 1 or affine_rank(w, tol) < dim:
        return False
    # variables (l_1..l_m, t); minimise -t
    c = np.zeros(m + 1)
    c[-1] = -1.0
    a_eq = np.zeros((dim + 1, m + 1))
    a_eq[:dim, :m] = w.T
    a_eq[dim, :m] = 1.0
    b_eq = np.zeros(dim + 1)
    b_eq[dim] = 1.0
    a_ub = np.concatenate([-np.eye(m), np.ones((m, 1))], 1)  # t - l_i <= 0
    res = linprog(
        c, A_ub=a_ub, b_ub=np.zeros(m), A_eq=a_eq, b_eq=b_eq, bounds=[(0, None)] * m + [(None, None)], method="highs"
    )
    return bool(res.status == 0 and -res.fun > tol)


def grasp_closure(
    points: np.ndarray,
    normals: np.ndarray,
    com: np.ndarray,
    mu: float = THESIS_MU,
    k: int = THESIS_EDGES,
    torque_scale: float = 1.0,
) -> Closure:
    if len(np.atleast_2d(points)) == 0 or np.size(points) == 0:
        return Closure(False, 0.0, 0.0, 0, 6, "no contacts")
    return hull_closure(primitive_wrenches(points, normals, com, mu, k, torque_scale))


# --- the thesis' own files (shared/docs/thesis-system.md §2.1.9) ----------------------------------


def read_qhull_input(path: str) -> np.ndarray:
    """A Qhull input file of the thesis' exporter: `6`, the point count, then one point per line
    (the origin first, five 6-D rows per finger). Returns the points (count, 6) as written."""
    from pathlib import Path

    text = Path(path).read_text().split("\n")
    rows = [ln.split() for ln in text if ln.strip()]
    if len(rows) < 2 or len(rows[0]) != 1 or len(rows[1]) != 1:
        raise ValueError(f"{path}: not a Qhull input file (expected a dimension line and a count line)")
    try:
        dim, count = int(rows[0][0]), int(rows[1][0])
    except ValueError:
        raise ValueError(f"{path}: the dimension and count lines must be integers") from None
    pts = rows[2:]
    if len(pts) != count:
        raise ValueError(f"{path}: the count line says {count} points, the file holds {len(pts)}")
    bad = [i + 3 for i, r in enumerate(pts) if len(r) != dim]
    if bad:
        raise ValueError(f"{path}: line {bad[0]} has not {dim} values")
    try:
        return np.array(pts, dtype=float)
    except ValueError as e:
        raise ValueError(f"{path}: a point is not numeric ({e})") from None


def write_qhull_input(path: str, points: np.ndarray) -> None:
    from pathlib import Path

    p = np.atleast_2d(points)
    lines = [str(p.shape[1]), str(len(p))] + [" ".join(f"{v:.6f}" for v in row) for row in p]
    tmp = Path(path).with_name(Path(path).name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


def thesis_finger_rows(normal_local: np.ndarray, d_local: np.ndarray) -> np.ndarray:
    """The thesis exporter's five rows for one finger, flaws included (§2.1.9): the stored normal
    (length 50 in the fingertip's frame) negated, two edges normalize(n + 0.5 t) and their negatives,
    each force times |d| sin(angle(force, d)) with the angle in degrees passed to a radians sine, as
    the torque (parallel to the force)."""
    n = -np.asarray(normal_local, float)
    t1 = np.ones(3) - np.dot(np.ones(3), n) / np.dot(n, n) * n
    t1 = t1 / np.linalg.norm(t1)
    t2 = np.cross(t1, n)
    t2 = t2 / np.linalg.norm(t2)
    e1, e2 = (n + 0.5 * t1), (n + 0.5 * t2)  # a 0.5 tangent on a length-50 normal: half-angle 0.573 deg
    e1, e2 = e1 / np.linalg.norm(e1), e2 / np.linalg.norm(e2)
    forces = np.stack([n, e1, e2, -e1, -e2])
    d = np.asarray(d_local, float)
    cos = forces @ d / (np.linalg.norm(forces, axis=1) * np.linalg.norm(d))
    ang_deg = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    s = np.linalg.norm(d) * np.sin(ang_deg)  # the thesis' unit slip: degrees into a radians sine
    return np.concatenate([forces, forces * s[:, None]], 1)


def thesis_qhull_points(normals_local: list[np.ndarray], ds_local: list[np.ndarray]) -> np.ndarray:
    rows = [np.zeros((1, 6))] + [thesis_finger_rows(n, d) for n, d in zip(normals_local, ds_local)]
    return np.concatenate(rows)


def summarize_closures(results: list[Closure]) -> dict[str, Any]:
    from .metrics import wilson

    n = len(results)
    k = sum(r.force_closure for r in results)
    lo, hi = wilson(k, n)
    eps = [r.epsilon for r in results]
    return dict(
        n=n,
        force_closure=k,
        rate=round(k / max(1, n), 4),
        wilson95=[round(lo, 4), round(hi, 4)],
        mean_epsilon=round(float(np.mean(eps)) if n else 0.0, 5),
        mean_epsilon_closed=round(float(np.mean([r.epsilon for r in results if r.force_closure])) if k else 0.0, 5),
        mean_volume=float(np.mean([r.volume for r in results])) if n else 0.0,
    )
