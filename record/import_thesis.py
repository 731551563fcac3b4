"""Import a folder of the thesis' recordings (reachN.txt / manipN.txt pairs) into our dataset format.

Per demo (thesis-system.md §0, §1.2, §1.7):
* Unity -> MuJoCo frame (positions (x, z, y), quaternions (w, -x, -z, -y): product preserving);
* the leading zero row of the reach file is dropped (re-added on export), flags kept;
* the manip reference is the target's start pose; the target is fixed;
* the object's spawn relative to the target: target - object = first manip row - last reach row
  (Δp), and q_obj = q_tgt ⊗ q_manip⁻¹ ⊗ q_reach from the two rows around the grasp (the hand
  barely moves in between); while held the object is carried with the hand (Unity did not record it);
* Unity's model frames (`unity_frames`, constant per task) and the world position of Unity's
  target origin (`anchor`) are inferred from the whole folder: the hand's usual start orientation
  is the smallest turn of the rig's rest pose that leaves both model frames axis-aligned up to a
  yaw (`estimate_hand_start`), and the median object spawn lands on the task's nominal spawn.

A demo that cannot be read is skipped and reported with file and line; oddities are counted; empty
manip files and byte-identical demos (a recording saved twice) are reported. Demos already written
stay written whatever happens later (atomic files, manifest last); an import that writes no demo
creates no dataset and leaves an existing one as it was.
"""

from __future__ import annotations

import re
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjx_scenes.frames import (
    HAND_REST_QUAT,
    IDENTITY_QUAT,
    axis_angle_quat,
    quat_conj,
    quat_mean,
    quat_mul,
    quat_normalize,
    quat_rotate,
    unity_pos_to_mujoco,
    unity_quat_to_mujoco,
)
from mjx_scenes.tasks import get_task

from .calibration import THESIS_CALIBRATION
from .dataset import (
    PHASE_MANIP,
    PHASE_REACH,
    TOUCH_UNKNOWN,
    Dataset,
    DatasetError,
    Demo,
)
from .iteration import CHANNELS, DELTA_P
from .iteration import QUAT as QUAT_XYZW  # the same columns; a thesis file holds Unity's x, y, z, w there
from .thesis_format import (
    FLAG,
    N_VALUES,
    ThesisFile,
    ThesisFormatError,
    read_thesis_file,
)

_NAME = re.compile(r"^(reach|manip)(\d+)\.txt$")


@dataclass
class ImportReport:
    folder: str
    out: str
    task: str
    hand: str
    haptic: bool | None
    pairs_found: int = 0
    imported: int = 0
    already_present: int = 0
    never_grasped: list[str] = field(default_factory=list)
    skipped: list[dict[str, Any]] = field(default_factory=list)
    empty_manip: list[str] = field(default_factory=list)  # manip files with no iteration (imported as never grasped)
    duplicates: list[dict[str, Any]] = field(default_factory=list)  # byte-identical demos: {demos, files}
    notes: dict[str, int] = field(default_factory=dict)
    note_examples: list[str] = field(default_factory=list)
    unity_frames: dict[str, list[float]] = field(default_factory=dict)
    hand_start_fit: dict[str, float] = field(default_factory=dict)
    anchor: list[float] = field(default_factory=list)
    seconds: float = 0.0


@dataclass
class _Raw:
    number: int
    reach: ThesisFile
    manip: ThesisFile | None


def find_pairs(folder: Path) -> tuple[list[tuple[int, Path | None, Path | None]], list[str]]:
    """(number, reach, manip) for every demo number in the folder, and unrelated file names."""
    found: dict[int, dict[str, Path]] = {}
    other = []
    for p in sorted(folder.iterdir()):
        m = _NAME.match(p.name)
        if not m:
            other.append(p.name)
            continue
        found.setdefault(int(m.group(2)), {})[m.group(1)] = p
    return [(n, d.get("reach"), d.get("manip")) for n, d in sorted(found.items())], other


def _phi_q(rows: np.ndarray) -> np.ndarray:
    """Recorded quaternions in our axes, not renormalised (|q| - 1 <= 7e-7 in the data), so that
    the thesis values come back bit-exact in float32."""
    return unity_quat_to_mujoco(rows[:, QUAT_XYZW])


def _phi_p(rows: np.ndarray) -> np.ndarray:
    return unity_pos_to_mujoco(rows[:, DELTA_P])


def _real_reach(raw: _Raw) -> np.ndarray:
    rows = raw.reach.rows
    return rows[1:] if len(rows) and not rows[0].any() else rows


