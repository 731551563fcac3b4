"""The three hand models and their glove-channel -> joint-angle mappings.

All hands share one layout in the hand (wrist) frame, MuJoCo axes: fingers along +X,
thumb on the +Y side, palm facing -Z; flexion is a hinge about a bone's local +Y
(positive curls towards the palm), abduction a hinge about local +Z.

* `skeletal`: the thesis rig (thesis-system.md §3.3 offsets, §2.6 angles). Its
  Unity Euler(x, y, z) per bone (applied z, then x, then y) becomes the hinge chain
  Z(-y), X(-x), Y(-z) (§0). 20 hinges; PIP and DIP share a channel (DIP = 0.55 PIP).
* `icub`: 19 hinges (thumb 4 segments), the §2.7 couplings, iCub link lengths.
* `vizzy`: 12 hinges on 4 fingers (no little finger), driven by 3 motor values (§2.7):
  T = mean(ch 0, 1, 10), I = mean(ch 2, 3), M = mean(ch 4, 5, 6, 7), recorded as Unity did, T in
  column 0, I in column 1 and M in columns 2-12 (`recorded_channels`); its joints read those columns.

Channel values are 0 = open .. 1000 = closed. The thesis mapped them linearly and
unclamped (30 % of its recorded values fall outside 0..1000); here they are clamped
to 0..1000 by default, which equals clamping each joint to its range.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Union

import numpy as np

from .frames import axis_angle_quat, quat_mul, quat_rotate, unity_pos_to_mujoco

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
# The glove's 13 channels: their one owner. They live here, upstream of record/, because the
# environment itself reads them (the channel -> joint maps below, the rules' sensor sums, the
# command's channel vector); record/iteration.py builds the 20-value iteration layout on N_CHANNELS.
CHANNEL_NAMES: tuple[str, ...] = (
    "thumb_ph2",
    "thumb_ph1",
    "index_ph2",
    "index_ph1",
    "middle_ph2",
    "middle_ph1",
    "ring_ph2",
    "ring_ph1",
    "little_ph2",
    "little_ph1",
    "palm_arch",
    "thumb_abduction",
    "finger_abduction_mean",
)
N_CHANNELS = len(CHANNEL_NAMES)
CHANNEL_CLOSED = 1000.0

_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class JointMap:
    """One hinge: angle = open_deg + (closed_deg - open_deg) * mean(channels) / 1000."""

    name: str
    axis: tuple[float, float, float]
    channels: tuple[int, ...]
    open_deg: float
    closed_deg: float


@dataclass(frozen=True)
class FixedRot:
    """A constant rotation inside a bone's chain (a new body if joints precede it)."""

    quat: tuple[float, float, float, float]


Segment = Union[JointMap, FixedRot]


@dataclass(frozen=True)
class Bone:
    """A phalanx: placed at `pos` in its parent's frame, then rotated by `segments`."""

    name: str
    parent: str | None  # None = the hand root
    pos: tuple[float, float, float]
    segments: tuple[Segment, ...]
    length: float  # capsule along local +X; 0 = no geometry
    finger: int


@dataclass(frozen=True)
class HandSpec:
    name: str
    bones: tuple[Bone, ...]
    tips: tuple[tuple[int, str, tuple[float, float, float]], ...]  # (finger, bone, offset)
    palm_pos: tuple[float, float, float]
    palm_half: tuple[float, float, float]
    capsule_radius: float
    tip_radius: float
    finger_kp: float  # N m / rad, position servo per joint
    mass_palm: float = 0.4
    palm_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # the palm box's turn on the wrist (`turned`)
    # How a recording with this hand stores the glove: None = the 13 calibrated channels as they are;
    # otherwise motor composites, each the mean of some glove channels, written to the columns in
    # `composite_columns` (Vizzy, §2.7: Unity wrote T, I and M, M in columns 2-12). The hand's own
    # JointMaps read that recorded layout, so a thesis file and a live recording drive it alike.
    composites: tuple[tuple[int, ...], ...] | None = None
    composite_columns: tuple[tuple[int, ...], ...] | None = None

    @property
    def joints(self) -> tuple[JointMap, ...]:
        return tuple(s for b in self.bones for s in b.segments if isinstance(s, JointMap))

    @property
    def joint_fingers(self) -> np.ndarray:
        """Finger index (0..4) of each joint, in `joints` order."""
        return np.array([b.finger for b in self.bones for s in b.segments if isinstance(s, JointMap)], dtype=np.int32)

    @property
    def finger_present(self) -> np.ndarray:
        present = np.zeros(len(FINGERS), dtype=bool)
        present[[f for f, _, _ in self.tips]] = True
        return present


