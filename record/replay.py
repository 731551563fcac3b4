"""Open-loop replay of a dataset's demos in CPU MuJoCo, the rules deciding the phase physically.

The hand is driven through each demo's recorded wrist poses and glove channels, one row per
0.2 s, the object spawned at the demo's reconstructed pose; the grasp/freeze/release rules of
mjx_scenes decide when the object is attached and released, as the thesis' replay did.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from mjx_scenes.builder import SceneConfig
from mjx_scenes.control import Command
from mjx_scenes.frames import quat_conj, quat_mul, quat_normalize
from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.render import Mp4Writer
from mjx_scenes.rules import GraspRules, first_step
from mjx_scenes.scene import make_scene
from mjx_scenes.success import classify_outcome, failed_tests

from .dataset import PHASE_REACH, Dataset, DatasetError, Demo

GRASP_AGREEMENT_ROWS = 2  # rows (5 Hz): a grasp within this of the recorded one agrees (the fits score the same)
SETTLE_STEPS = 5  # control steps after the last row, hand still, before the goal is judged
# ... and more, up to this many, while the object still moves (a can on its side rolling in its box, a knife
# still sliding): the goal is judged at rest where it comes to rest within 5 s, not mid-roll.
MAX_SETTLE_STEPS = 25


@dataclass
class ReplayResult:
    demo: str
    rows: int
    recorded_grasp_row: int
    grasp_row: int  # -1: never grasped in our VE
    release_row: int
    grasp_agrees: bool
    released: bool
    success: bool  # the goal holds at the end and the grasp rule fired on the way
    # the goal holds, but the grasp rule never fired: the object got there by finger contact alone
    # (pushed or carried between fingers), which the thesis' VE would not have counted as a grasp
    success_without_grasp: bool
    outcome: str  # success / success_without_grasp / never_grasped / never_released / dropped / misplaced / ...
    position_error: float
    fingers_at_grasp: list[str]
    # Where the release let the object go: its goal centre minus the goal (target frame, metres; z = how high
    # above its resting height) and its tilt, at the end of the release step; None when never released.
    # The evidence the targets are fitted on (tasks.py).
    release_offset: list[float] | None = None
    release_tilt_deg: float | None = None
    # Where the object ended, judged by the goal: its goal centre minus the goal (target frame, m), its tilt,
    # and which of the goal's tests failed (a "misplaced" object may be in place but tilted, or still moving).
    final_offset: list[float] | None = None
    final_tilt_deg: float | None = None
    failed_tests: list[str] | None = None
    settle_steps: int = SETTLE_STEPS  # control steps after the last row before the goal was judged


def _video(sim: CpuSim, path: str) -> Mp4Writer:
    return Mp4Writer(sim.model, sim.data, path, fps=int(round(1.0 / sim.scene.config.control_period)))


class _Viewer:
    """mujoco's passive viewer, synced once per control step at real time."""

    def __init__(self, sim: CpuSim):
        import mujoco.viewer

        self.sim, self.period = sim, sim.scene.config.control_period
        self.handle = mujoco.viewer.launch_passive(sim.model, sim.data)
        self.t = time.perf_counter()

    def frame(self) -> None:
        self.handle.sync()
        self.t += self.period
        time.sleep(max(0.0, self.t - time.perf_counter()))

    def close(self) -> None:
        self.handle.close()


REFERENCES = ("spawn", "object")
# How the hand moves between the 5 Hz rows (replay_dataset's wrist_motion).
WRIST_MOTIONS = ("glide", "snap")
# When the grasp fires: "rule" (our fingertips' touches, the default) or "recorded" (at the recorded grasp
# row, the object held where it spawned with the relative pose the recorded hand pose gives it, the object
# pinned until then): isolates the VE after the grasp (targets, release, placement) from our hand's grasp.
GRASP_AT = ("rule", "recorded")
# With the grasp at the recorded row, the fingers frozen (and summed by the release rule) are the thumb and
# every other fingertip this close to the object's surface then (the nearest one if none is).
RECORDED_GRASP_FINGER_TOL = 0.01  # m


