"""Builds a task x hand scene with MjSpec (no XML strings): table, object, target, hand.

Collision filtering keeps MJX's contact slots few: the static environment (floor,
table, target) collides only with the object, the hand only with the object, and
nothing with itself. The hand is driven at the wrist either by a mocap body + weld
(`wrist="mocap"`) or by six position-servoed joints (`wrist="joints"`); fingers by
one position servo per hinge. A second weld, `grasp_weld`, declared inactive,
attaches the object to the hand at the grasp (rules.py switches it per env).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import mujoco
import numpy as np

from .frames import HAND_REST_QUAT, quat_mul
from .hands import FINGERS, N_CHANNELS, FixedRot, HandSpec, channel_map, get_hand, joint_targets
from .tasks import TABLE_CENTER, TABLE_HALF, Part, TaskSpec, get_task

# contype / conaffinity bits: env collides with object, hand with object, nothing else.
ENV_BITS = (1, 2)
OBJECT_BITS = (2, 1 | 4)
HAND_BITS = (4, 2)

WRIST_MODES = ("mocap", "joints")
PRISM_SIDES = 20
# Controller settings: control.py reads them every control step; the MjModel does not depend on them,
# so `build_model` leaves them out of its cache key (a new wrist limit reuses the compiled model).
CONTROLLER_FIELDS = (
    "wrist_max_speed",
    "wrist_max_turn_deg",
    "wrist_glide",
    "carry",
    "release_clear_s",
    "touch_distance",  # sensed by distance (control.fingertip_touch): no margin on the tips since the 25th session
)
CARRY_MODES = ("kinematic", "weld")


@dataclass(frozen=True)
class SceneConfig:
    """Simulation settings shared by CPU MuJoCo and MJX (one model, both simulators)."""

    wrist: str = "mocap"
    control_period: float = 0.2  # s between commands (the thesis' 5 Hz iterations)
    timestep: float = 0.005
    integrator: str = "implicitfast"
    iterations: int = 10
    ls_iterations: int = 10
    # A fingertip touches when its sphere's surface is within this distance of the object's parts
    # (control.fingertip_touch: mjx_scenes.part_distance in both simulators; the tips' contacts are unchanged,
    # so the extra reach senses without pushing), or overlaps an object geom. 0 = overlapping only, as the
    # thesis' trigger spheres entering a collider (the table's VE until the 25th session). Why 5 mm: our hand,
    # reconstructed from glove channels, puts its fingertips a few mm from where the human's touched (at the
    # recorded grasp rows of mugPlace the index tip is a median 7.5 mm off the mug, of bottlePlace the thumb
    # 3.9 mm off the bottle). Free replays of every shared skeletal set (0 -> 5 -> 10 mm, success): haptics
    # sets mean 62.5 -> 69.6 -> 72.8 %, no-haptics sets 64.5 -> 68.9 -> 68.4 %; 10 mm gains on the haptics
    # sets do not carry to the no-haptics ones and cost their mug 20 points (73 -> 52.5 %, grasped early and
    # carried on), so 5 mm. benchmarks/results/replay_touch_distance.json, section `sensed_25th`.
    touch_distance: float = 0.005
    wrist_kp_pos: float = 4000.0  # N/m, joints mode
    wrist_kp_rot: float = 60.0  # N m/rad, joints mode
    wrist_weld_solref: tuple[float, float] = (0.01, 1.0)  # mocap mode
    # Controller settings (CONTROLLER_FIELDS), not part of the model. mocap mode: the wrist target
    # moves from the last command towards the new one at no more than these speeds
    # (control.wrist_waypoint). inf (the default: the recorder, human-demo replays) snaps it there at
    # the period's start, as the thesis' replay set the hand's pose; the evaluator limits them
    # (eval.run.EvalConfig), since a policy may command steps no human made. The turn limit has one
    # name and unit end to end: wrist_max_turn_deg here, in EvalConfig and as --wrist-max-turn, deg/s
    # (control.wrist_waypoint converts it to radians where it integrates).
    wrist_max_speed: float = float("inf")  # m/s
    wrist_max_turn_deg: float = float("inf")  # deg/s
    # Glide: the wrist target moves from where the last period left it to the command along the straight line
    # and the short arc, arriving as the period ends (control.period_waypoint), where a snap puts it there at
    # the period's start. For human-demo replays: their rows are 5 Hz samples of a hand that moved continuously,
    # and a snap moves our hand at up to 2.5 m/s for the first substeps of a row (measured at canDrop releases).
    # Needs infinite speed limits.
    wrist_glide: bool = False
    grasp_weld_solref: tuple[float, float] = (0.01, 1.0)
    # How a held object follows the hand (CARRY_MODES). "kinematic": every substep it is put at the hand
    # pose times the grasp's relpose with zero velocity, so nothing pushes or tilts it while held and it
    # is released at rest, as Unity's held object (kinematic, parented to the hand; thesis-system.md
    # §2.1.2-2.1.4). "weld": the soft `grasp_weld` constraint (the pipeline's design up to 2026-12): the
    # fingers, the table and the target push and tilt the object while held, and the release gives it the
    # hand's velocity. Measured in record replay on the shared thesis sets (benchmarks/results/replay_thesis.json).
    carry: str = "kinematic"
    # s after the release during which the hand touches nothing (control.clearing_release): the released object
    # drops clear of our hand (in one control period, 0.2 s, it falls 0.2 m). Why: Unity's held object and hand
    # were both kinematic, so they never pushed each other while it was held, and our hand is not Unity's: where
    # our phalanges end up inside the object at the release, the contacts' depenetration flung it (a can to
    # 6 m/s from a hand at rest, 14 mm overlaps at the release, measured on canDrop), and the opening fingers
    # dragged the tall bottle over. 0 keeps every contact. (Measured in record replay on the shared sets: 0.2 s
    # and the rest of the replay give the same 175 of 200 canDrop successes with the grasp at the recorded row.)
    release_clear_s: float = 0.2

    def __post_init__(self) -> None:
        if self.carry not in CARRY_MODES:
            raise ValueError(f"unknown carry mode {self.carry!r}; choose one of {', '.join(CARRY_MODES)}")
        if self.wrist_glide and not (np.isinf(self.wrist_max_speed) and np.isinf(self.wrist_max_turn_deg)):
            raise ValueError("wrist_glide moves the wrist at the rows' own pace: it needs infinite speed limits")
        if self.wrist not in WRIST_MODES:
            raise ValueError(f"unknown wrist mode {self.wrist!r}; choose one of {', '.join(WRIST_MODES)}")

    def model_key(self) -> SceneConfig:
        """This config with its controller settings at their defaults: all the MjModel depends on."""
        return dataclasses.replace(self, **{f: SceneConfig.__dataclass_fields__[f].default for f in CONTROLLER_FIELDS})


def _geom_type(kind: str) -> mujoco.mjtGeom:
    return {
        "box": mujoco.mjtGeom.mjGEOM_BOX,
        "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
        "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
        "prism": mujoco.mjtGeom.mjGEOM_MESH,
    }[kind]


def part_volume(part: Part) -> float:
    s = part.size
    if part.kind == "box":
        return 8.0 * s[0] * s[1] * s[2]
    if part.kind == "capsule":
        return np.pi * s[0] ** 2 * 2 * s[1] + 4.0 / 3.0 * np.pi * s[0] ** 3
    if part.kind == "sphere":
        return 4.0 / 3.0 * np.pi * s[0] ** 3
    if part.kind == "prism":
        area = 0.5 * PRISM_SIDES * s[0] ** 2 * np.sin(2 * np.pi / PRISM_SIDES)
        return area * 2 * s[1]
    raise ValueError(f"unknown part kind {part.kind!r}")


def _prism_mesh(spec: mujoco.MjSpec, name: str, radius: float, half_height: float) -> None:
    ang = np.linspace(0.0, 2 * np.pi, PRISM_SIDES, endpoint=False)
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    verts = np.concatenate(
        [np.c_[ring, np.full(PRISM_SIDES, -half_height)], np.c_[ring, np.full(PRISM_SIDES, half_height)]]
    )
    spec.add_mesh(name=name, uservert=verts.ravel().tolist())


def _add_part(
    spec: mujoco.MjSpec,
    body: mujoco.MjsBody,
    prefix: str,
    part: Part,
    bits: tuple[int, int],
    mass: float | None = None,
    friction: float = 1.0,
) -> None:
    kw = dict(
        name=f"{prefix}_{part.name}",
        type=_geom_type(part.kind),
        pos=list(part.pos),
        quat=list(part.quat),
        rgba=list(part.rgba),
        contype=bits[0],
        conaffinity=bits[1],
        friction=[friction, 0.005, 0.0001],
    )
    if part.kind == "prism":
        mesh = f"{prefix}_{part.name}_mesh"
        _prism_mesh(spec, mesh, part.size[0], part.size[1])
        kw["meshname"] = mesh
    elif part.kind == "capsule":
        # size (radius, half length) along local x: MuJoCo capsules lie along z.
        q = quat_mul(np.array(part.quat), np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]))
        kw.update(size=[part.size[0], part.size[1], 0.0], quat=q.tolist())
    else:
        kw["size"] = list(part.size) + [0.0] * (3 - len(part.size))
    g = body.add_geom(**kw)
    if mass is not None:
        g.mass = mass


def _capsule_x(body: mujoco.MjsBody, name: str, length: float, radius: float, rgba: list[float]) -> None:
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0, 0, 0, length, 0, 0],
        size=[radius, 0, 0],
        rgba=rgba,
        contype=HAND_BITS[0],
        conaffinity=HAND_BITS[1],
        density=1000.0,
    )


def _tiny_inertial(body: mujoco.MjsBody) -> None:
    body.explicitinertial = True
    body.mass = 0.002
    body.inertia = [1e-7, 1e-7, 1e-7]


SKIN = [0.93, 0.78, 0.66, 1.0]
TIP_RGBA = [0.95, 0.55, 0.45, 1.0]


def _add_hand(spec: mujoco.MjSpec, parent: mujoco.MjsBody, hand: HandSpec, cfg: SceneConfig) -> mujoco.MjsBody:
    root = parent.add_body(name="hand", gravcomp=1.0)
    root.add_site(name="wrist", size=[0.006, 0, 0], rgba=[0.2, 0.2, 0.9, 0.6])
    root.add_site(name="palm", pos=list(hand.palm_pos), size=[0.006, 0, 0], rgba=[0.2, 0.9, 0.2, 0.6])
    root.add_geom(
        name="hand_palm",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=list(hand.palm_pos),
        quat=list(hand.palm_quat),
        size=list(hand.palm_half),
        rgba=SKIN,
        contype=HAND_BITS[0],
        conaffinity=HAND_BITS[1],
        mass=hand.mass_palm,
    )
    root.add_geom(
        name="hand_wrist_vis",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.025, 0, 0],
        rgba=SKIN,
        contype=0,
        conaffinity=0,
        mass=0.05,
    )
    bodies: dict[str | None, mujoco.MjsBody] = {None: root}
    tips = {bone: (f, off) for f, bone, off in hand.tips}
    for bone in hand.bones:
        body = bodies[bone.parent].add_body(name=bone.name, pos=list(bone.pos), gravcomp=1.0)
        n_joints = 0
        for seg in bone.segments:
            if isinstance(seg, FixedRot):
                if n_joints == 0:
                    body.quat = quat_mul(np.array(body.quat), np.array(seg.quat)).tolist()
                else:  # a constant rotation after a joint needs its own frame
                    _tiny_inertial(body)
                    body = body.add_body(name=f"{bone.name}_f{n_joints}", quat=list(seg.quat), gravcomp=1.0)
                    n_joints = 0
            else:
                lo, hi = sorted((seg.open_deg, seg.closed_deg))
                body.add_joint(
                    name=seg.name,
                    type=mujoco.mjtJoint.mjJNT_HINGE,
                    axis=list(seg.axis),
                    range=np.deg2rad([lo, hi]).tolist(),
                    armature=0.002,
                    damping=0.01,
                    limited=1,
                )
                n_joints += 1
        if bone.length > 0:
            _capsule_x(body, f"{bone.name}_geom", bone.length, hand.capsule_radius, SKIN)
        else:
            _tiny_inertial(body)
        if bone.name in tips:
            f, off = tips[bone.name]
            fname = FINGERS[f]
            body.add_geom(
                name=f"{fname}_tip",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                pos=list(off),
                size=[hand.tip_radius, 0, 0],
                rgba=TIP_RGBA,
                contype=HAND_BITS[0],
                conaffinity=HAND_BITS[1],
                density=1000.0,
            )
            body.add_site(name=f"{fname}_tip", pos=list(off), size=[0.003, 0, 0], rgba=[1, 0, 0, 0.5])
        bodies[bone.name] = body
    return root


def _add_finger_actuators(spec: mujoco.MjSpec, hand: HandSpec) -> None:
    for j in hand.joints:
        lo, hi = np.deg2rad(sorted((j.open_deg, j.closed_deg)))
        a = spec.add_actuator(name=j.name, target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=hand.finger_kp, dampratio=1.0)
        a.ctrlrange = [float(lo), float(hi)]
        a.ctrllimited = 1


def _look_quat(forward: np.ndarray, up_hint: np.ndarray) -> list[float]:
    """Camera quaternion looking along `forward` (MuJoCo cameras look along their -z)."""
    z = -forward / np.linalg.norm(forward)
    x = np.cross(up_hint, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.stack([x, y, z], axis=1).ravel())
    return q.tolist()


def build_spec(task: TaskSpec | str, hand: HandSpec | str, cfg: SceneConfig = SceneConfig()) -> mujoco.MjSpec:
    """The MjSpec of one task x hand scene (compile with `.compile()`)."""
    task = get_task(task) if isinstance(task, str) else task
    hand = get_hand(hand) if isinstance(hand, str) else hand
    spec = mujoco.MjSpec()
    spec.modelname = f"{task.name}__{hand.name}"
    spec.compiler.degree = False  # every angle in this package is in radians
    opt = spec.option
    opt.timestep = cfg.timestep
    opt.integrator = {
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
    }[cfg.integrator]
    opt.iterations, opt.ls_iterations = cfg.iterations, cfg.ls_iterations
    opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 960, 720
    spec.stat.center = list(task.object_pos)
    spec.stat.extent = 0.8

    wb = spec.worldbody
    wb.add_light(
        name="sun",
        pos=[0.0, -0.5, 2.5],
        dir=[0.0, 0.2, -1.0],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.7, 0.7, 0.7],
    )
    wb.add_light(name="fill", pos=[0.5, -1.0, 1.6], dir=[-0.3, 0.6, -0.6], diffuse=[0.3, 0.3, 0.3])
    wb.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3, 3, 0.05],
        rgba=[0.45, 0.47, 0.5, 1],
        contype=ENV_BITS[0],
        conaffinity=ENV_BITS[1],
    )
    wb.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=list(TABLE_CENTER),
        size=list(TABLE_HALF),
        rgba=[0.97, 0.97, 0.97, 1],
        contype=ENV_BITS[0],
        conaffinity=ENV_BITS[1],
    )

    tb = wb.add_body(name=task.target_name, pos=list(task.target_pos), quat=list(task.target_quat))
    for part in task.target_parts:
        _add_part(spec, tb, task.target_name, part, ENV_BITS)
    tb.add_site(name="target", size=[0.005, 0, 0], rgba=[0, 0, 1, 0.5])
    tb.add_site(name="goal", pos=list(task.goal.pos), size=[0.006, 0, 0], rgba=[0, 1, 0, 0.4])

    ob = wb.add_body(name=task.object_name, pos=list(task.object_pos), quat=list(task.object_quat))
    ob.add_freejoint(name="object_free")
    vol = np.array([part_volume(p) for p in task.object_parts])
    for part, v in zip(task.object_parts, vol):
        _add_part(
            spec, ob, "object", part, OBJECT_BITS, mass=task.object_mass * v / vol.sum(), friction=task.object_friction
        )
    ob.add_site(name="object", size=[0.005, 0, 0], rgba=[1, 1, 0, 0.5])

    hand_pos = np.add(task.object_pos, task.hand_start_offset).tolist()
    if cfg.wrist == "mocap":
        mocap = wb.add_body(name="wrist_target", mocap=True, pos=hand_pos, quat=list(HAND_REST_QUAT))
        mocap.add_site(name="wrist_target", size=[0.004, 0, 0], rgba=[0, 0, 0, 0])
        root = _add_hand(spec, wb, hand, cfg)
        root.pos, root.quat = hand_pos, list(HAND_REST_QUAT)
        root.add_freejoint(name="hand_free")
        spec.add_equality(
            name="wrist_weld",
            type=mujoco.mjtEq.mjEQ_WELD,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1="wrist_target",
            name2="hand",
            solref=list(cfg.wrist_weld_solref),
            data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0],
        )
    else:
        base = wb.add_body(name="wrist_base", pos=[0, 0, 0])
        root = _add_hand(spec, base, hand, cfg)
        for name, axis, kind in (
            ("wrist_x", [1, 0, 0], "slide"),
            ("wrist_y", [0, 1, 0], "slide"),
            ("wrist_z", [0, 0, 1], "slide"),
            ("wrist_yaw", [0, 0, 1], "hinge"),
            ("wrist_pitch", [0, 1, 0], "hinge"),
            ("wrist_roll", [1, 0, 0], "hinge"),
        ):
            jt = mujoco.mjtJoint.mjJNT_SLIDE if kind == "slide" else mujoco.mjtJoint.mjJNT_HINGE
            root.add_joint(name=name, type=jt, axis=axis, armature=0.01, damping=0.0)
            a = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            a.set_to_position(kp=cfg.wrist_kp_pos if kind == "slide" else cfg.wrist_kp_rot, dampratio=1.0)
    _add_finger_actuators(spec, hand)
    spec.add_equality(
        name="grasp_weld",
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1="hand",
        name2=task.object_name,
        active=False,
        solref=list(cfg.grasp_weld_solref),
        data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0],
    )

    # Cameras frame object, target and hand start: "overview" as the thesis camera (pitched
    # 24.3 deg down, §3.2), "side" from the front left.
    center = np.mean([task.object_pos, task.target_pos, hand_pos], axis=0)
    center[2] = task.object_pos[2]
    fwd = np.array([0.0, 0.911, -0.412])
    wb.add_camera(
        name="overview", pos=(center - 1.0 * fwd).tolist(), quat=_look_quat(fwd, np.array([0.0, 0.0, 1.0])), fovy=45.0
    )
    side = np.array([-0.8, 0.35, -0.45])
    side /= np.linalg.norm(side)
    wb.add_camera(
        name="side",
        pos=(center + [0, 0, 0.05] - 0.85 * side).tolist(),
        quat=_look_quat(side, np.array([0.0, 0.0, 1.0])),
        fovy=50.0,
    )
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.75, 0.82, 0.9],
        rgb2=[0.25, 0.3, 0.38],
        width=256,
        height=256,
    )
    return spec


def home_state(model: mujoco.MjModel, task: TaskSpec, hand: HandSpec, cfg: SceneConfig) -> dict[str, np.ndarray]:
    """qpos / ctrl / mocap of the 'home' keyframe: nominal spawn, hand at its start, fingers open."""
    d = mujoco.MjData(model)
    hand_pos = np.add(task.object_pos, task.hand_start_offset)
    open_targets = joint_targets(np.zeros(N_CHANNELS), channel_map(hand))
    for j, q in zip(hand.joints, open_targets):
        d.joint(j.name).qpos[:] = q
        d.actuator(j.name).ctrl[:] = q
    if cfg.wrist == "joints":
        for name, v in zip(("wrist_x", "wrist_y", "wrist_z"), hand_pos):
            d.joint(name).qpos[:] = v
            d.actuator(name).ctrl[:] = v
        d.joint("wrist_yaw").qpos[:] = np.pi / 2
        d.actuator("wrist_yaw").ctrl[:] = np.pi / 2
    return dict(
        qpos=d.qpos.copy(),
        ctrl=d.ctrl.copy(),
        mpos=model.body_pos[model.body_mocapid >= 0].copy() if cfg.wrist == "mocap" else np.zeros((0, 3)),
        mquat=model.body_quat[model.body_mocapid >= 0].copy() if cfg.wrist == "mocap" else np.zeros((0, 4)),
    )


def build_model(task: str, hand: str = "skeletal", cfg: SceneConfig = SceneConfig()) -> mujoco.MjModel:
    """Compiled model with a 'home' keyframe; cached per task, hand and `cfg.model_key()` (configs
    that differ only in controller settings share one model), so treat it as read-only."""
    return _build_model(task, hand, cfg.model_key())


@functools.lru_cache(maxsize=64)
def _build_model(task: str, hand: str, cfg: SceneConfig) -> mujoco.MjModel:
    t, h = get_task(task), get_hand(hand)
    spec = build_spec(t, h, cfg)
    model = spec.compile()
    home = home_state(model, t, h, cfg)
    key = spec.add_key(name="home", qpos=home["qpos"].tolist(), ctrl=home["ctrl"].tolist())
    if cfg.wrist == "mocap":
        key.mpos, key.mquat = home["mpos"].ravel().tolist(), home["mquat"].ravel().tolist()
    return spec.compile()


def to_xml(task: str, hand: str = "skeletal", cfg: SceneConfig = SceneConfig()) -> str:
    """MJCF text of a scene, for people and other tools (the builder is the source of truth)."""
    spec = build_spec(task, hand, cfg)
    spec.compile()
    return spec.to_xml()
