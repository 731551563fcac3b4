"""The thesis' grasp, freeze and release rules (thesis-system.md §2.1.2-2.1.4), written once.

Pure functions of arrays with an array-module argument `xp`: the CPU recorder calls
them with numpy on MjData, the MJX evaluator with jax.numpy inside jit/vmap, so the
two cannot drift apart. Finger order everywhere: thumb, index, middle, ring, little.

* touch: a fingertip touches when its tip geom overlaps an object geom (the thesis' 5 mm trigger
  spheres entering the object's collider) or its surface lies within SceneConfig.touch_distance of the
  object's parts (control.fingertip_touch, by distance: the reconstructed hand's few mm of error).
* grasp: the first time sum(weight of touching tips) >= 6 (thumb 5, others 1), while
  nothing is held and nothing was released (no re-grasp, §2.1.4).
* freeze: while held, a finger whose tip touches keeps the joint angles it had when it
  first touched (latched until release); the others follow the glove. In Unity the
  fingers were kinematic, so "its last rotations" were the glove's; here a finger stopped
  by the object is short of the glove's angle, and holding the measured angle (not the
  glove's) keeps it from squeezing the welded object and flicking it at the release.
* grip reference S0 = the channel sum of the frozen fingers, taken at the grasp and
  again whenever another finger freezes (the thesis re-computes it on contact changes),
  and while held it follows that sum up (`GraspRules.grip_ref_tracks_peak`): the grip
  tightened after the grasp counts, the upper bound of Unity's re-takes at contact changes
  that the recordings fit (why: below).
* release: when the frozen fingers' channel sum drops more than 1000 below S0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .frames import IDENTITY_QUAT, quat_conj, quat_mul, quat_rotate
from .hands import N_CHANNELS

# The glove channels summed per touching finger by SumSensors() (§2.1.4).
FINGER_SENSOR_CHANNELS: tuple[tuple[int, ...], ...] = ((0, 1, 10), (2, 3), (4, 5), (6, 7), (8, 9))


def _finger_channel_matrix() -> np.ndarray:
    m = np.zeros((5, N_CHANNELS))
    for f, chans in enumerate(FINGER_SENSOR_CHANNELS):
        m[f, list(chans)] = 1.0
    return m


FINGER_CHANNEL_MATRIX = _finger_channel_matrix()


@dataclass(frozen=True)
class GraspRules:
    finger_weights: tuple[float, ...] = (5.0, 1.0, 1.0, 1.0, 1.0)
    grasp_threshold: float = 6.0
    release_drop: float = 1000.0  # the thesis' openTreshold
    # S0 follows the frozen fingers' sum up while held, so the release is judged against the tightest grip
    # since the grasp (or the last freeze), not the grip at the grasp row. Why: in Unity S0 was re-taken at
    # every contact change, and the recordings show it was re-taken after the grasp. A recording runs until
    # the person quits, once the object has let go. Summing all five fingers' channels over the 2,579 grasped
    # demos of the shared sets, the rule releases in 2,339 against the sum at the grasp row (mugPlace: 43 of
    # 200) and in 2,567 against its peak since the grasp (mugPlace 191), a median 4-5 rows (~0.9 s) before the
    # recording stops in every set (p90 5-9 rows). `benchmarks/release_reference.py`, results in
    # benchmarks/results/release_reference.json.
    grip_ref_tracks_peak: bool = True


class GraspState(NamedTuple):
    """Per-environment rule state; a pytree, so it batches under vmap."""

    held: Any  # bool
    released: Any  # bool: released once, no re-grasp
    frozen: Any  # (5,) bool
    grip_ref: Any  # S0
    frozen_targets: Any  # (n_finger_joints,) radians
    weld_relpose: Any  # (7,) object pose in the hand frame at the grasp: pos, quat
    # rule evaluations (substeps) since the release, the release's own counted: 0 until it fires. The released
    # object drops clear of the hand for SceneConfig.release_clear_s by it (control.clearing_release).
    since_release: Any  # int


class RuleEvents(NamedTuple):
    grasped: Any  # bool: the grasp fired this step
    released: Any  # bool: the release fired this step
    touch: Any  # (5,) bool: haptic output (which fingertips touch the object)


def first_step(flags: Any) -> Any:
    """The index of the first True along the last axis (the step the grasp or the release first fired),
    -1 where there is none; an int for one sequence (list or 1-D array), an array for (..., T)."""
    f = np.asarray(flags, dtype=bool)
    if f.shape[-1:] == (0,):
        return -1 if f.ndim == 1 else np.full(f.shape[:-1], -1)
    out = np.where(f.any(-1), f.argmax(-1), -1)
    return int(out) if f.ndim == 1 else out


def initial_grasp_state(n_joints: int, xp: Any = np) -> GraspState:
    return GraspState(
        held=xp.asarray(False),
        released=xp.asarray(False),
        frozen=xp.zeros(5, dtype=bool),
        grip_ref=xp.asarray(0.0),
        frozen_targets=xp.zeros(n_joints),
        weld_relpose=xp.asarray((0.0, 0.0, 0.0) + IDENTITY_QUAT),
        since_release=xp.asarray(0, dtype=xp.int32),
    )


def fewest_grasp_channels(rules: GraspRules = GraspRules()) -> int:
    """The fewest glove channels SumSensors() can sum over a grasp: the smallest set of touching fingers
    whose weight fires the grasp (thumb 5 + one finger 1 = 6: its 3 channels and a finger's 2)."""
    n = len(FINGER_SENSOR_CHANNELS)
    best = sum(len(c) for c in FINGER_SENSOR_CHANNELS)
    for mask in range(1, 2**n):
        fingers = [f for f in range(n) if mask >> f & 1]
        if sum(rules.finger_weights[f] for f in fingers) >= rules.grasp_threshold:
            best = min(best, sum(len(FINGER_SENSOR_CHANNELS[f]) for f in fingers))
    return best


def letting_go_channels(grip: Any, open_channels: Any, rules: GraspRules = GraspRules(), xp: Any = np) -> Any:
    """The channels a hand that has decided to let go commands: its most open ones, and lower still where the
    grip was too light for them to end 1000 below it. Why: the release rule wants the frozen fingers'
    sum `release_drop` below the grip reference S0 (`grip` when the channels held it since the grasp, as
    the grounded loop's do), and a grasp can fire with that sum under 1000 (a
    light pinch: 991 on a hammer, measured), which no channel in 0..1000 reaches; the real gloves went
    below 0 (calibrated values down to -214 in the thesis' mugPlace), an open hand past its calibration.
    Each channel ends at least release_drop / fewest_grasp_channels + 1 below the grip, so whatever
    fingers froze the sum drops past the rule. The hand's joints clamp at open (0) either way."""
    step = rules.release_drop / fewest_grasp_channels(rules) + 1.0
    return xp.minimum(xp.asarray(open_channels), xp.asarray(grip) - step)


def touch_weight(touch: Any, rules: GraspRules = GraspRules(), xp: Any = np) -> Any:
    return xp.sum(xp.where(touch, xp.asarray(rules.finger_weights), 0.0), axis=-1)


def sum_sensors(channels: Any, fingers: Any, xp: Any = np) -> Any:
    """SumSensors(): channel sum over the given fingers (bool (..., 5))."""
    per_finger = xp.asarray(channels) @ xp.asarray(FINGER_CHANNEL_MATRIX.T)
    return xp.sum(xp.where(fingers, per_finger, 0.0), axis=-1)


def held_grip_ref(grip_ref: Any, s_now: Any, rules: GraspRules = GraspRules(), xp: Any = np) -> Any:
    """S0 one evaluation later while held, no finger newly frozen: it follows the frozen fingers' sum up under
    `rules.grip_ref_tracks_peak`, else it stays."""
    return xp.maximum(grip_ref, s_now) if rules.grip_ref_tracks_peak else grip_ref


def release_due(s_now: Any, grip_ref: Any, rules: GraspRules = GraspRules()) -> Any:
    """The thesis' release test: the frozen fingers' sum more than `release_drop` below S0."""
    return s_now < grip_ref - rules.release_drop


def first_release_row(sums: Any, grasp_row: int, rules: GraspRules = GraspRules()) -> int:
    """The first row at or after `grasp_row` at which the release rule holds for a series of the frozen fingers'
    channel sums (one finger set throughout: S0 is taken at the grasp row); -1 if never. The rows go through
    `update_grasp`'s own two steps (`held_grip_ref`, then `release_due`), so labels and the VE cannot differ."""
    s = np.asarray(sums, dtype=float)
    if not 0 <= grasp_row < len(s):
        return -1
    ref = s[grasp_row]
    for r in range(grasp_row + 1, len(s)):  # a grasp never releases on its own row
        ref = held_grip_ref(ref, s[r], rules)
        if release_due(s[r], ref, rules):
            return r
    return -1


def pair_touch(contact_geom: Any, contact_dist: Any, geoms_a: Any, mask_b: Any, max_dist: float, xp: Any = np) -> Any:
    """For each geom id in `geoms_a` (k,), whether a contact joins it to a geom in `mask_b`.

    contact_geom (n, 2) and contact_dist (n,) are CPU MjData's first ncon contacts or MJX's
    fixed contact slots (an inactive slot has a large distance). Ids < 0 never touch.
    """
    g1, g2 = contact_geom[:, 0], contact_geom[:, 1]
    mask_b = xp.asarray(mask_b)
    close = contact_dist < max_dist
    a = xp.asarray(geoms_a)[None, :]
    hit = ((g1[:, None] == a) & mask_b[g2][:, None]) | ((g2[:, None] == a) & mask_b[g1][:, None])
    return xp.any(hit & close[:, None], axis=0) & (xp.asarray(geoms_a) >= 0)


def mask_touch(contact_geom: Any, contact_dist: Any, mask_a: Any, mask_b: Any, max_dist: float, xp: Any = np) -> Any:
    """Whether any contact joins a geom of `mask_a` to a geom of `mask_b`."""
    g1, g2 = contact_geom[:, 0], contact_geom[:, 1]
    mask_a, mask_b = xp.asarray(mask_a), xp.asarray(mask_b)
    hit = (mask_a[g1] & mask_b[g2]) | (mask_a[g2] & mask_b[g1])
    return xp.any(hit & (contact_dist < max_dist))


def weld_relpose(hand_pos: Any, hand_quat: Any, obj_pos: Any, obj_quat: Any, xp: Any = np) -> Any:
    """The grasp weld's relpose (hand = body1): object position and orientation in the hand frame."""
    qi = quat_conj(hand_quat, xp)
    return xp.concatenate([quat_rotate(qi, obj_pos - hand_pos, xp), quat_mul(qi, obj_quat, xp)], axis=-1)


def carried_pose(hand_pos: Any, hand_quat: Any, relpose: Any, xp: Any = np) -> Any:
    """The held object's pose (7,: pos, quat) for a hand pose: `weld_relpose`'s inverse. A kinematic carry
    (builder.SceneConfig.carry) puts the object there every substep, as Unity's parented object was."""
    return xp.concatenate(
        [hand_pos + quat_rotate(hand_quat, relpose[..., :3], xp), quat_mul(hand_quat, relpose[..., 3:], xp)], axis=-1
    )


def update_grasp(
    state: GraspState,
    touch: Any,
    channels: Any,
    targets: Any,
    joint_fingers: Any,
    hand_pose: tuple[Any, Any],
    obj_pose: tuple[Any, Any],
    rules: GraspRules = GraspRules(),
    xp: Any = np,
    joint_angles: Any = None,
) -> tuple[GraspState, Any, RuleEvents]:
    """One evaluation of the rules; returns the new state and the finger joint targets to apply.

    touch (5,) bool; channels (N_CHANNELS,); targets (n_joints,) = the glove's joint angles now;
    joint_fingers (n_joints,) finger index of each joint; joint_angles (n_joints,) = the
    measured finger angles, frozen at the first touch (None: freeze the glove's targets).
    """
    held, released = state.held, state.released
    grasp_now = ~held & ~released & (touch_weight(touch, rules, xp) >= rules.grasp_threshold)
    held1 = held | grasp_now
    frozen1 = (state.frozen | touch) & held1
    newly = frozen1 & ~state.frozen
    jf = xp.asarray(joint_fingers)
    freeze_at = targets if joint_angles is None else joint_angles
    frozen_targets = xp.where(newly[jf], freeze_at, state.frozen_targets)
    s_now = sum_sensors(channels, frozen1, xp)
    kept = held_grip_ref(state.grip_ref, s_now, rules, xp)
    grip_ref = xp.where(grasp_now | (held & xp.any(newly)), s_now, kept)
    release_now = held1 & ~grasp_now & release_due(s_now, grip_ref, rules)
    held2 = held1 & ~release_now
    frozen2 = frozen1 & held2
    if xp is np and not grasp_now:  # the CPU sim's every substep: the where below would keep the old relpose
        relpose = state.weld_relpose
    else:
        relpose = xp.where(
            grasp_now, weld_relpose(hand_pose[0], hand_pose[1], obj_pose[0], obj_pose[1], xp), state.weld_relpose
        )
    released2 = released | release_now
    since = xp.where(released2, xp.asarray(state.since_release) + 1, 0).astype(np.int32)
    new_state = GraspState(held2, released2, frozen2, grip_ref, frozen_targets, relpose, since)
    finger_targets = xp.where(frozen2[jf], frozen_targets, targets)
    return new_state, finger_targets, RuleEvents(grasp_now, release_now, touch)