def _transition(raw: _Raw) -> tuple[np.ndarray, np.ndarray] | None:
    """(q_manip⁻¹ ⊗ q_reach, target - object in our axes) at the grasp, or None if never grasped."""
    if raw.manip is None or len(raw.manip.rows) == 0 or len(_real_reach(raw)) == 0:
        return None
    last_r, first_m = raw.reach.rows[-1:], raw.manip.rows[:1]
    q_rel = quat_normalize(quat_mul(quat_conj(_phi_q(first_m)), _phi_q(last_r))[0])
    return q_rel, (_phi_p(first_m) - _phi_p(last_r))[0]


@dataclass(frozen=True)
class FrameSamples:
    """Per grasped demo: the first real reach quaternion, q_manip⁻¹ ⊗ q_reach at the grasp, target - object."""

    first: np.ndarray  # (n, 4)
    q_rel: np.ndarray  # (n, 4)
    t_minus_o: np.ndarray  # (n, 3)


def frame_samples(raws: list[_Raw]) -> FrameSamples:
    first, q_rel, off = [], [], []
    for raw in raws:
        tr = _transition(raw)
        if tr is not None:
            first.append(_phi_q(_real_reach(raw)[:1])[0])
            q_rel.append(tr[0])
            off.append(tr[1])
    return FrameSamples(np.reshape(first, (-1, 4)), np.reshape(q_rel, (-1, 4)), np.reshape(off, (-1, 3)))


