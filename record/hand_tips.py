"""Our hand's fingertips and body at a recording's rows: the recorded wrist pose and channels through the
hand model's kinematics (no physics). What the VE fits (record.fit_report, fit_geometry, fit_hand) compare
against where the recorded grasps happened."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import mujoco
import numpy as np

from mjx_scenes.frames import quat_conj, quat_rotate
from mjx_scenes.hands import FINGERS, joint_targets
from mjx_scenes.scene import Scene

from .dataset import Demo

# Sample points of the hand's body (every collision geom but the fingertips): a phalanx capsule's two ends and
# its middle, the palm box's mid-plane on a 3 x 3 grid (inset to 80 % of its half sizes). Each point stands for
# a sphere of the geom's radius (the palm's: its half thickness). Sparse by design (54 points for the skeletal
# hand, one forward pass per row): an object part thinner than ~1.5 cm can sit between two palm columns (3.7 cm
# apart) and be read as shallower than it is, so the test errs towards passing a geometry.
CAPSULE_STATIONS = (-1.0, 0.0, 1.0)
PALM_GRID = (-0.8, 0.0, 0.8)


def _body_geoms(scene: Scene) -> tuple[list[int], list[int]]:
    m = scene.model
    tips = {int(t) for t in scene.tip_geoms if t >= 0}
    hand = [g for g in range(m.ngeom) if _on_hand(m, g, scene.hand_body) and m.geom_contype[g] and g not in tips]
    caps = [g for g in hand if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    boxes = [g for g in hand if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
    return caps, boxes


def _on_hand(m: mujoco.MjModel, g: int, hand_body: int) -> bool:
    b = int(m.geom_bodyid[g])
    while b > 0:
        if b == hand_body:
            return True
        b = int(m.body_parentid[b])
    return False


def body_radii(scene: Scene) -> np.ndarray:
    """(P,) the radius of each body sample point of `hand_points_world`."""
    m = scene.model
    caps, boxes = _body_geoms(scene)
    r = [m.geom_size[g][0] for g in caps for _ in CAPSULE_STATIONS]
    r += [m.geom_size[g][2] for g in boxes for _ in PALM_GRID for _ in PALM_GRID]
    return np.asarray(r, dtype=float)


def body_fingers(scene: Scene) -> np.ndarray:
    """(P,) the finger (index into FINGERS) each body sample point of `hand_points_world` is on, -1 for the
    palm: which base a point moves about when that finger's length is scaled."""
    m = scene.model
    caps, boxes = _body_geoms(scene)

    def finger_of(b: int) -> int:
        while b > 0:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or ""
            for k, f in enumerate(FINGERS):
                if name.startswith(f + "_"):
                    return k
            b = int(m.body_parentid[b])
        return -1

    out = [finger_of(int(m.geom_bodyid[g])) for g in caps for _ in CAPSULE_STATIONS]
    return np.asarray(out + [-1] * (len(PALM_GRID) ** 2 * len(boxes)), dtype=int)