@dataclass(frozen=True)
class ChannelMap:
    """Linear map from 13 channels to joint angles (radians), as arrays."""

    weights: np.ndarray  # (n_joints, 13), rows average the joint's channels
    open_rad: np.ndarray  # (n_joints,)
    closed_rad: np.ndarray  # (n_joints,)
    joint_fingers: np.ndarray = field(repr=False)  # (n_joints,)

    @property
    def lower(self) -> np.ndarray:
        return np.minimum(self.open_rad, self.closed_rad)

    @property
    def upper(self) -> np.ndarray:
        return np.maximum(self.open_rad, self.closed_rad)


def channel_map(hand: HandSpec) -> ChannelMap:
    joints = hand.joints
    w = np.zeros((len(joints), N_CHANNELS))
    for i, j in enumerate(joints):
        w[i, list(j.channels)] = 1.0 / len(j.channels)
    return ChannelMap(
        weights=w,
        open_rad=np.deg2rad([j.open_deg for j in joints]),
        closed_rad=np.deg2rad([j.closed_deg for j in joints]),
        joint_fingers=hand.joint_fingers,
    )


def recorded_channels(hand: HandSpec, glove: np.ndarray) -> np.ndarray:
    """The 13 values a recording with `hand` stores for the glove's calibrated channels (..., 13):
    the channels themselves, or the hand's motor composites in their columns (Vizzy)."""
    if hand.composites is None:
        return glove
    g = np.asarray(glove, dtype=float)
    out = np.zeros_like(g)
    for chans, cols in zip(hand.composites, hand.composite_columns):
        out[..., list(cols)] = g[..., list(chans)].mean(-1, keepdims=True)
    return out


def joint_targets(channels: Any, cmap: ChannelMap, xp: Any = np, clamp: bool = True) -> Any:
    """Joint angles (radians) for channel vector(s) (..., 13); pure, jit-able.

    clamp=True limits the closure to 0..1000 (= the joint ranges of the MJCF);
    clamp=False extrapolates like the thesis did.
    """
    closure = xp.asarray(channels) @ xp.asarray(cmap.weights.T) / CHANNEL_CLOSED
    if clamp:
        closure = xp.clip(closure, 0.0, 1.0)
    lo, hi = xp.asarray(cmap.open_rad), xp.asarray(cmap.closed_rad)
    return lo + (hi - lo) * closure


# --- helpers to write the tables in the thesis' own (Unity) terms ---------------


def _unity_euler(prefix: str, x: Any = 0.0, y: Any = 0.0, z: Any = 0.0) -> tuple[Segment, ...]:
    """Unity local Euler(x, y, z) (z applied first, then x, then y) as MuJoCo segments.

    Each of x, y, z is a constant (degrees) or (open_deg, closed_deg, channels).
    Unity +x -> MuJoCo +X with angle -a; +y -> +Z with -b; +z -> +Y with -c (§0);
    q = qy qx qz is intrinsic, so the chain runs y, x, z from the parent.
    """
    out: list[Segment] = []
    for tag, value, axis in (("abd", y, _Z), ("rot", x, _X), ("flex", z, _Y)):
        if isinstance(value, tuple):
            lo, hi, ch = value
            out.append(JointMap(f"{prefix}_{tag}", axis, tuple(np.atleast_1d(ch).tolist()), -lo, -hi))
        elif value != 0.0:
            q = axis_angle_quat(np.array(axis), np.deg2rad(-value))
            out.append(FixedRot(tuple(float(v) for v in q)))
    return tuple(out)


