"""Fit a task's object geometry to a dataset: where must the object's surface be so that our hand,
driven through the recorded reach rows, touches it with the thumb and another fingertip at the
recorded grasp row (and not long before)?

Kinematics only (no physics): every reach row's fingertip positions and hand-body points are computed
once in the object's frame, then a grid over a rigid shift (dx, dy, dz), a yaw of the parts about the
object origin and a uniform size scale of the task's parts as designed is scored over the whole set (never
one demo) by the fraction of demos that are *consistent*:
* the predicted first grasp (thumb + another tip) lies within ±2 rows of the recorded one, and
* before it, no part of our hand's body (phalanges, palm) is inside the object deeper than `BODY_TOL`.

Why the second: a free object that the hand enters before its thumb and a finger close on it is shoved
away, in our physics as in Unity's, so the human whose rows these are cannot have been there. Scored on the
tips alone, the fits of the 5th session had the fingers of every mug demo 3-5 cm inside the mug at the grasp
(a mug 1.5x as wide): 80 % tip agreement, 0 % consistent, and 0 % of the free replays succeeded.
`body_tol=None` scores the tips alone (the earlier fits). The release rows give the target shift: where,
in the target's frame, the objects were when the hand opened.

The kinematic grasp rule here counts a tip as touching where it overlaps the parts (`margin` 0), as the VE did
until the 25th session. The task table's fitted objects, the hand's offset (record.fit_hand) and Vizzy's tip radius
were fitted that way; the VE's touch now reaches SceneConfig.touch_distance (5 mm) further, and those fits were not
redone under it (`margin=` takes it, for a refit).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjx_scenes.hands import hand_digest
from mjx_scenes.part_distance import object_distance
from mjx_scenes.scene import make_scene
from mjx_scenes.tasks import Fit, Part, lowest_z

from .dataset import Dataset, DatasetError
from .fit_report import fit_report
from .hand_tips import body_radii, hand_points_world, in_frame
from .replay import GRASP_AGREEMENT_ROWS as AGREEMENT_ROWS  # one tolerance: a replay's grasp agrees within it

# m: how deep our hand's body may be inside the object before the grasp (a capsule's radius is 8 mm). Deeper,
# a free object is shoved away. Measured on mugPlace (free replays): 0 % success with the tips-only fit,
# 34 % with the fit at this tolerance.
BODY_TOL = 0.01
SHIFTS = np.arange(-0.08, 0.0801, 0.02)
FINE = np.arange(-0.01, 0.0101, 0.005)
YAWS_DEG = (0.0, 45.0, 90.0, 135.0)
SCALES = (0.6, 0.8, 1.0, 1.25, 1.5, 1.8)


@dataclass(frozen=True)
class TipTracks:
    """Fingertip and hand-body points over each grasped demo's reach rows, in the object's frame at spawn."""

    tips: list[np.ndarray]  # per demo (rows, 5, 3)
    grasp_rows: np.ndarray  # per demo: the recorded grasp row (index of the last reach row)
    tip_radius: float
    body: list[np.ndarray] = field(default_factory=list)  # per demo (rows, P, 3): hand_points_world's body
    body_radius: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (P,)

    def subset(self, idx: np.ndarray) -> TipTracks:
        return TipTracks(
            [self.tips[i] for i in idx],
            self.grasp_rows[idx],
            self.tip_radius,
            [self.body[i] for i in idx] if len(self.body) else [],
            self.body_radius,
        )


def tip_tracks(path: str, hand: str | None = None) -> TipTracks:
    """The fingertips and body points of every grasped demo up to its grasp row, in the spawned object's frame,
    placed by the dataset's hand or by `hand` (a table name: an earlier hand a fit was made against, say)."""
    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, hand or ds.manifest.hand)
    tips, body, rows = [], [], []
    for demo in ds:
        g = demo.grasp_row - 1
        if g < 0:
            continue
        t, b = hand_points_world(scene, demo, range(g + 1))
        tips.append(in_frame(t, demo.object_pos[0], demo.object_quat[0]))
        body.append(in_frame(b, demo.object_pos[0], demo.object_quat[0]))
        rows.append(g)
    return TipTracks(tips, np.array(rows), scene.hand.tip_radius, body, body_radii(scene))


def first_grasp_rows(
    points: np.ndarray, seg: np.ndarray, parts: tuple[Part, ...], tip_radius: float, margin: float = 0.0
) -> np.ndarray:
    """The grasp rule on kinematic tips: per demo, the first row where the thumb and another tip touch
    the parts (-1: never). points: every demo's rows stacked (rows, 5, 3), object frame; seg: the demos'
    row offsets (n + 1)."""
    return first_touch_rows(object_distance(points, parts), seg, tip_radius, margin)