def reach_command(demo: Demo, r: int, obj_pos: np.ndarray, obj_quat: np.ndarray) -> Command:
    """Row r of a reach phase re-read relative to the object where it is now, as the thesis' autopilot
    replay did (thesis-system.md §2.1.6: p_hand = p_ref - Δp, q_hand = q_rec ⊗ q_ref⁻¹, the reference
    the object's current pose before the grasp). The demo stores the rows resolved against the object's
    pose as recorded at that row (the spawn pose for imported demos, which do not record it); in our frame
    the re-reading is pos + (p_now - p_rec), quat ⊗ q_rec ⊗ q_now⁻¹. Unlike the thesis' replay there is no
    height floor for the hand (§2.1.6's clamp): the table's contacts stop it."""
    p0, q0 = np.asarray(demo.object_pos[r], dtype=float), np.asarray(demo.object_quat[r], dtype=float)
    quat = quat_normalize(quat_mul(quat_mul(demo.hand_quat[r], q0), quat_conj(obj_quat)))
    return Command(demo.hand_pos[r] + (obj_pos - p0), quat, demo.channels[r])


def recorded_grasp_fingers(tip_distance: np.ndarray, tol: float = RECORDED_GRASP_FINGER_TOL) -> np.ndarray:
    """(5,) the fingers a grasp forced at the recorded row freezes: the thumb, and the other fingertips within
    `tol` of the object (the nearest one where none is), as the thesis' rule needs the thumb and one more."""
    f = np.asarray(tip_distance, dtype=float) <= tol
    f[0] = True
    if not f[1:].any():
        f[1 + int(np.argmin(tip_distance[1:]))] = True
    return f


def replay_demo(
    sim: CpuSim,
    demo: Demo,
    name: str = "",
    video: Mp4Writer | _Viewer | None = None,
    reference: str = "spawn",
    grasp_at: str = "rule",
) -> ReplayResult:
    """reference: what the reach rows are relative to. "spawn": the object's spawn pose (the rows as
    imported, world poses); "object": the object's current pose, as the thesis' own replay read them,
    so a hand that nudges the object follows it (frozen at our grasp; manip rows stay on the target).
    grasp_at: GRASP_AT; "recorded" needs a sim whose rules never grasp by touch and that pins the object
    until the grasp (`replay_dataset` builds it)."""
    from mjx_scenes.hands import FINGERS

    if reference not in REFERENCES:
        raise ValueError(f"reference {reference!r}: one of {REFERENCES}")
    if grasp_at not in GRASP_AT:
        raise ValueError(f"grasp_at {grasp_at!r}: one of {GRASP_AT}")
    if grasp_at == "recorded" and not (sim.pin_until_grasp and sim.scene.rules.grasp_threshold == float("inf")):
        raise ValueError('grasp_at="recorded" needs a sim that pins the object and never grasps by touch')
    forced_row = demo.grasp_row - 1 if grasp_at == "recorded" else -1
    sim.reset(np.asarray(demo.info["spawn_pos"]), np.asarray(demo.info["spawn_quat"]))
    grasped, released = [], []
    fingers: list[str] = []
    at_release = None
    ref = None  # the object's pose at our grasp: the reach rows left are read against it
    for r in range(len(demo)):
        cmd = Command(demo.hand_pos[r], demo.hand_quat[r], demo.channels[r])
        if reference == "object" and demo.phase[r] == PHASE_REACH:
            cmd = reach_command(demo, r, *(sim.object_pose() if ref is None else ref))
        rep = sim.control_step(cmd)
        last = cmd
        if r == forced_row:  # the hand is where the recording's grasp fired
            sim.force_grasp(recorded_grasp_fingers(sim.tip_distances()), demo.channels[r])
            rep = rep._replace(grasped=True)
        if rep.grasped and reference == "object":
            ref = sim.object_pose()
        if rep.grasped:  # fires once (no re-grasp)
            fingers = [f for f, t in zip(FINGERS, sim.state.frozen) if t]
        if rep.released:
            at_release = sim.goal()
        grasped.append(rep.grasped)
        released.append(rep.released)
        if video is not None:
            video.frame()
        if rep.numerical_failure:
            break
    settle = 0
    for settle in range(MAX_SETTLE_STEPS + 1):  # the hand held where the last row put it
        if settle == MAX_SETTLE_STEPS or (settle >= SETTLE_STEPS and bool(sim.goal().at_rest)):
            break
        sim.control_step(last)
        if video is not None:
            video.frame()
    goal = sim.goal()
    grasp_row, release_row = first_step(grasped), first_step(released)
    # The recorded grasp row is the flagged last reach row (the grasp fired while the hand moved
    # there); -1 when the thesis never grasped.
    rec = demo.grasp_row - 1 if demo.grasp_row > 0 else -1
    outcome = classify_outcome(
        bool(goal.success),
        grasp_row >= 0,
        release_row >= 0,
        bool(goal.touching_target),
        bool(goal.fell_off),
        sim.numerical_failure,
    )
    no_grasp = outcome == "success" and grasp_row < 0
    outcome = "success_without_grasp" if no_grasp else outcome
    return ReplayResult(
        demo=name,
        rows=len(demo),
        recorded_grasp_row=rec,
        grasp_row=grasp_row,
        release_row=release_row,
        grasp_agrees=rec >= 0 and grasp_row >= 0 and abs(grasp_row - rec) <= GRASP_AGREEMENT_ROWS,
        released=release_row >= 0,
        success=outcome == "success",
        success_without_grasp=no_grasp,
        outcome=outcome,
        position_error=float(goal.position_error),
        fingers_at_grasp=fingers,
        release_offset=None if at_release is None else [round(float(v), 4) for v in at_release.offset],
        release_tilt_deg=None if at_release is None else round(float(at_release.tilt_deg), 1),
        settle_steps=settle,
        final_offset=[round(float(v), 4) for v in goal.offset],
        final_tilt_deg=round(float(goal.tilt_deg), 1),
        failed_tests=failed_tests(sim.scene.task, goal),
    )