def _u(p: tuple[float, float, float]) -> tuple[float, float, float]:
    return tuple(float(v) for v in unity_pos_to_mujoco(np.asarray(p, dtype=float)))


def skeletal_rig() -> HandSpec:
    """The thesis rig as §3.3 and §2.6 have it, before the 23rd session's offset on the wrist
    (SKELETAL_WRIST_OFFSET)."""
    # §3.3: base offsets in hand_r, proximal / middle lengths, distal -> tip offsets (Unity).
    table = {
        "thumb": ((0.04762, -0.02375, 0.02538), 0.0387, 0.04062, (0.03, -0.005, 0.0)),
        "index": ((0.1207, -0.01764, 0.02109), 0.04288, 0.03394, (0.03, -0.005, 0.0)),
        "middle": ((0.1224, -0.01294, -0.00571), 0.04641, 0.03649, (0.0305, -0.0068, 0.0011)),
        "ring": ((0.1150, -0.01754, -0.02847), 0.04430, 0.03477, (0.03, -0.005, 0.0)),
        "little": ((0.1014, -0.02263, -0.04643), 0.03571, 0.02985, (0.03, -0.005, 0.0)),
    }
    # §2.6 (degrees, Unity Euler), channels in brackets.
    first = {
        "thumb": dict(x=(40.0, 95.0, 11), y=(-90.0, -80.0, 11), z=(-60.0, -100.0, 10)),
        "index": dict(x=15.0, y=(-10.0, 0.0, 12), z=(0.0, -70.0, 3)),
        "middle": dict(z=(0.0, -70.0, 5)),
        "ring": dict(y=(20.0, -5.0, 12), z=(0.0, -70.0, 7)),
        "little": dict(y=(25.0, 5.0, 12), z=(0.0, -70.0, 9)),
    }
    rest = {  # (PIP, DIP) closed angles and their shared channel
        "thumb": ((10.0, -70.0, 1), (15.0, -50.0, 0)),
        "index": ((0.0, -100.0, 2), (0.0, -55.0, 2)),
        "middle": ((0.0, -100.0, 4), (0.0, -55.0, 4)),
        "ring": ((0.0, -100.0, 6), (0.0, -55.0, 6)),
        "little": ((0.0, -100.0, 8), (0.0, -55.0, 8)),
    }
    bones: list[Bone] = []
    tips = []
    for f, name in enumerate(FINGERS):
        base, l1, l2, tip = table[name]
        (pip, dip) = rest[name]
        segs = _unity_euler(f"{name}_1", **first[name])
        bones.append(Bone(f"{name}_1", None, _u(base), segs, l1, f))
        bones.append(Bone(f"{name}_2", f"{name}_1", (l1, 0.0, 0.0), _unity_euler(f"{name}_2", z=pip), l2, f))
        tip_mj = _u(tip)
        bones.append(
            Bone(f"{name}_3", f"{name}_2", (l2, 0.0, 0.0), _unity_euler(f"{name}_3", z=dip), 0.6 * tip_mj[0], f)
        )
        tips.append((f, f"{name}_3", tip_mj))
    return HandSpec(
        name="skeletal",
        bones=tuple(bones),
        tips=tuple(tips),
        palm_pos=_u((0.0682, -0.0133, -0.0056)),
        palm_half=(0.0464, 0.0294, 0.005),  # §3.4 box 0.0928 x 0.010 x 0.0588 (Unity x, y, z)
        capsule_radius=0.008,  # the rig's 5 mm capsules plus its 10 mm joint spheres, merged
        tip_radius=0.008,
        finger_kp=1.0,
    )