def first_touch_rows(dist: np.ndarray, seg: np.ndarray, tip_radius: float, margin: float = 0.0) -> np.ndarray:
    """`first_grasp_rows` from the tips' distances to the object (rows, 5): what a fit over several sets, each
    with its own object, shares."""
    touch = dist <= tip_radius + margin  # a missing (inf) tip never touches
    fires = touch[:, 0] & touch[:, 1:].any(-1)
    counts = np.diff(seg)
    demo = np.repeat(np.arange(len(counts)), counts)
    row = np.arange(len(fires)) - np.repeat(seg[:-1], counts)  # the row's number within its demo
    out = np.full(len(counts), -1)
    hit_demo, first = np.unique(demo[fires], return_index=True)  # rows are in demo order: each demo's first hit
    out[hit_demo] = row[fires][first]
    return out


def predicted_grasp_rows(tracks: TipTracks, parts: tuple[Part, ...], margin: float = 0.0) -> np.ndarray:
    """Per demo, the first reach row where the thumb and another tip touch the parts (-1: never)."""
    seg = np.r_[0, np.cumsum([len(t) for t in tracks.tips])]
    return first_grasp_rows(np.concatenate(tracks.tips), seg, parts, tracks.tip_radius, margin)


def grasp_agrees(pred: np.ndarray, grasp_rows: np.ndarray) -> np.ndarray:
    """Per demo, whether the predicted grasp lies within ±AGREEMENT_ROWS of the recorded one (fit-geometry's and
    fit-hand's grasp test)."""
    return (pred >= 0) & (np.abs(pred - grasp_rows) <= AGREEMENT_ROWS)


def deeper_than(depth: np.ndarray, tol: float, counts: np.ndarray) -> np.ndarray:
    """Per demo, whether any body point is inside the object deeper than `tol` at any of its rows: `depth` (rows,
    P) the points' depths (radius - distance), the demos' rows stacked, `counts` rows each (all > 0). The body
    test's reduction, whichever of the hand or the object a fit moves."""
    return np.logical_or.reduceat((depth > tol).any(-1), np.r_[0, np.cumsum(counts)][:-1])


def body_inside(tracks: TipTracks, parts: tuple[Part, ...], before: np.ndarray, tol: float) -> np.ndarray:
    """Per demo, whether our hand's body is inside the parts deeper than `tol` at some row before
    `before` (the demo's predicted grasp row; a demo with before <= 0 is never inside)."""
    idx = np.flatnonzero(before > 0)
    out = np.zeros(len(before), dtype=bool)
    if len(idx) == 0 or len(tracks.body_radius) == 0:
        return out
    pts = np.concatenate([tracks.body[i][: before[i]] for i in idx])
    depth = tracks.body_radius - object_distance(pts, parts)
    out[idx] = deeper_than(depth, tol, before[idx])
    return out


def consistent(tracks: TipTracks, parts: tuple[Part, ...], body_tol: float | None = BODY_TOL) -> np.ndarray:
    """Per demo: the predicted grasp within ±AGREEMENT_ROWS of the recorded one and, unless body_tol is None,
    our hand's body not inside the object deeper than body_tol before it."""
    pred = predicted_grasp_rows(tracks, parts)
    ok = grasp_agrees(pred, tracks.grasp_rows)
    if body_tol is None or not ok.any():
        return ok
    return ok & ~body_inside(tracks, parts, np.where(ok, pred, 0), body_tol)


def agreement(tracks: TipTracks, parts: tuple[Part, ...], body_tol: float | None = None) -> float:
    """The share of consistent demos (`consistent`); body_tol=None: the tips alone."""
    return float(np.mean(consistent(tracks, parts, body_tol))) if len(tracks.tips) else 0.0


def kfold_splits(n: int, folds: int, seed: int = 0, where: str = "") -> list[tuple[int, np.ndarray, np.ndarray]]:
    """The held-out validation's folds of n demos (shared by fit_geometry and fit_hand): (k, train, test)
    index arrays, test = every folds-th demo of one seeded shuffle."""
    if n < folds:
        raise DatasetError(f"{where}{n} grasped demos, fewer than the {folds} folds of the validation")
    order = np.random.default_rng(seed).permutation(n)
    tests = [np.sort(order[k::folds]) for k in range(folds)]
    return [(k, np.setdiff1d(np.arange(n), t), t) for k, t in enumerate(tests)]