def scaled_about(points: np.ndarray, bases: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Points (..., P, 3) moved along their bases' rays (..., P, 3) by `scales` (P,): a finger's phalanges
    lengthened about the base it hinges on (`mjx_scenes.hands.with_lengths`). A missing (inf) point or base
    leaves the point as it is."""
    s = np.asarray(scales, dtype=float)[:, None]
    finite = np.isfinite(points[..., :1]) & np.isfinite(bases[..., :1])
    b = np.where(finite, bases, 0.0)
    return np.where(finite, b + s * (np.where(finite, points, 0.0) - b), points)


def hand_points_world(scene: Scene, demo: Demo, rows: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Our hand at those rows of a demo, in the world: the fingertip sites (len(rows), 5, 3), inf for a
    finger the hand lacks, and the body sample points (len(rows), P, 3) whose radii are `body_radii`."""
    m, d = scene.model, mujoco.MjData(scene.model)
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{f}_tip") for f in FINGERS]
    caps, boxes = _body_geoms(scene)
    geoms = caps + boxes
    tips = np.full((len(rows), len(FINGERS), 3), np.inf)
    gpos = np.zeros((len(rows), len(geoms), 3))
    gmat = np.zeros((len(rows), len(geoms), 3, 3))
    for i, r in enumerate(rows):
        d.qpos[scene.hand_qpos] = np.concatenate([demo.hand_pos[r], demo.hand_quat[r]])
        d.qpos[scene.finger_qpos] = joint_targets(demo.channels[r], scene.cmap)
        mujoco.mj_kinematics(m, d)
        for k, s in enumerate(sites):
            if s >= 0:
                tips[i, k] = d.site_xpos[s]
        gpos[i], gmat[i] = d.geom_xpos[geoms], d.geom_xmat[geoms].reshape(-1, 3, 3)
    return tips, _body_points(m, caps, boxes, gpos, gmat)


def _body_points(
    m: mujoco.MjModel, caps: list[int], boxes: list[int], gpos: np.ndarray, gmat: np.ndarray
) -> np.ndarray:
    """The body sample points (rows, P, 3) from the body geoms' poses (rows, caps + boxes, 3 / 3x3): each
    capsule's CAPSULE_STATIONS along its axis, then each palm box's PALM_GRID on its mid-plane (radii
    `body_radii`). What hand_points_world and wrist_frame_points share."""
    nc = len(caps)
    st = np.asarray(CAPSULE_STATIONS)
    half = m.geom_size[caps, 1] if caps else np.zeros(0)
    cap_pts = gpos[:, :nc, None, :] + st[None, None, :, None] * (gmat[:, :nc, :, 2] * half[None, :, None])[:, :, None]
    grid = np.array([(a, b, 0.0) for a in PALM_GRID for b in PALM_GRID])
    box_local = grid[None] * m.geom_size[boxes][:, None, :] if boxes else np.zeros((0, len(grid), 3))
    box_pts = gpos[:, nc:, None, :] + np.einsum("rgij,gkj->rgki", gmat[:, nc:], box_local)
    return np.concatenate([cap_pts.reshape(len(gpos), -1, 3), box_pts.reshape(len(gpos), -1, 3)], axis=1)


def finger_bases(scene: Scene) -> np.ndarray:
    """(5, 3) each finger's base (its first phalanx's origin) in the wrist's frame, inf for a finger the hand
    lacks: fixed on the palm, so the point a finger's length scales about (`mjx_scenes.hands.with_lengths`)."""
    m, d = scene.model, mujoco.MjData(scene.model)
    d.qpos[scene.hand_qpos] = np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    mujoco.mj_kinematics(m, d)
    out = np.full((len(FINGERS), 3), np.inf)
    for k, f in enumerate(FINGERS):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{f}_1")
        if b >= 0:
            out[k] = d.xpos[b]
    return out


def tips_world(scene: Scene, demo: Demo, rows: Sequence[int]) -> np.ndarray:
    """Our hand's fingertip sites (len(rows), 5, 3) in the world at those rows of a demo: the recorded
    wrist pose and channels through the hand's kinematics; inf for a finger the hand lacks."""
    return hand_points_world(scene, demo, rows)[0]


def wrist_frame_tips(scene: Scene, channels: np.ndarray, open_rad: np.ndarray, closed_rad: np.ndarray) -> np.ndarray:
    """Our fingertip sites (rows, 5, 3) in the wrist's frame for recorded channels (rows, 13), the joints mapped
    with these per-joint open and closed angles (the scene's `cmap` arrays, or a candidate mapping's): the
    kinematics `record fit-hand --mapping` re-runs per candidate. inf for a finger the hand lacks."""
    return wrist_frame_points(scene, channels, open_rad, closed_rad, body=False)[0]


def wrist_frame_points(
    scene: Scene, channels: np.ndarray, open_rad: np.ndarray, closed_rad: np.ndarray, body: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """`wrist_frame_tips` and, with `body`, the hand-body sample points (rows, P, 3) of `hand_points_world` in
    the wrist's frame (radii `body_radii`), from the same kinematics pass: what a body-aware fit-hand scores."""
    m, d = scene.model, mujoco.MjData(scene.model)
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{f}_tip") for f in FINGERS]
    have = [k for k, s in enumerate(sites) if s >= 0]
    ids = [sites[k] for k in have]
    cmap = replace(
        scene.cmap, open_rad=np.asarray(open_rad, dtype=float), closed_rad=np.asarray(closed_rad, dtype=float)
    )
    q = joint_targets(np.asarray(channels, dtype=float), cmap)
    out = np.full((len(q), len(FINGERS), 3), np.inf)
    caps, boxes = _body_geoms(scene) if body else ([], [])
    geoms = caps + boxes
    gpos = np.zeros((len(q), len(geoms), 3))
    gmat = np.zeros((len(q), len(geoms), 3, 3))
    d.qpos[scene.hand_qpos] = np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    for i, row in enumerate(q):
        d.qpos[scene.finger_qpos] = row
        mujoco.mj_kinematics(m, d)
        out[i, have] = d.site_xpos[ids]
        if geoms:
            gpos[i] = d.geom_xpos[geoms]
            gmat[i] = d.geom_xmat[geoms].reshape(-1, 3, 3)
    return (out, _body_points(m, caps, boxes, gpos, gmat)) if body else (out, None)


def in_frame(points: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """World points (..., 3) in the frame (pos, quat); a missing (inf) point stays inf."""
    finite = np.isfinite(points[..., :1])
    local = quat_rotate(quat_conj(np.asarray(quat)), np.where(finite, points, 0.0) - np.asarray(pos))
    return np.where(finite, local, np.inf)