def _hinge(name: str, axis: tuple[float, float, float], ch: Any, open_deg: float, closed_deg: float) -> JointMap:
    return JointMap(name, axis, tuple(np.atleast_1d(ch).tolist()), open_deg, closed_deg)


def _robot_finger(
    name: str,
    f: int,
    base: tuple[float, float, float],
    lengths: tuple[float, ...],
    first: tuple[Segment, ...],
    rest: tuple[tuple[Any, float, float], ...],
    pre: tuple[Segment, ...] = (),
) -> list[Bone]:
    bones = [Bone(f"{name}_1", None, base, pre + first, lengths[0], f)]
    for k, (ch, lo, hi) in enumerate(rest, start=2):
        bones.append(
            Bone(
                f"{name}_{k}",
                f"{name}_{k - 1}",
                (lengths[k - 2], 0.0, 0.0),
                (_hinge(f"{name}_{k}_flex", _Y, ch, lo, hi),),
                lengths[k - 1],
                f,
            )
        )
    return bones


def _thumb_pre(yaw_deg: float, roll_deg: float) -> tuple[Segment, ...]:
    q = quat_mul(
        axis_angle_quat(np.array(_Z), np.deg2rad(yaw_deg)), axis_angle_quat(np.array(_X), np.deg2rad(roll_deg))
    )
    return (FixedRot(tuple(float(v) for v in q)),)


def on_wrist(hand: HandSpec, offset: tuple[float, float, float]) -> HandSpec:
    """The hand moved rigidly by `offset` (m) in the wrist's frame: the palm and every finger base."""
    o = np.asarray(offset, dtype=float)
    bones = tuple(
        replace(b, pos=tuple(float(v) for v in np.add(b.pos, o))) if b.parent is None else b for b in hand.bones
    )
    return replace(hand, bones=bones, palm_pos=tuple(float(v) for v in np.add(hand.palm_pos, o)))


def with_lengths(hand: HandSpec, scales: tuple[float, ...]) -> HandSpec:
    """The hand with each finger's phalanges (and its tip offset) scaled by `scales` (one per finger, FINGERS
    order), the finger bases where they were: what `record fit-hand --lengths` searches. For fixed joint
    angles a finger's tip and phalanges then move about its base by exactly that factor."""
    s = tuple(float(v) for v in scales)
    if len(s) != len(FINGERS):
        raise ValueError(f"with_lengths: {len(s)} scales for {len(FINGERS)} fingers")
    bones = tuple(
        replace(
            b,
            pos=b.pos if b.parent is None else tuple(v * s[b.finger] for v in b.pos),
            length=b.length * s[b.finger],
        )
        for b in hand.bones
    )
    tips = tuple((f, bone, tuple(v * s[f] for v in off)) for f, bone, off in hand.tips)
    return replace(hand, bones=bones, tips=tips)


def with_closure_scales(hand: HandSpec, scales: tuple[float, ...]) -> HandSpec:
    """The hand with every glove-driven joint of finger f closing k_f times as far (one factor per finger,
    FINGERS order): a joint's angle then runs open_deg -> open_deg + k (closed_deg - open_deg) over its
    channels' 0 -> 1000, the mapping's per-finger gain. What benchmarks/finger_closure_scan.py searches."""
    if len(scales) != len(FINGERS):
        raise ValueError(f"with_closure_scales: {len(scales)} scales for {len(FINGERS)} fingers")
    return with_closure_map(hand, scales, (0.0,) * len(FINGERS))


