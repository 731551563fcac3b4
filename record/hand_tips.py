"""Our hand's fingertips at a recording's rows: the recorded wrist pose and channels through the hand
model's kinematics (no physics). What the VE fits (record.fit_report, fit_geometry, fit_hand) compare
against where the recorded grasps happened."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from mjx_scenes.frames import quat_conj, quat_rotate
from mjx_scenes.hands import FINGERS, joint_targets
from mjx_scenes.scene import Scene

from .dataset import Demo


def tips_world(scene: Scene, demo: Demo, rows: Sequence[int]) -> np.ndarray:
    """Our hand's fingertip sites (len(rows), 5, 3) in the world at those rows of a demo: the recorded
    wrist pose and channels through the hand's kinematics; inf for a finger the hand lacks."""
    m, d = scene.model, mujoco.MjData(scene.model)
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{f}_tip") for f in FINGERS]
    out = np.full((len(rows), len(FINGERS), 3), np.inf)
    for i, r in enumerate(rows):
        d.qpos[scene.hand_qpos] = np.concatenate([demo.hand_pos[r], demo.hand_quat[r]])
        d.qpos[scene.finger_qpos] = joint_targets(demo.channels[r], scene.cmap)
        mujoco.mj_kinematics(m, d)
        for k, s in enumerate(sites):
            if s >= 0:
                out[i, k] = d.site_xpos[s]
    return out


def in_frame(points: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """World points (..., 3) in the frame (pos, quat); a missing (inf) point stays inf."""
    finite = np.isfinite(points[..., :1])
    local = quat_rotate(quat_conj(np.asarray(quat)), np.where(finite, points, 0.0) - np.asarray(pos))
    return np.where(finite, local, np.inf)
