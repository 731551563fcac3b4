"""The 20-value iteration (13 glove channels, Δp, quaternion) derived from a demo's absolute poses.

Owner of this convention and of its layout (CHANNELS, DELTA_P, QUAT, POSE, N_FEATURES); train/ and
eval/ import them. The channel count is not ours: mjx_scenes.hands.N_CHANNELS owns it, since the
environment (upstream: data flows mjx_scenes -> record -> train -> eval) reads the glove's channels
itself. Two variants:

* "thesis": Δp = p_ref - p_hand in world axes, q = q_hand ⊗ q_ref (thesis-system.md §2.1.5),
  with the reference = the object (its current pose) while reaching and the target's start
  pose after the grasp. Unity's quaternion of a model is its mesh frame, which differs from our
  body frame by a constant rotation per object (`unity_frames`, inferred at import): the thesis
  product uses q_ref ⊗ c_ref so that the thesis' own numbers come back exactly.
* "object": Δp expressed in the reference's frame and the relative rotation q_ref⁻¹ ⊗ q_hand,
  invariant to the object's yaw (for the rotation-tolerance study).

`to_unity` turns a "thesis" iteration back into the thesis' Unity values (§0).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mjx_scenes.frames import IDENTITY_QUAT, mujoco_quat_to_unity, quat_conj, quat_mul, quat_rotate
from mjx_scenes.hands import N_CHANNELS

from .dataset import PHASE_MANIP, Demo

CONVENTIONS = ("thesis", "object")
MANIP_FRAMES = ("hand", "object")

# The 20 values' layout: the one owner (record/, train/ and eval/ import these, never the literals).
# Its first block, the glove's 13 channels, is owned upstream by mjx_scenes.hands.N_CHANNELS (the
# environment's rules and commands read the channels too, and data flows mjx_scenes -> record), and
# re-exported here with the rest of the layout.
CHANNELS = slice(0, N_CHANNELS)
DELTA_P = slice(N_CHANNELS, N_CHANNELS + 3)
QUAT = slice(N_CHANNELS + 3, N_CHANNELS + 7)
POSE = slice(N_CHANNELS, N_CHANNELS + 7)
N_FEATURES = N_CHANNELS + 7
N_POSE = 7  # a pose within POSE: position [0:3], quaternion [3:7] (w-first)


def reference_pose(demo: Demo) -> tuple[np.ndarray, np.ndarray]:
    """Per-row reference: the object's current pose while reaching, the target's start pose after."""
    manip = (demo.phase == PHASE_MANIP)[:, None]
    pos = np.where(manip, demo.target_pos[0], demo.object_pos)
    quat = np.where(manip, demo.target_quat[0], demo.object_quat)
    return pos, quat


def iteration(
    demo: Demo, convention: str = "thesis", unity_frames: dict[str, Any] | None = None, manip_frame: str = "hand"
) -> np.ndarray:
    """(n, 20) iterations of `demo` in our frame (MuJoCo axes, w-first quaternion).

    manip_frame: whose pose the manipulation rows give against the target: the hand's (the
    thesis) or the held object's ("object": a policy then says where the object goes, and a grasp
    that holds it a little elsewhere in the hand than the demonstrator did still places it)."""
    if convention not in CONVENTIONS:
        raise ValueError(f"unknown feature convention {convention!r}; choose one of {', '.join(CONVENTIONS)}")
    if manip_frame not in MANIP_FRAMES:
        raise ValueError(f"unknown manip frame {manip_frame!r}; choose one of {', '.join(MANIP_FRAMES)}")
    p_ref, q_ref = reference_pose(demo)
    frames = unity_frames or {}
    c_obj = np.asarray(frames.get("object", IDENTITY_QUAT), dtype=float)
    c_tgt = np.asarray(frames.get("target", IDENTITY_QUAT), dtype=float)
    manip = (demo.phase == PHASE_MANIP)[:, None]
    c = np.where(manip, c_tgt, c_obj)
    obj = manip & (manip_frame == "object")
    pos, quat = np.where(obj, demo.object_pos, demo.hand_pos), np.where(obj, demo.object_quat, demo.hand_quat)
    return iteration_from_poses(demo.channels, pos, quat, p_ref, q_ref, c, convention)


def iteration_from_poses(
    channels: Any, hand_pos: Any, hand_quat: Any, ref_pos: Any, ref_quat: Any, c_ref: Any, convention: str, xp: Any = np
) -> Any:
    """The iteration of one hand pose against one reference (any leading axes; numpy or jax).

    c_ref: the reference's Unity model frame (identity for the object convention or synthetic data).
    """
    if convention == "thesis":
        dp = ref_pos - hand_pos
        q = quat_mul(hand_quat, quat_mul(ref_quat, c_ref, xp), xp)
    else:
        dp = quat_rotate(quat_conj(ref_quat, xp), ref_pos - hand_pos, xp)
        q = quat_mul(quat_conj(ref_quat, xp), hand_quat, xp)
    return xp.concatenate([channels, dp, q], axis=-1)


def hand_pose_from_iteration(
    it: Any, ref_pos: Any, ref_quat: Any, c_ref: Any, convention: str, xp: Any = np
) -> tuple[Any, Any]:
    """Inverse of `iteration_from_poses` on the pose part: the world wrist pose an iteration asks for
    (the thesis' replay: q_hand = q_rec ⊗ q_ref⁻¹, p_hand = p_ref - Δp). The quaternion is normalised."""
    dp, q = it[..., DELTA_P], it[..., QUAT]
    q = q / xp.maximum(xp.linalg.norm(q, axis=-1, keepdims=True), 1e-9)
    if convention == "thesis":
        return ref_pos - dp, quat_mul(q, quat_conj(quat_mul(ref_quat, c_ref, xp), xp), xp)
    return ref_pos - quat_rotate(ref_quat, dp, xp), quat_mul(ref_quat, q, xp)


def to_unity(it: np.ndarray) -> np.ndarray:
    """A "thesis" iteration (n, 20) in our frame -> the thesis' Unity values (Δp x, y, z; q x, y, z, w)."""
    dp = it[:, DELTA_P][:, [0, 2, 1]]
    q = mujoco_quat_to_unity(it[:, QUAT])
    return np.concatenate([it[:, CHANNELS], dp, q], axis=1)