def with_closure_map(hand: HandSpec, gains: tuple[float, ...], offsets: tuple[float, ...]) -> HandSpec:
    """The hand with finger f's channel mapping given a gain k_f and an offset b_f (FINGERS order): each of its
    glove-driven joints then reads the closure b + k c (c = its channels / 1000, clamped to 0..1 as before), i.e.
    its angle runs open + b (closed - open) -> open + (b + k) (closed - open). What `record fit-hand --mapping`
    searches: the thesis rig's channel calibration, per finger, as the data say it was."""
    k, b = tuple(float(v) for v in gains), tuple(float(v) for v in offsets)
    if len(k) != len(FINGERS) or len(b) != len(FINGERS):
        raise ValueError(f"with_closure_map: {len(k)} gains and {len(b)} offsets for {len(FINGERS)} fingers")

    def seg(x: Segment, f: int) -> Segment:
        if isinstance(x, JointMap) and (k[f] != 1.0 or b[f] != 0.0):  # (1, 0) keeps the table's angles to the bit
            span = x.closed_deg - x.open_deg
            return replace(x, open_deg=x.open_deg + b[f] * span, closed_deg=x.open_deg + (b[f] + k[f]) * span)
        return x

    bones = tuple(replace(b_, segments=tuple(seg(x, b_.finger) for x in b_.segments)) for b_ in hand.bones)
    return replace(hand, bones=bones)


def turn_quat(turn_deg: Any) -> np.ndarray:
    """Roll, pitch, yaw (deg) about the wrist frame's x, y, z as one rotation (z, then y, then x, intrinsic): how
    `record fit-hand --turn` and the hand table write a hand's turn on the wrist."""
    r, p, y = np.deg2rad(np.asarray(turn_deg, dtype=float))
    q = quat_mul(axis_angle_quat(np.array(_Z), y), axis_angle_quat(np.array(_Y), p))
    return quat_mul(q, axis_angle_quat(np.array(_X), r))


def turned(hand: HandSpec, quat: tuple[float, float, float, float]) -> HandSpec:
    """The hand turned rigidly about the wrist's origin by `quat` (w-first, wrist frame): the palm and every finger
    base with their frames. Then `on_wrist` moves it: together the hand's pose on the wrist that `record fit-hand
    --turn` fits (the rig's hand may sit turned on the tracker, as it may sit shifted)."""
    q = np.asarray(quat, dtype=float)
    q = q / np.linalg.norm(q)
    rot = (FixedRot(tuple(float(v) for v in q)),)

    def turn(b: Bone) -> Bone:
        if b.parent is not None:
            return b
        return replace(b, pos=tuple(float(v) for v in quat_rotate(q, np.asarray(b.pos))), segments=rot + b.segments)

    return replace(
        hand,
        bones=tuple(turn(b) for b in hand.bones),
        palm_pos=tuple(float(v) for v in quat_rotate(q, np.asarray(hand.palm_pos))),
        palm_quat=tuple(float(v) for v in quat_mul(q, np.asarray(hand.palm_quat))),
    )


# Fitted by physics in the loop (22nd session, benchmarks/hand_offset_scan.py; adopted into the table in the 23rd):
# the whole rig 1 cm towards the wrist (-x) and 1 cm towards the back of the hand (+z, away from the palm), the
# offset on the grid {-1, 0, 1}^3 cm whose free replays succeed most over the six haptics sets (1,200 demos,
# every one of the five folds chose it; held out 52.9 -> 61.4 %). The kinematic fits (record fit-hand, body test
# on or off) place the tips where the human's were yet lose the object pushed before the grasp; this placement
# pushes it less. Free success on the no-haptics sets, which chose nothing: mean 48.7 -> 62.2 %
# (benchmarks/results/hand_offset_scan.json, shared_offset_on_every_set; replay_thesis.json is on this hand).
SKELETAL_WRIST_OFFSET = (-0.01, 0.0, 0.01)