@dataclass(frozen=True)
class Grid:
    """The coarse search's candidates (the fine stages refine around its best)."""

    shifts: tuple[float, ...] = tuple(SHIFTS)
    yaws_deg: tuple[float, ...] = YAWS_DEG
    scales: tuple[float, ...] = SCALES


def fit_object(
    tracks: TipTracks, parts: tuple[Part, ...], body_tol: float | None = BODY_TOL, grid: Grid = Grid()
) -> dict[str, Any]:
    """Grid search (coarse, then fine around the best) of shift, yaw and scale of the parts as designed,
    scored by `agreement` at body_tol; ties keep the smaller change. The tips-only agreement bounds the
    consistent one from above, so the body test runs only where the tips could beat the best so far."""

    def search(shifts_xyz, yaws, scales):
        best = (-1.0, None)
        for (dx, dy, dz), yaw, sc in itertools.product(shifts_xyz, yaws, scales):
            cand = Fit((dx, dy, dz), yaw, sc).parts(parts)
            cost = abs(dx) + abs(dy) + abs(dz) + abs(sc - 1.0) * 0.01 + yaw * 1e-5
            a = agreement(tracks, cand)
            if body_tol is not None and a > best[0] - 1e-9:
                a = agreement(tracks, cand, body_tol)
            if a > best[0] + 1e-9 or (abs(a - best[0]) <= 1e-9 and cost < best[1][0]):
                best = (a, (cost, (dx, dy, dz), yaw, sc))
        return best

    a0 = agreement(tracks, parts, body_tol)
    t0 = agreement(tracks, parts)
    g = grid.shifts
    _, (_, shift, yaw, sc) = search(itertools.product(g, g, g), grid.yaws_deg, grid.scales)
    fine = [tuple(np.array(shift) + np.array(f)) for f in itertools.product(FINE, FINE, FINE)]
    a2, (_, shift, yaw, sc2) = search(fine, (yaw,), tuple(sc * f for f in (0.9, 1.0, 1.1)))
    finer = [tuple(np.array(shift) + np.array(f)) for f in itertools.product(FINE / 2.5, FINE / 2.5, FINE / 2.5)]
    a2, (_, shift, yaw, sc2) = search(finer, (yaw,), (sc2,))
    fitted = Fit(tuple(shift), yaw, float(sc2)).parts(parts)
    return dict(
        agreement_before=round(a0, 4),
        agreement_after=round(a2, 4),
        tip_agreement_before=round(t0, 4),
        tip_agreement_after=round(agreement(tracks, fitted), 4),
        shift=[round(float(v), 4) for v in shift],
        yaw_deg=yaw,
        scale=round(float(sc2), 4),
        parts=fitted,
    )


def held_out(
    tracks: TipTracks,
    design: tuple[Part, ...],
    table: tuple[Part, ...],
    body_tol: float | None,
    folds: int,
    seed: int = 0,
    grid: Grid = Grid(),
) -> list[dict[str, Any]]:
    """k-fold validation of the search: each fold's demos scored with the fit of the other folds, beside the
    design's and the task table's geometry on the same demos (the table's is not held out: it was fitted on
    every demo)."""
    out = []
    for k, train, test in kfold_splits(len(tracks.tips), folds, seed):
        f = fit_object(tracks.subset(train), design, body_tol, grid)
        held = tracks.subset(test)
        out.append(
            dict(
                fold=k,
                demos=len(test),
                fit=dict(shift=f["shift"], yaw_deg=f["yaw_deg"], scale=f["scale"]),
                train_agreement=f["agreement_after"],
                held_out_design=round(agreement(held, design, body_tol), 4),
                held_out_table=round(agreement(held, table, body_tol), 4),
                held_out_fit=round(agreement(held, f["parts"], body_tol), 4),
            )
        )
    return out