def replay_dataset(
    path: str,
    demos: list[int] | None = None,
    progress: bool = True,
    video: str | None = None,
    viewer: bool = False,
    pin_until_grasp: bool = False,
    carry: str = SceneConfig.carry,
    reference: str = "spawn",
    grasp_at: str = "rule",
    touch_distance: float = SceneConfig.touch_distance,
    release_clear_s: float = SceneConfig.release_clear_s,
    wrist_motion: str = "snap",
    hand_fit: str | None = None,
    object_fit: str | None = None,
    object_mass: float | None = None,
) -> dict[str, Any]:
    """Replay demos (all by default) and summarise as the issue's replay table row.

    video: an MP4 path; the replayed demos are rendered into it one after another (CPU MuJoCo).
    carry: how the held object follows the hand (builder.SceneConfig.carry: kinematic or weld).
    reference: what the reach rows are read against (`replay_demo`): the spawn pose or the object now.
    grasp_at: "rule" or "recorded" (GRASP_AT): the grasp at the recorded row, the object pinned until then.
    touch_distance: how far beyond its sphere's surface a fingertip touches the object's parts, sensed by distance
    without pushing (SceneConfig.touch_distance, the VE's 5 mm; the closed loop shares it; 0: overlapping only).
    release_clear_s: how long after the release the hand touches nothing, so that the released object drops
    clear of it (SceneConfig.release_clear_s; 0: the hand's contacts stay on).
    wrist_motion: WRIST_MOTIONS: "snap" (the default: the hand is sent to each row's pose at the row's start, as
    the thesis' replay set it) or "glide" (it moves through each 0.2 s row at the row's pace, as the recorded hand
    moved continuously; SceneConfig.wrist_glide).
    hand_fit: a `record fit-hand --json` result: the dataset's hand as that fit has it (offset, turn, mapping,
    lengths; `record.fit_hand.hand_from_fit`), in place of the table's.
    object_fit: a `record fit-geometry --json` result: the task's object as that fit has it (from the design, the
    table's target and rest height; `record.fit_geometry.task_from_fit`), in place of the table's.
    object_mass: kg, the task's object at that mass (`mjx_scenes.tasks.with_object_mass`), in place of the table's.
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    ds = Dataset(path)
    idx = list(range(len(ds))) if demos is None else demos
    bad = [i for i in idx if not 0 <= i < len(ds)]
    if bad:
        raise DatasetError(f"{ds.path}: no demo {bad[0]}; it holds {len(ds)} demos (indices 0..{len(ds) - 1})")
    if grasp_at not in GRASP_AT:
        raise ValueError(f"grasp_at {grasp_at!r}: one of {GRASP_AT}")
    if wrist_motion not in WRIST_MOTIONS:
        raise ValueError(f"wrist_motion {wrist_motion!r}: one of {WRIST_MOTIONS}")
    forced = grasp_at == "recorded"
    rules = GraspRules(grasp_threshold=float("inf")) if forced else GraspRules()
    hand = ds.manifest.hand
    if hand_fit is not None:
        from .fit_hand import hand_from_fit

        hand = hand_from_fit(hand_fit, ds.manifest.hand)
    task = ds.manifest.task
    if object_fit is not None:
        from .fit_geometry import task_from_fit

        task = task_from_fit(object_fit, ds.manifest.task)
    if object_mass is not None:
        from mjx_scenes.tasks import with_object_mass

        task = with_object_mass(task, object_mass)
    scene = make_scene(
        task,
        hand,
        SceneConfig(
            control_period=ds.manifest.sample_period,
            carry=carry,
            touch_distance=touch_distance,
            release_clear_s=release_clear_s,
            wrist_glide=wrist_motion == "glide",
        ),
        rules,
    )
    sim = CpuSim(scene, pin_until_grasp=pin_until_grasp or forced)
    results = []
    vid = _video(sim, video) if video else (_Viewer(sim) if viewer else None)
    try:
        for i in tqdm(idx, desc="replay", unit="demo", disable=not progress):
            entry = ds.manifest.demos[i]
            results.append(replay_demo(sim, ds.load(i), entry["name"], vid, reference, grasp_at))
    finally:
        if vid is not None:
            vid.close()
    counted = [r for r in results if r.recorded_grasp_row >= 0]
    n = max(1, len(counted))
    offsets = np.array([r.release_offset for r in counted if r.release_offset is not None]).reshape(-1, 3)
    tilts = [r.release_tilt_deg for r in counted if r.release_tilt_deg is not None]
    spread = (
        None
        if not len(offsets)
        else dict(
            n=len(offsets),
            **{f"offset_p{q}": np.percentile(offsets, q, axis=0).round(4).tolist() for q in (10, 50, 90)},
            tilt_deg_p50=round(float(np.median(tilts)), 1),
        )
    )
    outcomes: dict[str, int] = {}
    for r in counted:
        outcomes[r.outcome] = outcomes.get(r.outcome, 0) + 1
    return dict(
        dataset=str(path),
        task=ds.manifest.task,
        hand=ds.manifest.hand,
        demos=len(results),
        pin_until_grasp=pin_until_grasp or forced,
        carry=carry,
        reference=reference,
        grasp_at=grasp_at,
        touch_distance=touch_distance,
        release_clear_s=release_clear_s,
        wrist_motion=wrist_motion,
        hand_fit=hand_fit,
        hand_model=hand,
        object_fit=object_fit,
        object_mass=scene.task.object_mass,
        task_model=task,
        excluded_never_grasped_in_thesis=len(results) - len(counted),
        grasp_agreement=round(sum(r.grasp_agrees for r in counted) / n, 4),
        grasped=round(sum(r.grasp_row >= 0 for r in counted) / n, 4),
        released=round(sum(r.released for r in counted) / n, 4),
        success=round(sum(r.success for r in counted) / n, 4),
        success_without_grasp=round(sum(r.success_without_grasp for r in counted) / n, 4),
        outcomes=outcomes,
        release=spread,
        seconds=round(time.perf_counter() - t0, 2),
        video=video,
        per_demo=[asdict(r) for r in results],
    )