# Fitted (record fit-hand on the 100 iCub/hammer demos, 5-fold): the iCub prefab's palm sits 0.13 m
# from the wrist (§2.7) and the recorded wrist poses put its fingers there, not where the link table
# alone puts them. Held-out kinematic grasp agreement 1% -> 65% (folds agree within 4 mm).
ICUB_WRIST_OFFSET = (0.051, -0.071, 0.001)
# Fitted (21st session, `record fit-hand DATA --turn --mapping --lengths` on the same 100 demos, 5-fold, from the
# hand above): the hand turned on the wrist (roll, pitch, yaw; the folds' roll -11 to -15 deg, at the search's
# 15 deg bound in three of five), then moved 2 mm, and the index and little fingers' closure offset by -0.05 of
# their range; no gain or length moved. Held-out kinematic grasp agreement 68 -> 74 %. Free replays, every demo:
# 57 -> 78 %, and 79 % with each fold replayed with the hand the other four fitted
# (`benchmarks/fit_hand_mapping.py --kfold-replays`, benchmarks/results/fit_hand_mapping.json).
ICUB_FIT = dict(offset=(0.0, 0.002, 0.0), turn_deg=(-15.0, 10.0, 13.0), closure_offsets=(0.0, -0.05, 0.0, 0.0, -0.05))


def icub_rig() -> HandSpec:
    """iCub as §2.7 and the 17th session's offset have it, before the 21st session's fit (ICUB_FIT)."""
    # iCub link lengths (§2.7): proximal, distal; a middle phalanx of 0.6 x distal is added.
    links = {
        "index": (0.0148, 0.0259),
        "middle": (0.0150, 0.0285),
        "ring": (0.0148, 0.0259),
        "little": (0.0149, 0.0218),
    }
    bases = {
        "index": (0.062, 0.018, -0.008),
        "middle": (0.064, 0.006, -0.008),
        "ring": (0.062, -0.006, -0.008),
        "little": (0.058, -0.018, -0.008),
    }
    bones: list[Bone] = []
    tips = []
    # Thumb: 4 segments; thumb 0 opposes (col 11), 1 abducts (col 10), 2 and 3 flex (cols 1, 0).
    # §2.7's angles are in iCub's own (unpublished) bone frames: ranges are kept, signs
    # follow our frames so that closing opposes the thumb to the fingers.
    thumb = [
        Bone(
            "thumb_1",
            None,
            (0.025, 0.022, -0.012),
            _thumb_pre(50.0, 0.0) + (_hinge("thumb_1_rot", _X, 11, 0.0, -60.0),),
            0.0217,
            0,
        ),
        Bone("thumb_2", "thumb_1", (0.0217, 0.0, 0.0), (_hinge("thumb_2_abd", _Z, 10, 0.0, -50.0),), 0.018, 0),
        Bone("thumb_3", "thumb_2", (0.018, 0.0, 0.0), (_hinge("thumb_3_flex", _Y, 1, 0.0, 90.0),), 0.016, 0),
        Bone("thumb_4", "thumb_3", (0.016, 0.0, 0.0), (_hinge("thumb_4_flex", _Y, 0, 0.0, 90.0),), 0.012, 0),
    ]
    bones += thumb
    tips.append((0, "thumb_4", (0.018, 0.0, -0.003)))
    abd = {"index": (15.0, 0.0), "middle": None, "ring": (0.0, -15.0), "little": (0.0, -15.0)}
    flex_ch = {"index": (3, 2), "middle": (5, 4), "ring": (7, 6), "little": (9, 8)}
    for f, name in enumerate(FINGERS[1:], start=1):
        l1, l2 = links[name]
        ph1, ph2 = flex_ch[name]
        first: tuple[Segment, ...] = ()
        if abd[name] is not None:
            first += (_hinge(f"{name}_1_abd", _Z, 12, *abd[name]),)
        first += (_hinge(f"{name}_1_flex", _Y, ph1, 0.0, 90.0),)
        lengths = (l1, l2, 0.6 * l2)
        bones += _robot_finger(name, f, bases[name], lengths, first, ((ph2, 0.0, 90.0), (ph2, 0.0, 90.0)))
        tips.append((f, f"{name}_3", (0.6 * l2 + 0.004, 0.0, -0.003)))
    return on_wrist(
        HandSpec(
            name="icub",
            bones=tuple(bones),
            tips=tuple(tips),
            palm_pos=(0.035, 0.0, -0.006),
            palm_half=(0.03, 0.026, 0.008),
            capsule_radius=0.007,
            tip_radius=0.007,
            finger_kp=0.6,
            mass_palm=0.3,
        ),
        ICUB_WRIST_OFFSET,
    )


