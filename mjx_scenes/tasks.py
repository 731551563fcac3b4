"""The task table: every object, target, spawn region and goal tolerance in one place.

Geometry is approximate (the thesis scene was never published, thesis-system.md §1.7,
§3.6): each object is designed by hand, then fitted to the thesis' demonstrations
(`Fit`, the numbers record/fit_geometry.py found: scale, yaw, shift, and the target
moved to where the demonstrators released). Change numbers here, nowhere else. World frame: z up, metres; the user stands at -y looking along +y, the
table runs along x. Targets sit where §1.7's "target - object" puts them (z-up).
Only primitives MJX can collide are used: boxes, capsules, spheres and small convex
meshes (cylindrical objects are 20-gon prisms, because MJX has no cylinder-box pair).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .frames import (
    HAND_REST_QUAT,
    IDENTITY_QUAT,
    axis_angle_quat,
    quat_mul,
    quat_rotate,
)

TABLE_TOP_Z = 0.75
TABLE_HALF = (1.0, 0.5, 0.375)  # x, y, z half sizes; the top at TABLE_TOP_Z
TABLE_CENTER = (0.0, 0.05, TABLE_TOP_Z - 0.375)


@dataclass(frozen=True)
class Part:
    """One collision/visual shape in its body's frame.

    kind: 'box' (half sizes), 'capsule' (radius, half length, along local x),
    'sphere' (radius), 'prism' (radius, half height; a convex 20-gon along local z).
    """

    name: str
    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = IDENTITY_QUAT
    rgba: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)


@dataclass(frozen=True)
class Goal:
    """Success tolerances, all in the target frame (metres, degrees, m/s, rad/s).

    The object's `center` (a point in the object frame: its body centre, which a fit moves away from
    the pivot) must lie in pos ± pos_tol; the angle between the object's local
    `axis` and world +z must lie in [min_tilt_deg, max_tilt_deg] (sign-free if
    `axis_either_way`, e.g. a flat knife may lie on either face); the object must be at
    rest, released, and touching the target.
    """

    pos: tuple[float, float, float]
    pos_tol: tuple[float, float, float]
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    min_tilt_deg: float = 0.0
    max_tilt_deg: float = 20.0
    axis_either_way: bool = False
    # if given: the tilt is that of whichever of these object-frame axes is nearest vertical, either
    # way (a cube's three face normals: it lies as well on any of its six faces, and a cube that
    # tumbled into its slot is in it); `axis` is then unused
    face_axes: tuple[tuple[float, float, float], ...] = ()
    max_lin_speed: float = 0.05
    max_ang_speed: float = 0.5
    need_target_contact: bool = True
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ScriptedGrasp:
    """How the scripted demonstrator grasps: a pinch across `width` at `point` (object frame).

    The wrist is placed so that the hand's thumb-index pinch centre (found from the hand's
    kinematics, record/scripted.py) lands on `point`, with world orientation `wrist_quat`
    (before the object's yaw); `close` are the 13 channels at full grip. At the goal the
    object is turned by `place_rotation` (world frame), e.g. the can onto its side.
    """

    point: tuple[float, float, float]
    width: float
    wrist_quat: tuple[float, float, float, float]
    close: tuple[float, ...]
    place_rotation: tuple[float, float, float, float] = IDENTITY_QUAT
    margin: float = 0.0  # plan the thumb and index tips this much wider apart than `width`
    approach_height: float = 0.08
    lift_height: float = 0.15


@dataclass(frozen=True)
class TaskSpec:
    name: str
    object_name: str
    target_name: str
    object_parts: tuple[Part, ...]
    # kg, our guess: the thesis scene's rigidbodies are lost (§3.1: the hammer prefab is Unity's default 1 kg). At
    # 1 kg for every object (24th session, `record replay --object-mass`, benchmarks/object_mass_scan.py) the free
    # replays of the real demos rise (own sets 62.5 -> 68.2 %, no-haptics 64.5 -> 69.4 %) but the closed loop at
    # 2,048 spawns falls (the knife's synthetic pair 2048 -> 1635, its human pair 1609 -> 1160; human sets 91.3 ->
    # 89.3 %; benchmarks/results/closed_loop/gpu_h100_2048_mass1kg): not kept.
    object_mass: float
    object_pos: tuple[float, float, float]  # nominal spawn, world
    object_quat: tuple[float, float, float, float]
    target_parts: tuple[Part, ...]
    target_pos: tuple[float, float, float]  # fixed, world
    target_quat: tuple[float, float, float, float]
    goal: Goal
    grasp: ScriptedGrasp
    hand_start_offset: tuple[float, float, float]  # wrist - object at the start (§1.7 "start")
    spawn_xy_range: float = 0.10  # uniform ± in world x and y (the thesis' Randomizer)
    spawn_yaw_deg: float = 0.0  # default ±; rotation studies pass their own
    object_friction: float = 1.0
    notes: str = ""
    fit: Fit | None = None  # how object_parts were fitted to the thesis data (None: as designed)
    # the task as designed, before `fit`, and how `apply_fit` placed its target and rested its object: kept so that
    # another fit can be applied the same way (`refitted`: `record replay --object-fit`)
    design: "TaskSpec | None" = None
    fit_target_xy_shift: tuple[float, float] = (0.0, 0.0)
    fit_rest_height: float = 0.0
    fit_turn_target: bool = False

    @property
    def design_parts(self) -> tuple[Part, ...]:
        """The parts as designed, before `fit` (what record fit-geometry searches from); () if never fitted."""
        return self.design.object_parts if self.design is not None else ()


@dataclass(frozen=True)
class Fit:
    """How an object's parts were fitted to a dataset (record/fit_geometry.py): scale about the
    object origin, turn by `yaw_deg` about z, then shift (object frame, metres)."""

    shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0
    scale: float = 1.0

    def point(self, p: tuple[float, ...]) -> tuple[float, float, float]:
        qz = axis_angle_quat(np.array([0.0, 0.0, 1.0]), np.deg2rad(self.yaw_deg))
        return tuple(float(v) for v in (quat_rotate(qz, np.asarray(p) * self.scale) + np.asarray(self.shift)).round(5))

    def parts(self, parts: tuple[Part, ...]) -> tuple[Part, ...]:
        qz = axis_angle_quat(np.array([0.0, 0.0, 1.0]), np.deg2rad(self.yaw_deg))
        return tuple(
            replace(
                p,
                size=tuple(float(v) * self.scale for v in p.size),
                pos=self.point(p.pos),
                quat=tuple(float(v) for v in quat_mul(qz, np.asarray(p.quat)).round(7)),
            )
            for p in parts
        )


def lowest_z(parts: tuple[Part, ...]) -> float:
    """The lowest point of the parts in the object frame (exact for every part kind; prisms as cylinders)."""
    out = np.inf
    for p in parts:
        r = quat_rotate(np.asarray(p.quat), np.eye(3))[:, 2]  # z component of each local axis
        s = p.size
        if p.kind == "box":
            dz = float(np.abs(r) @ np.asarray(s[:3]))
        elif p.kind == "capsule":
            dz = s[0] + abs(r[0]) * s[1]
        elif p.kind == "sphere":
            dz = s[0]
        else:  # prism: radius s[0], half height s[1] along local z
            dz = abs(r[2]) * s[1] + np.sqrt(max(0.0, 1.0 - r[2] ** 2)) * s[0]
        out = min(out, p.pos[2] - dz)
    return float(out)


def apply_fit(
    spec: TaskSpec, fit: Fit, target_xy_shift: tuple[float, float], rest_height: float, turn_target: bool = False
) -> TaskSpec:
    """The task with its object's parts fitted, resting on the table, its goal judged at the moved body
    centre, its scripted grasp moved with the parts and its target shifted to where the demonstrators
    released (Unity target frame = world axes). rest_height: the unfitted centre's height above the
    surface it rests on at the goal (scaled with the object). turn_target: the target turns with the
    object's yaw (a square peg and its hole).
    """
    parts = fit.parts(spec.object_parts)
    obj = (spec.object_pos[0], spec.object_pos[1], TABLE_TOP_Z - lowest_z(parts))
    g = spec.goal
    turn = np.asarray(_q((0.0, 0.0, 1.0), fit.yaw_deg))
    goal = replace(
        g,
        center=fit.point((0.0, 0.0, 0.0)),
        pos=(g.pos[0], g.pos[1], g.pos[2] + (fit.scale - 1.0) * rest_height),
        face_axes=tuple(tuple(float(v) for v in quat_rotate(turn, np.asarray(a))) for a in g.face_axes),
    )
    grasp = replace(
        spec.grasp,
        point=fit.point(spec.grasp.point),
        width=spec.grasp.width * fit.scale,
        margin=spec.grasp.margin * fit.scale,
    )
    tgt = (spec.target_pos[0] + target_xy_shift[0], spec.target_pos[1] + target_xy_shift[1], spec.target_pos[2])
    tq = _q((0.0, 0.0, 1.0), fit.yaw_deg) if turn_target else spec.target_quat
    return replace(
        spec,
        object_parts=parts,
        object_pos=obj,
        goal=goal,
        grasp=grasp,
        target_pos=tgt,
        target_quat=tq,
        fit=fit,
        fit_target_xy_shift=(float(target_xy_shift[0]), float(target_xy_shift[1])),
        fit_rest_height=float(rest_height),
        fit_turn_target=bool(turn_target),
        design=spec,
    )


def refitted(spec: TaskSpec, fit: Fit, name: str | None = None) -> TaskSpec:
    """The task with its object fitted again from the design by `fit` (a `record fit-geometry` result), the
    target shift, rest height and turn as the table's fit has them: a refit checked by physics (`record replay
    --object-fit`) before it goes into this table. A task whose object was never fitted has no design to refit."""
    if spec.design is None:
        raise ValueError(f"{spec.name}: its object parts were not fitted, so there is no design to refit from")
    out = apply_fit(spec.design, fit, spec.fit_target_xy_shift, spec.fit_rest_height, spec.fit_turn_target)
    return replace(out, name=name or spec.name)


def register_task(task: TaskSpec) -> str:
    """Add a task built in this process (a refit's candidate) to the table under its own name, so that scenes can
    be made of it; the same spec twice is one entry, another spec under a taken name an error."""
    have = TASKS.get(task.name)
    if have is not None and have != task:
        raise ValueError(f"a different task is already called {task.name!r}")
    TASKS[task.name] = task
    return task.name


def with_object_mass(task: str, mass: float) -> str:
    """Register `task` with its object at `mass` kg, all else the table's, and return its name (`<task>@mass-<kg>`):
    a physics assumption checked by replays (`record replay --object-mass`) before it goes into this table. Why
    mass: the thesis scene's object masses are lost (thesis-system.md §3.1), and ours are guesses."""
    mass = float(mass)
    if not (np.isfinite(mass) and mass > 0):
        raise ValueError(f"object mass {mass}: must be a positive number of kg")
    spec = get_task(task)
    return register_task(replace(spec, name=f"{task}@mass-{mass:g}", object_mass=mass))


def _q(axis: tuple[float, float, float], deg: float) -> tuple[float, float, float, float]:
    return tuple(float(v) for v in axis_angle_quat(np.array(axis, dtype=float), np.deg2rad(deg)))


_UP = (0.7071068, 0.0, 0.7071068, 0.0)  # a capsule's local x turned to world z

WOOD = (0.55, 0.38, 0.22, 1.0)
STEEL = (0.62, 0.64, 0.68, 1.0)
WHITE = (0.93, 0.93, 0.93, 1.0)
BLUE = (0.25, 0.45, 0.85, 1.0)
RED = (0.8, 0.2, 0.15, 1.0)
GREEN = (0.3, 0.7, 0.35, 1.0)

# A channel preset (hands.CHANNEL_NAMES order): a pinch (thumb, index, middle).
PINCH = (700.0, 700.0, 800.0, 800.0, 800.0, 800.0, 300.0, 300.0, 200.0, 200.0, 900.0, 900.0, 300.0)

PALM_DOWN = HAND_REST_QUAT  # fingers +y, thumb -x, palm -z (the rig's rest pose)
# Palm down, turned 90 deg about z (fingers -x): the pinch then closes across a handle lying along x.
PALM_DOWN_TURNED = tuple(
    float(v) for v in quat_mul(axis_angle_quat(np.array([0.0, 0.0, 1.0]), np.pi / 2), np.asarray(HAND_REST_QUAT))
)


def _station(x: float, y: float, z_above_table: float) -> tuple[float, float, float]:
    return (x, y, TABLE_TOP_Z + z_above_table)


def _hammer() -> TaskSpec:
    obj = _station(0.0, -0.08, 0.015)
    # The shelf: a board 0.17 m above the table on two side panels, its origin at table level.
    tgt = (obj[0] - 0.09, obj[1] + 0.33, TABLE_TOP_Z)
    board_z = 0.16
    spec = TaskSpec(
        name="hammer_shelf",
        object_name="hammer",
        target_name="shelf",
        object_parts=(
            Part("handle", "capsule", (0.012, 0.11), (-0.02, 0.0, 0.0), rgba=WOOD),
            Part("head", "box", (0.016, 0.05, 0.015), (0.10, 0.0, 0.0), rgba=STEEL),
        ),
        object_mass=0.45,
        object_pos=obj,
        object_quat=IDENTITY_QUAT,
        target_parts=(
            Part("board", "box", (0.20, 0.09, 0.01), (0.0, 0.0, board_z), rgba=WHITE),
            Part("left", "box", (0.01, 0.09, board_z / 2), (-0.21, 0.0, board_z / 2), rgba=WHITE),
            Part("right", "box", (0.01, 0.09, board_z / 2), (0.21, 0.0, board_z / 2), rgba=WHITE),
        ),
        target_pos=tgt,
        target_quat=IDENTITY_QUAT,
        goal=Goal(
            pos=(0.0, 0.0, board_z + 0.01 + 0.015), pos_tol=(0.17, 0.08, 0.02), max_tilt_deg=30.0, axis_either_way=True
        ),
        grasp=ScriptedGrasp(
            point=(-0.03, 0.0, 0.005), width=0.024, wrist_quat=PALM_DOWN_TURNED, close=PINCH, margin=0.015
        ),
        hand_start_offset=(0.096, -0.163, 0.160),
        notes="hammer lying flat, handle along x; shelf ~0.33 m behind (§1.7 hammerShelf)",
    )
    # Fitted (record fit-geometry on the 200 hammerShelf demos): our hand's thumb and index meet
    # a handle 1.8x thicker and longer than designed; kinematic grasp agreement 22% -> 91%.
    # The hammers were released a median (+0.018, +0.017) m off our shelf centre. Kept over the hand-body refit
    # (12th session: (-0.068, -0.011, -0.02), scale 1.0, consistent 3 -> 48 %), whose free replays succeed less,
    # 83.0 -> 70.5 % (28 never released).
    return apply_fit(spec, Fit((0.0, 0.0, 0.0), 0.0, 1.8), (0.0177, 0.0173), rest_height=0.015)


def _bottle() -> TaskSpec:
    obj = _station(0.0, -0.08, 0.11)
    tgt = (obj[0] + 0.005, obj[1] + 0.30, TABLE_TOP_Z)
    spec = TaskSpec(
        name="bottle_base",
        object_name="bottle",
        target_name="base",
        object_parts=(
            # An upright capsule on a square foot: MJX collides capsules analytically with the tips,
            # phalanges, table and targets (its convex-mesh prisms tipped the tall bottle over in
            # batched runs); the foot gives box-box support, its bottom level with the body's. The
            # grasp rows fix the body's middle; its top stays below the rig's start pose (the demos
            # start with the hand 4.4 cm above the Unity pivot, clear of the bottle), so no neck.
            # The foot is an octagon (two square boxes, one turned 45 deg) as wide as the body, as a bottle's
            # bottom is: on a 2.2 cm square foot the bottle tipped over at ~12 deg, and the demonstrators let
            # go of it tilted by a median 9 deg (record replay --pin-until-grasp --json: `release`): replay
            # success 24.0 -> 37.0 % pinned, 8.5 -> 22.0 % free (kinematic carry).
            Part("body", "capsule", (0.033, 0.045), (0.0, 0.0, -0.03), _UP, rgba=BLUE),
            Part("foot", "box", (0.03, 0.03, 0.012), (0.0, 0.0, -0.098), rgba=BLUE),
            Part("foot45", "box", (0.03, 0.03, 0.012), (0.0, 0.0, -0.098), _q((0.0, 0.0, 1.0), 45.0), rgba=BLUE),
        ),
        object_mass=0.3,
        object_pos=obj,
        object_quat=IDENTITY_QUAT,
        target_parts=(Part("plate", "box", (0.06, 0.06, 0.005), (0.0, 0.0, 0.005), rgba=WHITE),),
        target_pos=tgt,
        target_quat=IDENTITY_QUAT,
        goal=Goal(pos=(0.0, 0.0, 0.01 + 0.11), pos_tol=(0.05, 0.05, 0.015), max_tilt_deg=15.0),
        grasp=ScriptedGrasp(
            point=(0.0, 0.0, 0.0), width=0.066, wrist_quat=PALM_DOWN, close=PINCH, approach_height=0.12
        ),
        hand_start_offset=(0.121, -0.178, 0.044),
        notes="bottle 0.158 m tall (fitted: its pivot near the top); thin square base 0.30 m behind",
    )
    # Fitted (bottlePlace, 200 demos): the grasp-row tips lie 0.12-0.15 m below and 0.06 m beside the
    # Unity pivot, so the body sits there. The body centres were released (+0.053, -0.006) m off the Unity base
    # origin's design spot. Refitted (12th session, record fit-geometry with the hand-body test, BODY_TOL): the
    # tips-only fit (0.06, 0.014, -0.066), scale 1.0 had our hand's body inside the bottle before the grasp in
    # every demo (tip agreement 53 %, consistent 0 %); this one, a bottle 0.6x as wide (4 cm), is consistent in
    # 14 % (tips 28 %), and the free replays succeed 22.0 -> 38.0 % (grasp ±2 rows 33.5 -> 38.5 %). The scale is
    # the search's lower bound. The release residual it reports, (+0.005, -0.013) m, moved the base and lowered
    # that to 36.5 %: not applied.
    return apply_fit(spec, Fit((0.066, -0.001, -0.094), 0.0, 0.5985), (0.0533, -0.0064), rest_height=0.11)


def _can() -> TaskSpec:
    obj = _station(0.0, -0.08, 0.06)
    tgt = (obj[0] + 0.07, obj[1] + 0.29, TABLE_TOP_Z)
    # The box fitted to where the canDrop demonstrators let go (record replay --pin-until-grasp --json,
    # kinematic carry: `release`): its inner half sizes hold 90 % of the released can centres (0.09 x 0.055
    # held 63 %), its walls are as tall as the lowest tenth of the releases (0.065 m above the can's resting
    # centre: the demonstrators dropped the cans from above the rim, "canDrop"; at 0.07 m most cans hit the
    # rim and bounced out), and it sits at their median (below, the second target shift).
    wall_h, t = 0.10, 0.006
    inner = (0.13, 0.09)
    spec = TaskSpec(
        name="can_box",
        object_name="can",
        target_name="box",
        object_parts=(
            Part("body", "capsule", (0.033, 0.027), (0.0, 0.0, 0.0), _UP, rgba=RED),  # as the bottle
            Part("foot", "box", (0.022, 0.022, 0.012), (0.0, 0.0, -0.048), rgba=RED),
        ),
        object_mass=0.3,
        object_pos=obj,
        object_quat=IDENTITY_QUAT,
        target_parts=(
            Part("floor", "box", (inner[0] + t, inner[1] + t, t / 2), (0.0, 0.0, t / 2), rgba=WOOD),
            Part("front", "box", (inner[0] + t, t / 2, wall_h / 2), (0.0, -inner[1] - t / 2, wall_h / 2), rgba=WOOD),
            Part("back", "box", (inner[0] + t, t / 2, wall_h / 2), (0.0, inner[1] + t / 2, wall_h / 2), rgba=WOOD),
            Part("left", "box", (t / 2, inner[1], wall_h / 2), (-inner[0] - t / 2, 0.0, wall_h / 2), rgba=WOOD),
            Part("right", "box", (t / 2, inner[1], wall_h / 2), (inner[0] + t / 2, 0.0, wall_h / 2), rgba=WOOD),
        ),
        target_pos=tgt,
        target_quat=IDENTITY_QUAT,
        goal=Goal(
            pos=(0.0, 0.0, t + 0.033),
            pos_tol=(inner[0] - 0.03, inner[1] - 0.02, 0.02),
            min_tilt_deg=60.0,
            max_tilt_deg=120.0,
        ),
        grasp=ScriptedGrasp(
            point=(0.0, 0.0, 0.03),
            width=0.066,
            wrist_quat=PALM_DOWN,
            close=PINCH,
            place_rotation=_q((0.0, 1.0, 0.0), -90.0),
        ),
        hand_start_offset=(0.102, -0.209, 0.088),
        notes="can 0.12 m tall must end on its side inside an open box",
    )
    # Kept over the hand-body refit (12th session: (0.09, 0.008, -0.089), scale 0.882, consistent 2.5 -> 42 %),
    # whose free replays succeed less, 30.0 -> 24.5 % (never grasped 19 -> 63).
    # Fitted (canDrop, 200 demos): agreement 0% -> 66%; can centres released (+0.038, -0.006) m off (soft-weld
    # carry), then a further median (+0.032, +0.030) m with the kinematic carry (the box above): replay success
    # 11.0 -> 30.0 % free, 15.5 -> 37.5 % pinned (9.0 / 9.5 % with the kinematic carry and the old box).
    return apply_fit(spec, Fit((0.085, 0.015, -0.05), 0.0, 0.9), (0.0378 + 0.032, -0.0055 + 0.030), rest_height=0.033)


def _knife() -> TaskSpec:
    obj = _station(0.0, -0.08, 0.01)
    tgt = (obj[0] - 0.001, obj[1] + 0.28, TABLE_TOP_Z)
    spec = TaskSpec(
        name="knife_base",
        object_name="knife",
        target_name="base",
        object_parts=(
            Part("handle", "box", (0.05, 0.013, 0.01), (-0.06, 0.0, 0.0), rgba=(0.15, 0.15, 0.15, 1.0)),
            Part("blade", "box", (0.08, 0.016, 0.002), (0.07, 0.0, -0.008), rgba=STEEL),
        ),
        object_mass=0.1,
        object_pos=obj,
        object_quat=IDENTITY_QUAT,
        target_parts=(Part("plate", "box", (0.15, 0.07, 0.005), (0.0, 0.0, 0.005), rgba=WHITE),),
        target_pos=tgt,
        target_quat=IDENTITY_QUAT,
        goal=Goal(pos=(0.0, 0.0, 0.01 + 0.01), pos_tol=(0.12, 0.06, 0.015), max_tilt_deg=25.0, axis_either_way=True),
        grasp=ScriptedGrasp(point=(-0.06, 0.0, 0.005), width=0.026, wrist_quat=PALM_DOWN, close=PINCH),
        hand_start_offset=(0.108, -0.203, 0.147),
        notes="knife lying flat along x; rectangular base 0.28 m behind",
    )
    # Fitted (knifePlace, 200 demos): agreement 50% -> 75%; knife centres released (+0.082, -0.014) m off.
    # Kept over the hand-body refit (12th session: (-0.024, -0.007, 0.005), scale 1.0, consistent 35.5 -> 71 %),
    # whose free replays succeed less, 17.0 -> 8.5 %: the flat knife is grasped at its edge.
    return apply_fit(spec, Fit((0.085, -0.01, 0.005), 0.0, 0.9), (0.0817, -0.0143), rest_height=0.01)


def _mug() -> TaskSpec:
    obj = _station(0.0, 0.15, 0.05)
    tgt = (obj[0] + 0.015, obj[1] - 0.267, TABLE_TOP_Z)
    spec = TaskSpec(
        name="mug_base",
        object_name="mug",
        target_name="base",
        object_parts=(
            Part("body", "prism", (0.04, 0.05), rgba=GREEN),
            Part("foot", "box", (0.027, 0.027, 0.004), (0.0, 0.0, -0.046), rgba=GREEN),
            Part("handle", "capsule", (0.008, 0.025), (0.052, 0.0, 0.0), _q((0.0, 1.0, 0.0), 90.0), rgba=GREEN),
        ),
        object_mass=0.25,
        object_pos=obj,
        object_quat=IDENTITY_QUAT,
        target_parts=(Part("plate", "box", (0.065, 0.065, 0.005), (0.0, 0.0, 0.005), rgba=WHITE),),
        target_pos=tgt,
        target_quat=IDENTITY_QUAT,
        goal=Goal(pos=(0.0, 0.0, 0.01 + 0.05), pos_tol=(0.05, 0.05, 0.015), max_tilt_deg=15.0),
        grasp=ScriptedGrasp(point=(0.0, 0.0, 0.03), width=0.08, wrist_quat=PALM_DOWN, close=PINCH),
        hand_start_offset=(0.033, -0.447, 0.100),
        notes="mug 0.10 m tall; its base is in front of it (towards the user), §1.7",
    )
    # Fitted (mugPlace, 200 demos): thumb and index ~0.125 m apart at the grasp; mug centres released
    # (+0.065, -0.006) m off. The tips-only fit (0.05, 0.008, -0.046), yaw 90, scale 1.5 (tip agreement 80 %) had
    # the phalanges 3-5 cm inside the mug at the grasp row in every demo (consistent 0 %), and the free replays
    # knocked it away in 196 of 200 (success 0 %). Refitted with the hand-body test (12th session, BODY_TOL):
    # consistent 28 % (tips 48 %); free replays 0 -> 34.0 % (grasp ±2 rows 1.5 -> 26.5 %). The release
    # residual, (+0.010, -0.012) m, lowered that to 31.5 %: not applied.
    # Refitted to the hand with SKELETAL_WRIST_OFFSET (23rd session): `record fit-geometry` on mugPlace gives
    # (0.038, 0.0, -0.09), yaw 90, scale 1.375 (body-consistent 21 -> 25 %), and the base is moved by where those
    # mugs came to rest in the free mugPlace replays, (-0.013, +0.025) m off the goal (median): (0.0646, -0.0061) ->
    # (0.0516, 0.0189). Free replays, mugPlace / mugNoHap (never chosen on): 49.5 / 59.0 % -> 57.0 / 73.0 %; the base
    # moved alone, 52.5 / 69.0 %; the refit alone, 50.5 / 42.0 % (benchmarks/results/object_refit_new_hand.json).
    return apply_fit(spec, Fit((0.038, 0.0, -0.09), 90.0, 1.375), (0.0516, 0.0189), rest_height=0.05)


# The 12th session's refits (bottle, mug, cube) come from its exploratory search with the hand-body test (the
# last 8 rows before the grasp, fine scales x0.95 / x1.05); `record fit-geometry` (every row, x0.9 / x1.1) gives
# the bottle (0.063, 0.0, -0.094) x0.6 and the mug (0.06, -0.008, -0.09) x1.375: within 3 mm and 0.4 % of them.
# Refitted with the hand-body test (12th session, BODY_TOL): a 5.0 cm cube, the size of the
# thesis' Cube prefab (§3.5); the tips-only fit (-0.01, -0.01, 0.014), 45 deg, scale 1.375 (5.5 cm) had our hand's
# body inside it before the grasp in 187 of 200 demos (tips 68 %, consistent 6.5 %); now consistent 44 % (tips
# 48 %), free replays 8.5 -> 14.0 % (grasp ±2 rows 24.5 -> 38.5 %). The release residual, (+0.024, -0.017) m,
# lowered that to 6.5 %: not applied. `record fit-geometry` over every row finds a 6.5 cm cube a point higher,
# (0.02, -0.033, -0.033), scale 1.62, consistent 45 %; it replays worse (9.5 %): not applied.
CUBE_FIT = Fit((0.02, -0.022, -0.022), 45.0, 1.2469)
# m a side between the fitted cube and its hole; the thesis' scene does not say. With the grasp at the recorded
# row (record replay --grasp-at recorded) the cubeFit releases spread 4.7 cm (p10-p90, x) and tilt 25 deg, so the
# replays follow the clearance (the goal's tolerance widened with it, benchmarks/replay_slot_clearance.py; 15th
# session): 6 / 12 / 18 / 25 mm give 22.5 / 55 / 78.5 / 89.5 % (free object, our grasp: 14 / 32 / 45.5 / 53 %).
# Kept at 6 mm: the data do not fix the hole, and a hole 1.7x the cube would be a different task for the policies.
CUBE_SLOT_CLEARANCE = 0.006


def _cube(clearance: float = CUBE_SLOT_CLEARANCE) -> TaskSpec:
    obj = _station(0.0, -0.08, 0.02)
    tgt = (obj[0] + 0.042, obj[1] + 0.32, TABLE_TOP_Z)
    hole, wall, floor_t, h = 0.02 * CUBE_FIT.scale + clearance, 0.04, 0.01, 0.05
    outer = hole + wall
    spec = TaskSpec(
        name="cube_slot",
        object_name="cube",
        target_name="slot",
        object_parts=(Part("body", "box", (0.02, 0.02, 0.02), rgba=RED),),
        object_mass=0.05,
        object_pos=obj,
        object_quat=IDENTITY_QUAT,
        target_parts=(
            Part("floor", "box", (outer, outer, floor_t / 2), (0.0, 0.0, floor_t / 2), rgba=WOOD),
            Part("front", "box", (outer, wall / 2, h / 2), (0.0, -hole - wall / 2, h / 2), rgba=WOOD),
            Part("back", "box", (outer, wall / 2, h / 2), (0.0, hole + wall / 2, h / 2), rgba=WOOD),
            Part("left", "box", (wall / 2, hole, h / 2), (-hole - wall / 2, 0.0, h / 2), rgba=WOOD),
            Part("right", "box", (wall / 2, hole, h / 2), (hole + wall / 2, 0.0, h / 2), rgba=WOOD),
        ),
        target_pos=tgt,
        target_quat=IDENTITY_QUAT,
        goal=Goal(
            pos=(0.0, 0.0, floor_t + 0.02),
            pos_tol=(0.008, 0.008, 0.01),
            max_tilt_deg=20.0,
            face_axes=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        ),
        grasp=ScriptedGrasp(point=(0.0, 0.0, 0.0), width=0.04, wrist_quat=PALM_DOWN, close=PINCH, margin=0.02),
        hand_start_offset=(-0.029, -0.211, 0.129),
        notes="4 cm cube into a blind square hole (52 mm) of a block 0.32 m behind",
    )
    # Fitted (cubeFit, 200 demos): the cube turned 45 deg (CUBE_FIT); the slot turns with it and sits where the
    # cubes were released, (-0.013, +0.060) m off. (Unbounded, the tips-only search grew the cube to 8 cm.)
    return apply_fit(spec, CUBE_FIT, (-0.0132, 0.0597), rest_height=0.02, turn_target=True)


TASKS: dict[str, TaskSpec] = {t.name: t for t in (_hammer(), _bottle(), _can(), _knife(), _mug(), _cube())}
TASK_NAMES: tuple[str, ...] = tuple(TASKS)


def get_task(name: str) -> TaskSpec:
    """The task called `name`; a clear error lists the valid names."""
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}") from None