def fit_geometry(
    path: str,
    search: bool = True,
    body_tol: float | None = BODY_TOL,
    folds: int = 0,
    seed: int = 0,
    grid: Grid = Grid(),
) -> dict[str, Any]:
    """The fitted object parts and the target shift for one dataset, with the evidence numbers.

    The search starts from the task's parts as designed (`TaskSpec.design_parts`), so its shift, yaw and
    scale are in the form of the `Fit` that tasks.py holds; `agreement_before` scores the design. folds=K adds K-fold
    held-out validation (`held_out`; K more searches). search=False only scores the task table's current
    geometry (a quick re-check of a fit).
    """
    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, ds.manifest.hand)
    tracks = tip_tracks(path)
    design = scene.task.design_parts or scene.task.object_parts
    validation = None
    if search and folds:
        per_fold = held_out(tracks, design, scene.task.object_parts, body_tol, folds, seed, grid)
        validation = dict(
            folds=folds,
            seed=seed,
            **{
                k: round(float(np.mean([f[k] for f in per_fold])), 4)
                for k in ("held_out_design", "held_out_table", "held_out_fit")
            },
            per_fold=per_fold,
        )
    if search:
        obj = fit_object(tracks, design, body_tol, grid)
    else:
        a, t = (round(agreement(tracks, scene.task.object_parts, b), 4) for b in (body_tol, None))
        obj = dict(
            agreement_before=a,
            agreement_after=a,
            tip_agreement_before=t,
            tip_agreement_after=t,
            shift=[0.0, 0.0, 0.0],
            yaw_deg=0.0,
            scale=1.0,
            parts=scene.task.object_parts,
        )
    rep = fit_report(path)
    rel = rep["object_at_release_target_frame"]
    target_shift = None
    if rel is not None:
        goal = np.asarray(rep["our_goal_in_unity_target_frame"])
        target_shift = [round(float(v), 4) for v in (np.asarray(rel["median"][:2]) - goal[:2])]
    return dict(
        dataset=str(path),
        task=ds.manifest.task,
        hand=scene.hand.name,
        hand_digest=hand_digest(scene.hand),  # the hand the tips were placed by: a refit is relative to it
        searched=search,  # False: the table's geometry scored, no fit (`task_from_fit` refuses it)
        demos=len(tracks.tips),
        body_tol=body_tol,
        **{k: v for k, v in obj.items() if k != "parts"},
        parts=[p.__dict__ for p in obj["parts"]],
        lowest_point_object_frame=round(lowest_z(obj["parts"]), 4),
        target_xy_shift=target_shift,
        validation=validation,
    )


def task_from_fit(path: str, task: str) -> str:
    """Register the task `task` with its object as the `record fit-geometry --json` result in `path` fitted it
    (shift, yaw, scale from the design; the table's target and rest height, `tasks.refitted`) and return its name
    (`<task>@fit-<digest>`): what `record replay --object-fit` replays with, a refit checked by physics before it
    goes into the task table. A file that is not such a result, a score without a search, or a fit of another
    task is a DatasetError naming the file."""
    import hashlib
    import json

    from mjx_scenes.tasks import get_task, refitted, register_task

    try:
        r = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: not a readable fit-geometry result ({e})") from None
    if not isinstance(r, dict) or not {"task", "shift", "yaw_deg", "scale"} <= set(r):
        raise DatasetError(f"{path}: not a fit-geometry result (no task, shift, yaw_deg, scale; write one with --json)")
    if r.get("searched") is False:
        raise DatasetError(f"{path}: a score of the table's geometry (--no-search), not a fit")
    if r["task"] != task:
        raise DatasetError(f"{path}: a fit of the {r['task']} object, and this dataset's task is {task}")
    try:
        shift = tuple(float(v) for v in r["shift"])
        yaw, scale = float(r["yaw_deg"]), float(r["scale"])
        ok = len(shift) == 3 and all(np.isfinite((*shift, yaw, scale))) and scale > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise DatasetError(f"{path}: bad fit values (shift: 3 numbers, yaw_deg, scale > 0)")
    fit = Fit(shift, yaw, scale)
    digest = hashlib.sha1(repr(fit).encode()).hexdigest()[:8]
    return register_task(refitted(get_task(task), fit, name=f"{task}@fit-{digest}"))


def format_fit_geometry(r: dict[str, Any]) -> str:
    body = "tips only" if r["body_tol"] is None else f"hand body inside by at most {r['body_tol'] * 100:g} cm before it"
    text = (
        f"{r['task']}: {r['demos']} grasped demos; consistent grasps (±{AGREEMENT_ROWS} rows, {body}) "
        f"{r['agreement_before']:.0%} -> {r['agreement_after']:.0%} (tips alone {r['tip_agreement_before']:.0%} -> "
        f"{r['tip_agreement_after']:.0%}) with shift {r['shift']} m, yaw {r['yaw_deg']}°, "
        f"scale {r['scale']}; lowest point {r['lowest_point_object_frame']} m; target xy shift {r['target_xy_shift']}"
    )
    v = r.get("validation")
    if v:
        text += (
            f"\n  held out ({v['folds']}-fold, each fold scored with the fit of the others): "
            f"{v['held_out_fit']:.0%} consistent (on the same demos: the design {v['held_out_design']:.0%}; the task "
            f"table, fitted on every demo, {v['held_out_table']:.0%})"
        )
    return text