# Vizzy's three motor values (§2.7) from the glove's channels, and the recorded columns holding each.
VIZZY_COMPOSITES = ((10, 1, 0), (3, 2), (7, 6, 5, 4))  # T: palm arch, thumb ph1, ph2; I: index; M: ring + middle
VIZZY_COLUMNS = ((0,), (1,), tuple(range(2, N_CHANNELS)))


# Fitted (record fit-hand on the 99 grasped Vizzy/hammer demos, 5-fold, after the T/I/M columns): the
# fingers 2 cm further along the back of the hand; held-out kinematic grasp agreement 3% -> 60%.
VIZZY_WRIST_OFFSET = (-0.003, -0.008, 0.02)
# Fitted (21st session, `record fit-hand DATA --turn --mapping --lengths`, 5-fold, from the hand above with its
# 17 mm tips): the hand rolled -10 deg on the wrist (the folds: -3 to -13), moved under 1 cm, and the thumb's
# phalanges 0.85 as long; the mapping stays. Held-out kinematic grasp agreement 68 -> 88 %. Free replays, every
# demo: 75.8 -> 85.9 %, and 87.9 % with each fold replayed with the hand the other four fitted
# (benchmarks/results/fit_hand_mapping.json).
VIZZY_FIT = dict(offset=(0.001, -0.007, -0.005), turn_deg=(-10.0, -2.0, 1.0), lengths=(0.85, 1.0, 1.0, 1.0, 1.0))


# Fitted (benchmarks/tip_radius_scan.py on the 99 grasped Vizzy/hammer demos, free replays, 5-fold held out): the
# fingertip spheres, which are the hand's touch sensors and solid tips at once, 8 mm larger than the 9 mm of the
# phalanges. Free replay success 50.5 % (9 mm) -> 64.6 / 66.7 / 69.7 / 75.8 / 75.8 % at 11 / 13 / 15 / 17 / 19 mm,
# never grasped 49 -> 21; held out (each fold on the size the other four chose) 72.7 %. iCub's did not move
# with the size (57 / 55 / 55 / 54 / 57 % at +0 / 2 / 3 / 4 / 6 mm): its never-grasped hammers are pushed away
# before the grasp (pinned until the grasp: 80 %), so iCub keeps its 7 mm.
VIZZY_TIP_RADIUS = 0.017


def vizzy_rig() -> HandSpec:
    """Vizzy as §2.7, the 17th session's offset and tip radius have it, before the 21st session's fit (VIZZY_FIT)."""
    # The joints read the recorded composites: T (column 0), I (column 1), M (columns 2-12, all one value).
    # Reading the glove's own channel numbers here instead drove the index with M and the thumb with
    # the mean of T, I and M on the thesis' Vizzy files (replays: 96 of 99 never grasped).
    T, I, M = VIZZY_COLUMNS
    bones: list[Bone] = [
        Bone(
            "thumb_1",
            None,
            (0.045, 0.028, -0.02),
            _thumb_pre(35.0, 0.0) + (_hinge("thumb_1_rot", _X, T, 0.0, -60.0),),
            0.045,
            0,
        ),
        Bone("thumb_2", "thumb_1", (0.045, 0.0, 0.0), (_hinge("thumb_2_flex", _Y, T, 0.0, 60.0),), 0.035, 0),
        Bone("thumb_3", "thumb_2", (0.035, 0.0, 0.0), (_hinge("thumb_3_flex", _Y, T, 0.0, 60.0),), 0.022, 0),
    ]
    tips = [(0, "thumb_3", (0.03, 0.0, -0.005))]
    bases = {
        "index": ((0.115, 0.022, -0.012), I),
        "middle": ((0.118, 0.0, -0.012), M),
        "ring": ((0.112, -0.022, -0.012), M),
    }
    for f, name in enumerate(("index", "middle", "ring"), start=1):
        base, ch = bases[name]
        lengths = (0.045, 0.032, 0.022)
        first = (_hinge(f"{name}_1_flex", _Y, ch, 0.0, 80.0),)
        bones += _robot_finger(name, f, base, lengths, first, ((ch, 0.0, 90.0), (ch, 0.0, 60.0)))
        tips.append((f, f"{name}_3", (0.03, 0.0, -0.005)))
    return on_wrist(
        HandSpec(
            name="vizzy",
            bones=tuple(bones),
            tips=tuple(tips),
            palm_pos=(0.065, 0.0, -0.012),
            palm_half=(0.05, 0.035, 0.008),
            capsule_radius=0.009,
            tip_radius=VIZZY_TIP_RADIUS,
            finger_kp=1.5,
            mass_palm=0.5,
            composites=VIZZY_COMPOSITES,
            composite_columns=VIZZY_COLUMNS,
        ),
        VIZZY_WRIST_OFFSET,
    )