def infer_frames(
    samples: FrameSamples, task_name: str, hand_start: tuple[float, ...] = HAND_REST_QUAT
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Unity model frames (object, target) and the world position of Unity's target origin.

    `hand_start`: the average world orientation of the hand at each demo's first row; the rig's
    rest pose by default (§1.7's assumption, good to about ±10°: in cubeFit, whose cube is
    unrotated, it leaves an 11.8° roll).
    """
    task = get_task(task_name)
    if len(samples.first) == 0:
        return (
            {"object": np.array(IDENTITY_QUAT), "target": np.array(IDENTITY_QUAT)},
            np.asarray(task.target_pos, dtype=float),
        )
    start = np.broadcast_to(np.asarray(hand_start, dtype=float), samples.first.shape)
    q_o = quat_mul(quat_conj(start), samples.first)  # the hand at its usual start orientation
    q_t = quat_mean(quat_mul(q_o, quat_conj(samples.q_rel)))
    c_tgt = quat_mul(quat_conj(np.asarray(task.target_quat, dtype=float)), q_t)
    q_o_given_t = quat_mul(
        np.broadcast_to(quat_conj(np.asarray(task.object_quat, dtype=float)), samples.q_rel.shape),
        quat_mul(np.broadcast_to(q_t, samples.q_rel.shape), samples.q_rel),
    )
    c_obj = quat_mean(q_o_given_t)
    anchor = np.asarray(task.object_pos, dtype=float) + np.median(samples.t_minus_o, axis=0)
    return {"object": c_obj, "target": c_tgt}, anchor


def _axis_aligned_tilt_deg(c: np.ndarray) -> float:
    """How far frame c is from "axis-aligned up to a yaw": the angle between world up, seen in c,
    and the nearest of c's axes (Unity scenes place models with 90° turns and a yaw)."""
    up_in_c = quat_rotate(quat_conj(c), np.array([0.0, 0.0, 1.0]))
    return float(np.degrees(np.arccos(np.clip(np.max(np.abs(up_in_c)), -1.0, 1.0))))


def estimate_hand_start(samples: FrameSamples, task_name: str) -> tuple[tuple[float, ...], dict[str, float]]:
    """The hand's usual start orientation for this set: the smallest turn δ of the rig's rest pose
    that makes the inferred Unity frames of object and target axis-aligned up to a yaw.

    With the rest pose itself the unrotated cube of cubeFit comes out tilted by 12° (§1.7's
    residual); such a tilt turns every reconstructed hand pose by δ in its own frame, which moves
    the fingertips by ~3 cm at the grasp. Returns the orientation and the residual tilts (deg).
    """
    from scipy.optimize import minimize

    rest = np.asarray(HAND_REST_QUAT)

    def start(rv: np.ndarray) -> np.ndarray:
        ang = float(np.linalg.norm(rv))
        d = np.array(IDENTITY_QUAT) if ang < 1e-12 else axis_angle_quat(rv / ang, ang)
        return quat_mul(rest, d)

    def cost(rv: np.ndarray) -> float:
        f, _ = infer_frames(samples, task_name, tuple(start(rv)))
        tilt = _axis_aligned_tilt_deg(f["object"]) ** 2 + _axis_aligned_tilt_deg(f["target"]) ** 2
        return tilt + 0.02 * float(np.degrees(np.linalg.norm(rv))) ** 2  # the smallest δ that does it

    res = minimize(cost, np.zeros(3), method="Nelder-Mead", options=dict(xatol=1e-4, fatol=1e-4, maxiter=400))
    q = start(res.x)
    f, _ = infer_frames(samples, task_name, tuple(q))
    return tuple(float(v) for v in q), dict(
        turn_deg=round(float(np.degrees(np.linalg.norm(res.x))), 2),
        object_tilt_deg=round(_axis_aligned_tilt_deg(f["object"]), 2),
        target_tilt_deg=round(_axis_aligned_tilt_deg(f["target"]), 2),
    )


def build_demo(raw: _Raw, task_name: str, frames: dict[str, np.ndarray], anchor: np.ndarray) -> Demo:
    """One demo in our scene's frame (see the module docstring)."""
    task = get_task(task_name)
    reach = _real_reach(raw)
    notes = [n.kind for n in raw.reach.notes] + ([n.kind for n in raw.manip.notes] if raw.manip else [])
    if len(reach) == 0:
        raise ThesisFormatError(raw.reach.path, 1, "reach file holds no iteration after its zero row")
    manip = raw.manip.rows if raw.manip is not None else np.zeros((0, N_VALUES))
    q_tgt = quat_mul(np.asarray(task.target_quat, dtype=float), frames["target"])  # Unity target in our axes
    tr = _transition(raw)
    dz = 0.0
    if tr is None:
        p_obj = np.asarray(task.object_pos, dtype=float)
        q_obj_unity = quat_mul(np.asarray(task.object_quat, dtype=float), frames["object"])
        notes.append("never_grasped_object_at_nominal_spawn")
    else:
        q_rel, t_minus_o = tr
        p_obj = anchor - t_minus_o
        # The object rests on the table: its reconstructed height carries the hand's motion between
        # the last reach and first manip rows (up to ~2 cm, §1.7), so the resting height replaces it
        # (the reach rows move with it: Δp, and so the round trip, is unchanged).
        dz = float(p_obj[2] - task.object_pos[2])
        p_obj = np.array([p_obj[0], p_obj[1], task.object_pos[2]])
        q_obj_unity = quat_mul(q_tgt, q_rel)
    q_obj = quat_mul(q_obj_unity, quat_conj(frames["object"]))

    hand_pos_r = p_obj - _phi_p(reach)
    hand_quat_r = quat_mul(_phi_q(reach), quat_conj(q_obj_unity))
    hand_pos_m = anchor - _phi_p(manip)
    hand_quat_m = quat_mul(_phi_q(manip), quat_conj(q_tgt))
    n_r, n_m = len(reach), len(manip)
    obj_pos = np.tile(p_obj, (n_r + n_m, 1))
    obj_quat = np.tile(q_obj, (n_r + n_m, 1))
    if n_m:  # carried with the hand from the grasp row on (Unity did not record it)
        rel_p = quat_rotate(quat_conj(hand_quat_r[-1]), p_obj - hand_pos_r[-1])
        rel_q = quat_mul(quat_conj(hand_quat_r[-1]), q_obj)
        obj_pos[n_r:] = hand_pos_m + quat_rotate(hand_quat_m, np.broadcast_to(rel_p, (n_m, 3)))
        obj_quat[n_r:] = quat_mul(hand_quat_m, np.broadcast_to(rel_q, (n_m, 4)))
    rows = np.concatenate([reach, manip])
    n = len(rows)
    return Demo(
        hand_pos=np.concatenate([hand_pos_r, hand_pos_m]),
        hand_quat=np.concatenate([hand_quat_r, hand_quat_m]),
        object_pos=obj_pos,
        object_quat=obj_quat,
        target_pos=np.tile(anchor, (n, 1)),
        target_quat=np.tile(np.asarray(task.target_quat, dtype=float), (n, 1)),
        channels=rows[:, CHANNELS],
        phase=np.r_[np.full(n_r, PHASE_REACH), np.full(n_m, PHASE_MANIP)],
        touch=np.full((n, 5), TOUCH_UNKNOWN),
        flag=rows[:, FLAG],
        info=dict(
            source_number=raw.number,
            reach_file=Path(raw.reach.path).name,
            manip_file=Path(raw.manip.path).name if raw.manip else None,
            spawn_pos=p_obj.tolist(),
            spawn_quat=q_obj.tolist(),
            notes=sorted(set(notes)),
            spawn_z_reconstructed_minus_rest=round(dz, 5),
            object_pose_while_held="carried with the hand (not recorded by the thesis)",
        ),
    )


def find_duplicates(pairs: list[tuple[int, Path | None, Path | None]]) -> list[dict[str, Any]]:
    """Demos whose reach and manip files are byte-identical to an earlier demo's (a recording
    saved twice): [{demos: [first, copy], files: [reach, reach copy, manip, manip copy]}]."""
    import hashlib

    def digest(p: Path | None) -> str | None:
        return hashlib.sha256(p.read_bytes()).hexdigest() if p is not None else None

    first: dict[tuple[str | None, str | None], tuple[int, Path | None, Path | None]] = {}
    out = []
    for number, reach, manip in pairs:
        if reach is None:
            continue
        key = (digest(reach), digest(manip))
        if key in first:
            n0, r0, m0 = first[key]
            out.append(dict(demos=[n0, number], files=[str(r0), str(reach)] + ([str(m0), str(manip)] if manip else [])))
        else:
            first[key] = (number, reach, manip)
    return out


def import_thesis(
    folder: str | Path,
    out: str | Path,
    task: str,
    hand: str = "skeletal",
    haptic: bool | None = None,
    resume: bool = False,
    progress: bool = True,
) -> ImportReport:
    """Import every demo of `folder` into the dataset `out`; returns the report (never raises per demo)."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    folder, out = Path(folder), Path(out)
    if not folder.is_dir():
        raise DatasetError(f"{folder}: not a folder")
    pairs, _ = find_pairs(folder)
    report = ImportReport(
        folder=str(folder), out=str(out), task=get_task(task).name, hand=hand, haptic=haptic, pairs_found=len(pairs)
    )
    existing = (out / "manifest.json").exists()
    if existing and not resume:
        raise DatasetError(f"{out}: a dataset already exists here (refusing to overwrite it)")
    if existing:
        m = Dataset(out).manifest
        if m.task != task or m.hand != hand:
            raise DatasetError(f"{out}: existing dataset is {m.task}/{m.hand}, not {task}/{hand}")
    report.duplicates = find_duplicates(pairs)
    raws: list[_Raw] = []
    counts: Counter[str] = Counter()
    for number, reach_path, manip_path in tqdm(pairs, desc="reading", unit="demo", disable=not progress):
        if reach_path is None:
            report.skipped.append(dict(demo=number, file=str(manip_path), line=0, problem="no reach file"))
            continue
        try:
            reach = read_thesis_file(reach_path, expect_leading_zero=True)
            manip = read_thesis_file(manip_path) if manip_path is not None else None
        except ThesisFormatError as e:
            report.skipped.append(dict(demo=number, file=e.path, line=e.line, problem=e.problem))
            continue
        if manip_path is None:
            counts["missing_manip_file"] += 1
        elif len(manip.rows) == 0:
            report.empty_manip.append(str(manip_path))
        for nt in reach.notes + (manip.notes if manip else []):
            counts[nt.kind] += 1
            if len(report.note_examples) < 20:
                report.note_examples.append(f"{nt.path}:{nt.line}: {nt.message}")
        raws.append(_Raw(number, reach, manip))
    samples = frame_samples(raws)
    hand_start, fit = estimate_hand_start(samples, task) if len(samples.first) else (HAND_REST_QUAT, {})
    frames, anchor = infer_frames(samples, task, hand_start)
    source = dict(
        folder=str(folder.resolve()),
        format="thesis text (reachN.txt / manipN.txt)",
        origin="github.com/alexamor/Thesis GloveVRDemo/Assets/Recordings (as given)",
    )
    ds = Dataset(out) if existing else None
    done = {d["name"] for d in ds.manifest.demos} if ds else set()
    duplicate_of = {b: a for dup in report.duplicates for a, b in [dup["demos"]]}
    for raw in tqdm(raws, desc="writing", unit="demo", disable=not progress):
        name = f"demo_{raw.number:05d}"
        if name in done:
            report.already_present += 1
            continue
        try:
            demo = build_demo(raw, task, frames, anchor)
        except (ThesisFormatError, DatasetError) as e:
            report.skipped.append(
                dict(demo=raw.number, file=raw.reach.path, line=getattr(e, "line", 0), problem=str(e))
            )
            continue
        if raw.number in duplicate_of:
            demo.info["duplicate_of"] = f"demo_{duplicate_of[raw.number]:05d}"
            demo.info["notes"] = sorted(set(demo.info["notes"]) | {"byte_identical_duplicate"})
        if report.imported == 0:  # the dataset is made (or its provenance updated) with its first new demo:
            # an import that writes nothing leaves nothing behind, and an existing dataset untouched
            ds = ds or Dataset.create(
                out, task=task, hand=hand, haptic=haptic, source=source, calibration=THESIS_CALIBRATION.to_json()
            )
            ds.manifest.provenance.update(
                hand_start=list(hand_start),
                hand_start_fit=fit,
                unity_frames={k: v.tolist() for k, v in frames.items()},
                unity_target_origin_world=anchor.tolist(),
                importer="record import-thesis",
            )
            ds._write_manifest()
        ds.add(demo, name)
        report.imported += 1
        if demo.grasp_row < 0:
            report.never_grasped.append(name)
    report.notes = dict(counts)
    report.hand_start_fit = fit
    report.unity_frames = {k: v.round(6).tolist() for k, v in frames.items()}
    report.anchor = anchor.round(6).tolist()
    report.seconds = round(time.perf_counter() - t0, 2)
    return report