def fitted(
    hand: HandSpec,
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    turn_deg: tuple[float, float, float] | None = None,
    gains: tuple[float, ...] | None = None,
    closure_offsets: tuple[float, ...] | None = None,
    lengths: tuple[float, ...] | None = None,
) -> HandSpec:
    """The hand as a `record fit-hand` result has it (its keys as arguments): each finger's phalanx lengths and
    channel mapping, then the whole hand turned about the wrist (`turn_quat`) and moved by `offset` (wrist frame),
    the order the fit scores them in. The robot hands' table entries and `record replay --hand-fit` both use it."""
    n = len(FINGERS)
    h = with_lengths(hand, lengths) if lengths is not None else hand
    if gains is not None or closure_offsets is not None:
        h = with_closure_map(h, gains or (1.0,) * n, closure_offsets or (0.0,) * n)
    if turn_deg is not None and any(turn_deg):
        h = turned(h, tuple(float(v) for v in turn_quat(turn_deg)))
    return on_wrist(h, offset) if any(offset) else h


def hand_digest(hand: HandSpec) -> str:
    """A short digest of everything the hand is made of: a fit (`record fit-hand`) records the one of the hand it
    started from, so that a fit of an earlier table entry is refused rather than applied on top of a newer one."""
    import hashlib

    return hashlib.sha1(repr(hand).encode()).hexdigest()[:8]


def register_hand(hand: HandSpec) -> str:
    """Add a hand built in this process (a fit, a scan's candidate) to the table under its own name, so that
    scenes can be made of it; the same spec twice is one entry, another spec under a taken name an error."""
    have = HANDS.get(hand.name)
    if have is not None and have != hand:
        raise ValueError(f"a different hand is already called {hand.name!r}")
    HANDS[hand.name] = hand
    return hand.name


HANDS: dict[str, HandSpec] = {
    "skeletal": on_wrist(skeletal_rig(), SKELETAL_WRIST_OFFSET),
    "icub": fitted(icub_rig(), **ICUB_FIT),
    "vizzy": fitted(vizzy_rig(), **VIZZY_FIT),
}
HAND_NAMES: tuple[str, ...] = tuple(HANDS)


def get_hand(name: str) -> HandSpec:
    """The hand called `name`; a clear error lists the valid names."""
    try:
        return HANDS[name]
    except KeyError:
        raise ValueError(f"unknown hand {name!r}; choose one of {', '.join(HANDS)}") from None


__all__ = [
    "FINGERS",
    "N_CHANNELS",
    "CHANNEL_NAMES",
    "JointMap",
    "FixedRot",
    "Bone",
    "HandSpec",
    "ChannelMap",
    "channel_map",
    "joint_targets",
    "recorded_channels",
    "HANDS",
    "HAND_NAMES",
    "hand_digest",
    "get_hand",
]
