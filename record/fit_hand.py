"""Fit where a hand model's fingers sit on the wrist to a dataset's grasps, with k-fold validation.

Why: a recorded demo gives the wrist pose and the channels; our hand model turns them into fingertip
positions. If the model's palm sits elsewhere on the wrist than the recording rig's did (the thesis'
iCub prefab has its palm 0.13 m from the wrist, §2.7), the tips pass beside the object and the
replays never grasp, whatever the object's geometry. The fit searches one rigid offset of the whole
hand in the wrist's frame (the palm and every finger base together) that makes our thumb and another
tip meet the task's object at the recorded grasp row (±2 rows, and not before): the kinematic grasp
agreement of `fit_geometry`, but moving the hand instead of the object.

`lengths=True` (`--lengths`) then searches each finger's phalanx lengths too, a scale per finger within
LENGTH_BOUNDS (anatomical: a hand 15 % shorter or longer than the rig's), by coordinate descent after the
offset; ties go to the design (1.0). For fixed joint angles a scaled finger's tip moves about its base by
exactly that factor (`mjx_scenes.hands.with_lengths`), so a scale costs no forward kinematics either.

`turn=True` (`--turn`) searches a rigid turn of the hand about the wrist's origin (roll, pitch, yaw about the wrist
frame's x, y, z within TURN_BOUND degrees) after the offset, then refines the offset with it: the rig's hand may
sit turned on the tracker as it may sit shifted. `mapping=True` (`--mapping`) then searches the channel mapping,
a gain and an offset per finger (every glove-driven joint of the finger reads the closure b + k c, k within
GAIN_BOUNDS, b within CLOSURE_OFFSET_BOUNDS of its range; `mjx_scenes.hands.with_closure_map`), by coordinate
descent, re-running the fingers' kinematics per candidate. Every search breaks ties towards the design (no turn,
k = 1, b = 0, scale 1), and the bounds are the regularisation: the hand stays within what a glove calibration and
a rig could plausibly be off by.

Kinematics only: each reach row's tips are computed once in the wrist's frame, so an offset costs a
rotation per row. Held-out validation: the demos are split into k folds; each fold's agreement is
measured with the offset (and lengths) fitted on the other folds, before the final fit on all demos.
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from mjx_scenes.frames import quat_conj, quat_mul, quat_rotate
from mjx_scenes.hands import channel_map, hand_digest, turn_quat, with_closure_map
from mjx_scenes.part_distance import object_distance
from mjx_scenes.scene import make_scene
from mjx_scenes.tasks import Part

from .dataset import Dataset, DatasetError
from .fit_geometry import (
    AGREEMENT_ROWS,
    BODY_TOL,
    deeper_than,
    first_touch_rows,
    grasp_agrees,
    kfold_splits,
)
from .hand_tips import body_fingers, body_radii, finger_bases, scaled_about, wrist_frame_points

COARSE = np.arange(-0.08, 0.0801, 0.02)  # m, per axis of the wrist frame
FINE = np.arange(-0.015, 0.01501, 0.005)
FINER = np.arange(-0.004, 0.00401, 0.002)
LENGTH_BOUNDS = (0.85, 1.15)
LENGTH_SCALES = np.round(np.arange(LENGTH_BOUNDS[0], LENGTH_BOUNDS[1] + 1e-9, 0.05), 2)
TURN_BOUND = 15.0  # deg per axis
TURN_COARSE = np.arange(-TURN_BOUND, TURN_BOUND + 1e-9, 5.0)
TURN_FINE = np.arange(-4.0, 4.0 + 1e-9, 2.0)
GAIN_BOUNDS = (0.8, 1.2)
GAINS = np.round(np.arange(GAIN_BOUNDS[0], GAIN_BOUNDS[1] + 1e-9, 0.1), 2)
CLOSURE_OFFSET_BOUNDS = (-0.1, 0.1)  # of each joint's open -> closed range
# What the scoring functions take as the object: one task's parts, or one tuple of parts per set (concat_tracks)
Parts = tuple[Part, ...] | list[tuple[Part, ...]]
CLOSURE_OFFSETS = np.round(np.arange(CLOSURE_OFFSET_BOUNDS[0], CLOSURE_OFFSET_BOUNDS[1] + 1e-9, 0.05), 2)


@dataclass(frozen=True)
class WristTracks:
    """Every grasped demo's reach rows, stacked: the tips in the wrist's frame and the wrist's pose in the
    object's frame at spawn; `seg` holds each demo's first row (n + 1 offsets)."""

    tips: np.ndarray  # (rows, 5, 3); inf for a finger the hand lacks
    wrist_pos: np.ndarray  # (rows, 3)
    wrist_quat: np.ndarray  # (rows, 4)
    seg: np.ndarray  # (n + 1,)
    grasp_rows: np.ndarray  # (n,) the recorded grasp row of each demo
    names: list[str]
    tip_radius: float
    bases: np.ndarray  # (5, 3) finger bases, wrist frame: what `scaled` scales the phalanges about
    channels: np.ndarray  # (rows, 13) the recorded channels: what a candidate mapping re-maps (`mapped`)
    # The hand-body sample points (rows, P, 3) in the wrist's frame, their radii (P,) and the finger each one is
    # on (P,; -1 the palm: what a finger's length scale moves): the body test's; None: tips only.
    body: np.ndarray | None = None
    body_radius: np.ndarray | None = None
    body_finger: np.ndarray | None = None
    # Which set each demo is from (n,): a fit over several sets (`concat_tracks`), each set scored against its own
    # task's object (the `parts` the scoring functions take are then one tuple per set). None: one set.
    demo_set: np.ndarray | None = None

    @property
    def row_set(self) -> np.ndarray:
        """(rows,) the set each row's demo is from."""
        sets = np.zeros(len(self.grasp_rows), dtype=int) if self.demo_set is None else self.demo_set
        return np.repeat(sets, np.diff(self.seg))

    def subset(self, idx: np.ndarray) -> WristTracks:
        rows = np.concatenate([np.arange(self.seg[i], self.seg[i + 1]) for i in idx])
        seg = np.r_[0, np.cumsum(np.diff(self.seg)[idx])]
        return WristTracks(
            self.tips[rows],
            self.wrist_pos[rows],
            self.wrist_quat[rows],
            seg,
            self.grasp_rows[idx],
            [self.names[i] for i in idx],
            self.tip_radius,
            self.bases,
            self.channels[rows],
            None if self.body is None else self.body[rows],
            self.body_radius,
            self.body_finger,
            None if self.demo_set is None else self.demo_set[idx],
        )

    def scaled(self, scales: np.ndarray | None) -> np.ndarray:
        """The tips with each finger's phalanges scaled about its base (None: as designed)."""
        if scales is None:
            return self.tips
        return scaled_about(self.tips, self.bases[None], scales)

    def scaled_body(self, rows: np.ndarray, scales: np.ndarray | None) -> np.ndarray:
        """The body points of those rows with each finger's phalanges scaled about its base (the palm's stay)."""
        pts = self.body[rows]
        if scales is None:
            return pts
        f = self.body_finger
        s = np.where(f >= 0, np.asarray(scales, dtype=float)[np.maximum(f, 0)], 1.0)
        return scaled_about(pts, np.where((f >= 0)[:, None], self.bases[np.maximum(f, 0)], np.inf)[None], s)


def wrist_tracks(path: str, hand: str | None = None, body: bool = False) -> WristTracks:
    """Every grasped demo of the dataset as WristTracks; with `body`, the hand-body points too (the body test)."""
    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, hand or ds.manifest.hand)
    wp, wq, rows, names, chans = [], [], [], [], []
    for name in ds.names():
        demo = ds.load(name)
        g = demo.grasp_row - 1
        if g < 0:
            continue
        oi = quat_conj(demo.object_quat[0])
        wp.append(quat_rotate(oi, demo.hand_pos[: g + 1] - demo.object_pos[0]))
        wq.append(quat_mul(np.broadcast_to(oi, (g + 1, 4)), demo.hand_quat[: g + 1]))
        rows.append(g)
        names.append(name)
        chans.append(demo.channels[: g + 1])
    if not names:
        raise DatasetError(f"{path}: no grasped demo to fit the hand to")
    seg = np.r_[0, np.cumsum([len(c) for c in chans])]
    channels = np.concatenate(chans)
    tips, pts = wrist_frame_points(scene, channels, scene.cmap.open_rad, scene.cmap.closed_rad, body=body)
    return WristTracks(
        tips,
        np.concatenate(wp),
        np.concatenate(wq),
        seg,
        np.array(rows, dtype=int),
        names,
        scene.hand.tip_radius,
        finger_bases(scene),
        channels,
        pts,
        body_radii(scene) if body else None,
        body_fingers(scene) if body else None,
    )


def concat_tracks(tracks: list[WristTracks]) -> WristTracks:
    """Several sets' tracks of one hand as one, each demo labelled with its set (`demo_set`): one fit of the hand
    to every task's grasps, each scored against its own object."""
    if len(tracks) == 1:
        return tracks[0]
    t0 = tracks[0]
    counts = [len(t.grasp_rows) for t in tracks]
    seg = np.r_[0, np.cumsum(np.concatenate([np.diff(t.seg) for t in tracks]))]
    cat = lambda f: None if getattr(t0, f) is None else np.concatenate([getattr(t, f) for t in tracks])  # noqa: E731
    return replace(
        t0,
        tips=cat("tips"),
        wrist_pos=cat("wrist_pos"),
        wrist_quat=cat("wrist_quat"),
        seg=seg,
        grasp_rows=cat("grasp_rows"),
        names=[n for t in tracks for n in t.names],
        channels=cat("channels"),
        body=cat("body"),
        demo_set=np.repeat(np.arange(len(tracks)), counts),
    )


def _parts_by_set(parts: Parts) -> list[tuple[Part, ...]]:
    """A set's object parts, or one tuple of parts per set: always a list of them."""
    return [tuple(parts)] if len(parts) and isinstance(parts[0], Part) else [tuple(p) for p in parts]


def _distance(tr: WristTracks, pts: np.ndarray, rows: Any, parts: Parts) -> np.ndarray:
    """(len(rows), P) each point's signed distance to the object of its demo's set, in that object's frame."""
    sets = _parts_by_set(parts)
    if len(sets) == 1:
        return object_distance(pts, sets[0])
    rs = tr.row_set[rows]
    out = np.empty(pts.shape[:-1])
    for k, ps in enumerate(sets):
        m = rs == k
        if m.any():
            out[m] = object_distance(pts[m], ps)
    return out


@dataclass(frozen=True)
class Mapping:
    """A candidate channel mapping: a gain and an offset per finger (FINGERS order), as
    `mjx_scenes.hands.with_closure_map` applies them."""

    gains: tuple[float, ...] = (1.0,) * 5
    offsets: tuple[float, ...] = (0.0,) * 5

    def arrays(self, scene: Any) -> tuple[np.ndarray, np.ndarray]:
        """The per-joint open and closed angles (radians) of the scene's hand under this mapping: the channel map
        of the hand `with_closure_map` builds, so the search scores exactly the hand a fit writes."""
        cmap = channel_map(with_closure_map(scene.hand, self.gains, self.offsets))
        return cmap.open_rad, cmap.closed_rad

    def is_design(self) -> bool:
        return all(v == 1.0 for v in self.gains) and all(v == 0.0 for v in self.offsets)


def mapped(tr: WristTracks, scene: Any, mapping: Mapping) -> WristTracks:
    """The tracks with their tips re-computed under `mapping` (the design's: unchanged)."""
    if mapping.is_design():
        return tr
    tips, body = wrist_frame_points(scene, tr.channels, *mapping.arrays(scene), body=tr.body is not None)
    return replace(tr, tips=tips, body=body)


def _placed(tr: WristTracks, local: np.ndarray, rows: Any, offset: np.ndarray, turn: np.ndarray | None) -> np.ndarray:
    """Wrist-frame points (len(rows), P, 3) of those rows in the object's frame, the hand turned by `turn` (a
    quaternion, None: not) about the wrist's origin and moved by `offset` (m) in the wrist's frame; a missing
    (inf) point stays inf."""
    finite = np.isfinite(local[..., :1])
    loc = np.where(finite, local, 0.0)
    if turn is not None:
        loc = quat_rotate(np.asarray(turn, dtype=float), loc)
    pts = tr.wrist_pos[rows][:, None, :] + quat_rotate(tr.wrist_quat[rows][:, None, :], loc + offset)
    return np.where(finite, pts, np.inf)


def predicted_rows(
    tr: WristTracks,
    parts: Parts,
    offset: np.ndarray,
    lengths: np.ndarray | None = None,
    turn: np.ndarray | None = None,
) -> np.ndarray:
    """Per demo, the first reach row of the grasp rule (fit_geometry.first_grasp_rows) with the hand's fingers
    scaled by `lengths` (None: as designed), turned by `turn` (a quaternion, None: not) about the wrist's origin
    and moved by `offset` (m), all in the wrist's frame."""
    pts = _placed(tr, tr.scaled(lengths), slice(None), offset, turn)
    return first_touch_rows(_distance(tr, pts, slice(None), parts), tr.seg, tr.tip_radius)


def body_inside(
    tr: WristTracks,
    parts: Parts,
    before: np.ndarray,
    tol: float,
    offset: np.ndarray,
    lengths: np.ndarray | None = None,
    turn: np.ndarray | None = None,
) -> np.ndarray:
    """Per demo, whether the hand's body (so placed) is inside the object deeper than `tol` at a row before
    `before` (its predicted grasp row; <= 0: never inside): fit_geometry's body test, the hand moved instead of
    the object. A hand whose palm or phalanges pass through the object before the fingertips grasp it is not
    a fit of a physical hand: in the replays that body pushes the object away (the tips-only fits of the mug
    and the cube collapsed so)."""
    idx = np.flatnonzero(before > 0)
    out = np.zeros(len(before), dtype=bool)
    if len(idx) == 0:
        return out
    rows = np.concatenate([np.arange(tr.seg[i], tr.seg[i] + before[i]) for i in idx])
    pts = _placed(tr, tr.scaled_body(rows, lengths), rows, offset, turn)
    out[idx] = deeper_than(tr.body_radius - _distance(tr, pts, rows, parts), tol, before[idx])
    return out


def consistent(
    tr: WristTracks,
    parts: Parts,
    offset: np.ndarray,
    lengths: np.ndarray | None = None,
    turn: np.ndarray | None = None,
    body_tol: float | None = None,
) -> np.ndarray:
    """Per demo: the predicted grasp within ±AGREEMENT_ROWS of the recorded one and, unless body_tol is None
    (or the tracks carry no body), the hand's body not inside the object deeper than body_tol before it."""
    pred = predicted_rows(tr, parts, offset, lengths, turn)
    ok = grasp_agrees(pred, tr.grasp_rows)
    if body_tol is None or tr.body is None or not ok.any():
        return ok
    return ok & ~body_inside(tr, parts, np.where(ok, pred, 0), body_tol, offset, lengths, turn)


def agreement(
    tr: WristTracks,
    parts: Parts,
    offset: np.ndarray,
    lengths: np.ndarray | None = None,
    turn: np.ndarray | None = None,
    body_tol: float | None = None,
) -> float:
    """The share of consistent demos (`consistent`)."""
    return float(np.mean(consistent(tr, parts, offset, lengths, turn, body_tol))) if len(tr.grasp_rows) else 0.0


def _best_first(
    cands: list[Any],
    sizes: list[float],
    exact: Callable[[Any], float],
    bound: Callable[[Any], float] | None = None,
    best: tuple[float, float, Any] = (-1.0, np.inf, None),
) -> tuple[float, float, Any]:
    """The candidate of highest exact score, among equal scores the smallest size (the design unless the data say
    otherwise), against `best` (score, size, candidate) so far. With `bound`, a cheap upper bound of the exact
    score (the tips' agreement bounds the body-tested one), the candidates are scored in descending order of it
    and the search stops where the bound falls below the best: the same choice, scoring only the few that could
    win (the body test costs five times the tips')."""
    ub = None if bound is None else [bound(c) for c in cands]
    order = range(len(cands)) if ub is None else sorted(range(len(cands)), key=lambda i: (-ub[i], sizes[i]))
    a0, s0, c0 = best
    for i in order:
        if ub is not None and ub[i] < a0 - 1e-9:
            break
        a = exact(cands[i])
        if a > a0 + 1e-9 or (abs(a - a0) <= 1e-9 and sizes[i] < s0):
            a0, s0, c0 = a, sizes[i], cands[i]
    return a0, s0, c0


def _bodied(tr: WristTracks, body_tol: float | None) -> bool:
    return body_tol is not None and tr.body is not None


def fit_lengths(
    tr: WristTracks,
    parts: Parts,
    offset: np.ndarray,
    sweeps: int = 2,
    turn: np.ndarray | None = None,
    body_tol: float | None = None,
) -> tuple[np.ndarray, float]:
    """Per-finger length scales in LENGTH_SCALES by coordinate descent (the offset and turn fixed); among equal
    agreements the scale nearer 1 (the rig's lengths unless the data say otherwise). A finger the hand
    lacks stays at 1."""
    s = np.ones(len(tr.bases))
    best = agreement(tr, parts, offset, s, turn, body_tol)
    bound = (lambda c: agreement(tr, parts, offset, c, turn)) if _bodied(tr, body_tol) else None
    for _ in range(sweeps):
        for f in np.flatnonzero(np.isfinite(tr.bases[:, 0])):
            cands = [np.where(np.arange(len(s)) == f, v, s) for v in LENGTH_SCALES if v != s[f]]
            best, _, c = _best_first(
                cands,
                [abs(c[f] - 1.0) for c in cands],
                lambda c: agreement(tr, parts, offset, c, turn, body_tol),
                bound,
                (best, abs(s[f] - 1.0), s),
            )
            s = c
    return s, best


def _best_on_grid(
    cands: Any, score: Callable[[np.ndarray], float], bound: Callable[[np.ndarray], float] | None = None
) -> tuple[float, np.ndarray]:
    """The candidate (a 3-vector) of highest score; among equal scores the smallest (sum of magnitudes): the
    design unless the data say otherwise (`_best_first`, with its bound). What the offset and the turn searches
    share."""
    cs = [np.asarray(c, dtype=float) for c in cands]
    a, _, c = _best_first(cs, [float(np.abs(c).sum()) for c in cs], score, bound)
    return a, c


def fit_offset(
    tr: WristTracks,
    parts: Parts,
    turn: np.ndarray | None = None,
    around: np.ndarray | None = None,
    body_tol: float | None = None,
) -> tuple[np.ndarray, float]:
    """Coarse-to-fine grid over the offset (or, with `around`, the fine grids about that offset); among equal
    agreements the smaller offset (the model as designed unless the data say otherwise)."""

    def score(c: np.ndarray) -> float:
        return agreement(tr, parts, c, None, turn, body_tol)

    bound = (lambda c: agreement(tr, parts, c, None, turn)) if _bodied(tr, body_tol) else None
    if around is None:
        a, c = _best_on_grid(itertools.product(COARSE, COARSE, COARSE), score, bound)
    else:
        c = np.asarray(around, dtype=float)
    for grid in (FINE, FINER):
        a, c = _best_on_grid((c + np.array(f) for f in itertools.product(grid, grid, grid)), score, bound)
    return c, a


def fit_turn(
    tr: WristTracks, parts: Parts, offset: np.ndarray, body_tol: float | None = None
) -> tuple[np.ndarray, np.ndarray, float]:
    """The hand's turn about the wrist (roll, pitch, yaw in deg, each within TURN_BOUND), coarse then fine with
    the offset fixed, then the offset refined about its value with that turn. Among equal agreements the smaller
    turn. Returns (turn_deg, offset, agreement)."""

    def score(c: np.ndarray) -> float:
        return agreement(tr, parts, offset, None, turn_quat(c), body_tol)

    bound = (lambda c: agreement(tr, parts, offset, None, turn_quat(c))) if _bodied(tr, body_tol) else None
    _, t = _best_on_grid(itertools.product(TURN_COARSE, TURN_COARSE, TURN_COARSE), score, bound)
    fine = (
        np.clip(t + np.array(f), -TURN_BOUND, TURN_BOUND) for f in itertools.product(TURN_FINE, TURN_FINE, TURN_FINE)
    )
    _, t = _best_on_grid(fine, score, bound)
    off, a = fit_offset(tr, parts, turn_quat(t), around=offset, body_tol=body_tol)
    return t, off, a


def fit_mapping(
    tr: WristTracks,
    scene: Any,
    parts: Parts,
    offset: np.ndarray,
    turn: np.ndarray | None = None,
    sweeps: int = 2,
    body_tol: float | None = None,
) -> tuple[Mapping, float]:
    """Per finger, the channel mapping's gain (GAINS) and offset (CLOSURE_OFFSETS) by coordinate descent, the
    hand's pose on the wrist fixed; each candidate re-runs the kinematics of every row. Among equal agreements
    the candidate nearer the design (k = 1, b = 0). A finger the hand lacks keeps the design's."""
    cur = Mapping()
    best = agreement(tr, parts, offset, None, turn, body_tol)
    tips_only = replace(tr, body=None)
    present = [f for f in range(len(tr.bases)) if np.isfinite(tr.bases[f, 0])]

    def exact(m: Mapping) -> float:
        return agreement(mapped(tr, scene, m), parts, offset, None, turn, body_tol)

    # the tips' kinematics bound the body-tested score: the body's kinematics only for the candidates that could win
    bound = (
        (lambda m: agreement(mapped(tips_only, scene, m), parts, offset, None, turn)) if _bodied(tr, body_tol) else None
    )
    for _ in range(sweeps):
        moved = False
        for f in present:
            cands = []
            for k, b in itertools.product(GAINS, CLOSURE_OFFSETS):
                g, o = list(cur.gains), list(cur.offsets)
                if (g[f], o[f]) == (k, b):
                    continue
                g[f], o[f] = float(k), float(b)
                cands.append(Mapping(tuple(g), tuple(o)))
            size = [abs(m.gains[f] - 1.0) + abs(m.offsets[f]) for m in cands]
            here = abs(cur.gains[f] - 1.0) + abs(cur.offsets[f])
            best, _, m = _best_first(cands, size, exact, bound, (best, here, cur))
            moved |= m is not cur
            cur = m
        if not moved:
            break
    return cur, best


STAGES = ("offset", "turn", "mapping", "lengths")


@dataclass(frozen=True)
class HandFit:
    """One fit of the hand to a set of tracks, stage by stage (STAGES): what `fit_tracks` returns."""

    offset: np.ndarray
    turn_deg: np.ndarray
    mapping: Mapping
    lengths: np.ndarray | None
    train_agreement: float
    body_tol: float | None = None

    def consistent(self, tr: WristTracks, scene: Any, parts: Parts, upto: str = "lengths") -> np.ndarray:
        """Per demo of `tr`, whether its grasp is consistent with the stages up to `upto` applied (the offset
        alone, + the turn, ...), scored as the fit was (with its body test)."""
        n = STAGES.index(upto)
        turn = turn_quat(self.turn_deg) if n >= 1 and np.any(self.turn_deg) else None
        t = mapped(tr, scene, self.mapping) if n >= 2 else tr
        return consistent(t, parts, self.offset, self.lengths if n >= 3 else None, turn, self.body_tol)

    def agreement(self, tr: WristTracks, scene: Any, parts: Parts, upto: str = "lengths") -> float:
        """The share of `consistent` demos."""
        return float(np.mean(self.consistent(tr, scene, parts, upto))) if len(tr.grasp_rows) else 0.0


def fit_tracks(
    tr: WristTracks,
    scene: Any,
    parts: Parts,
    turn: bool,
    mapping: bool,
    lengths: bool,
    say: Callable[[str], None] = lambda _: None,
    body_tol: float | None = None,
) -> HandFit:
    """The stages asked for, in STAGES order, each with the ones before it fixed (the turn refines the offset),
    every one scored with the body test at `body_tol` (None: the tips alone); `say` hears each stage's result
    (the CLI's progress)."""
    off, a = fit_offset(tr, parts, body_tol=body_tol)
    say(f"offset {np.round(off, 3).tolist()} m: {a:.0%}")
    t = np.zeros(3)
    if turn:
        t, off, a = fit_turn(tr, parts, off, body_tol)
        say(f"turn {t.tolist()} deg: {a:.0%}")
    tq = turn_quat(t) if np.any(t) else None
    m = Mapping()
    if mapping:
        m, a = fit_mapping(tr, scene, parts, off, tq, body_tol=body_tol)
        say(f"mapping gains {list(m.gains)} offsets {list(m.offsets)}: {a:.0%}")
    sc = None
    if lengths:
        sc, a = fit_lengths(mapped(tr, scene, m), parts, off, turn=tq, body_tol=body_tol)
        say(f"lengths {sc.tolist()}: {a:.0%}")
    return HandFit(off, t, m, sc, a, body_tol)


# What the fit jobs of one fit_hand call share (tracks, scene, parts, stages, body_tol, progress): set before the
# worker processes fork, so that they inherit it instead of unpickling 25k rows of tracks per job.
_JOB_STATE: tuple[Any, ...] | None = None


def _say_for(label: str, progress: bool) -> Callable[[str], None]:
    if not progress:
        return lambda _: None
    return lambda msg: print(f"fit-hand {label}: {msg}", file=sys.stderr, flush=True)


def _fit_job(job: tuple[np.ndarray | None, str]) -> HandFit:
    """One of fit_hand's fits: on the demos `train` (None: all of them), its progress labelled `label`."""
    assert _JOB_STATE is not None
    tr, scene, parts, turn, mapping, lengths, body_tol, progress = _JOB_STATE
    train, label = job
    sub = tr if train is None else tr.subset(train)
    return fit_tracks(sub, scene, parts, turn, mapping, lengths, _say_for(label, progress), body_tol)


def _run_fits(jobs: list[tuple[np.ndarray | None, str]], state: tuple[Any, ...], workers: int) -> list[HandFit]:
    """The fits of `jobs`, in order: in this process, or in `workers` forked ones (POSIX; each fit is a pure
    function of its rows, so the results are the same either way)."""
    global _JOB_STATE
    _JOB_STATE = state
    try:
        if workers <= 1 or len(jobs) <= 1:
            return [_fit_job(j) for j in jobs]
        import multiprocessing as mp

        with mp.get_context("fork").Pool(min(workers, len(jobs))) as pool:
            return pool.map(_fit_job, jobs, chunksize=1)
    finally:
        _JOB_STATE = None


def fit_hand(
    path: str | list[str],
    folds: int = 5,
    seed: int = 0,
    hand: str | None = None,
    lengths: bool = False,
    turn: bool = False,
    mapping: bool = False,
    progress: bool = False,
    body_tol: float | None = BODY_TOL,
    workers: int = 1,
) -> dict[str, Any]:
    """The wrist offset of the dataset's hand (or `hand`), and with `turn`, `mapping` and `lengths` the hand's
    turn on the wrist, each finger's channel gain and offset and each finger's length scale; k-fold held-out
    agreement after each stage, and the final fit on all demos. A grasp counts only where the hand's body is
    not inside the object deeper than `body_tol` before it (fit_geometry's test; None: the tips alone).
    `progress` reports each fold's stages on stderr (a fit with the mapping takes minutes). `workers` > 1 runs the
    k fold fits and the final one in that many processes: the same result (each fit is deterministic), sooner.

    Several datasets (`path` a list) are fitted as one: one hand to every set's grasps, each against its own
    task's object; the folds split the pooled demos, and the held-out agreement is reported per set too
    (`held_out_by_set`). They must be of one hand."""
    paths = [path] if isinstance(path, str) else list(path)
    scenes = []
    for p in paths:
        m = Dataset(p).manifest
        scenes.append(make_scene(m.task, hand or m.hand))
        if scenes[-1].hand.name != scenes[0].hand.name:
            raise DatasetError(
                f"{p}: recorded with the {scenes[-1].hand.name} hand and {paths[0]} with the {scenes[0].hand.name}"
                " hand: one fit is of one hand (give --hand to fit one to both)"
            )
    scene = scenes[0]  # the hand's kinematics, the same in every task's scene
    multi = len(paths) > 1
    parts: Parts = [s.task.object_parts for s in scenes] if multi else scene.task.object_parts
    tr = concat_tracks([wrist_tracks(p, hand, body=body_tol is not None) for p in paths])
    n = len(tr.grasp_rows)
    sets = np.zeros(n, dtype=int) if tr.demo_set is None else tr.demo_set
    held_ok = {k: np.zeros(n, dtype=bool) for k in ("before", "after")}  # each demo, in the fold that held it out
    stages = [s for s, on in zip(STAGES, (True, turn, mapping, lengths)) if on]
    per_fold = []

    splits = list(kfold_splits(n, folds, seed, where=f"{' + '.join(paths)}: "))
    jobs = [(train, f"fold {k + 1}/{folds}") for k, train, _ in splits] + [(None, "all demos")]
    fits = _run_fits(jobs, (tr, scene, parts, turn, mapping, lengths, body_tol, progress), workers)
    for (k, _, test), fit in zip(splits, fits):
        held = tr.subset(test)
        by_stage = {s: round(fit.agreement(held, scene, parts, s), 4) for s in stages}
        held_ok["before"][test] = consistent(held, parts, np.zeros(3), body_tol=body_tol)
        held_ok["after"][test] = fit.consistent(held, scene, parts, stages[-1])
        per_fold.append(
            dict(
                fold=k,
                demos=len(test),
                offset=[round(float(v), 4) for v in fit.offset],
                train_agreement=round(fit.train_agreement, 4),
                held_out_before=round(agreement(held, parts, np.zeros(3), body_tol=body_tol), 4),
                held_out_after=by_stage[stages[-1]],
                held_out_by_stage=by_stage,
            )
        )
        if turn:
            per_fold[-1]["turn_deg"] = [round(float(v), 1) for v in fit.turn_deg]
        if mapping:
            per_fold[-1].update(gains=list(fit.mapping.gains), closure_offsets=list(fit.mapping.offsets))
        if lengths:
            per_fold[-1].update(
                lengths=[round(float(v), 2) for v in fit.lengths], held_out_offset_only=by_stage["offset"]
            )
    fit = fits[-1]
    offs = np.array([f["offset"] for f in per_fold])
    extra: dict[str, Any] = {}
    if multi:
        final = fit.consistent(tr, scene, parts)
        design = consistent(tr, parts, np.zeros(3), body_tol=body_tol)
        extra.update(
            datasets=paths,
            tasks=[s.task.name for s in scenes],
            held_out_by_set={
                p: dict(
                    task=scenes[i].task.name,
                    grasped_demos=int((sets == i).sum()),
                    held_out_before=round(float(held_ok["before"][sets == i].mean()), 4),
                    held_out_after=round(float(held_ok["after"][sets == i].mean()), 4),
                    agreement_before=round(float(design[sets == i].mean()), 4),
                    agreement_after=round(float(final[sets == i].mean()), 4),
                )
                for i, p in enumerate(paths)
            },
        )
    extra.update(
        stages=stages,
        held_out_agreement_by_stage={
            s: round(float(np.mean([f["held_out_by_stage"][s] for f in per_fold])), 4) for s in stages
        },
    )
    if turn:
        extra.update(
            turn_deg=[round(float(v), 1) for v in fit.turn_deg],
            turn_bound_deg=TURN_BOUND,
            turn_spread_across_folds=[round(float(v), 2) for v in np.array([f["turn_deg"] for f in per_fold]).std(0)],
        )
    if mapping:
        extra.update(
            gains=list(fit.mapping.gains),
            closure_offsets=list(fit.mapping.offsets),
            gain_bounds=list(GAIN_BOUNDS),
            closure_offset_bounds=list(CLOSURE_OFFSET_BOUNDS),
            gain_spread_across_folds=[round(float(v), 3) for v in np.array([f["gains"] for f in per_fold]).std(0)],
            closure_offset_spread_across_folds=[
                round(float(v), 3) for v in np.array([f["closure_offsets"] for f in per_fold]).std(0)
            ],
        )
    if lengths:
        lens = np.array([f["lengths"] for f in per_fold])
        extra.update(
            lengths=[round(float(v), 2) for v in fit.lengths],
            length_bounds=list(LENGTH_BOUNDS),
            length_spread_across_folds=[round(float(v), 3) for v in lens.std(0)],
            held_out_agreement_offset_only=extra["held_out_agreement_by_stage"]["offset"],
            agreement_with_lengths=round(fit.train_agreement, 4),
        )
    return dict(
        dataset=" + ".join(str(p) for p in paths),
        task=" + ".join(s.task.name for s in scenes),
        hand=scene.hand.name,
        fitted_from=hand_digest(scene.hand),
        grasped_demos=n,
        folds=folds,
        seed=seed,
        held_out_agreement_before=round(float(np.mean([f["held_out_before"] for f in per_fold])), 4),
        held_out_agreement_after=round(float(np.mean([f["held_out_after"] for f in per_fold])), 4),
        offset_spread_across_folds=[round(float(v), 4) for v in offs.std(0)],
        per_fold=per_fold,
        offset=[round(float(v), 4) for v in fit.offset],
        agreement_before=round(agreement(tr, parts, np.zeros(3), body_tol=body_tol), 4),
        agreement_after=round(fit.train_agreement, 4),
        agreement_rows=AGREEMENT_ROWS,
        body_tol=body_tol,
        **extra,
    )


FIT_KEYS = ("offset", "turn_deg", "gains", "closure_offsets", "lengths")


def hand_from_fit(path: str, hand: str) -> str:
    """Register the hand `hand` as the `record fit-hand --json` result in `path` fitted it (offset, and turn,
    mapping and lengths where the fit has them) and return its name (`<hand>@fit-<digest>`): what
    `record replay --hand-fit` replays with. A file that is not such a result, or a fit of another hand, is
    a DatasetError naming the file."""
    import hashlib
    import json

    from mjx_scenes.hands import fitted, get_hand, hand_digest, register_hand

    try:
        r = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: not a readable fit-hand result ({e})") from None
    if not isinstance(r, dict) or "offset" not in r or "hand" not in r:
        raise DatasetError(f"{path}: not a fit-hand result (no 'hand' and 'offset'; write one with fit-hand --json)")
    if r["hand"] != hand:
        raise DatasetError(f"{path}: a fit of the {r['hand']} hand, and this dataset's hand is {hand}")
    base = get_hand(hand)
    if r.get("fitted_from") not in (None, hand_digest(base)):
        raise DatasetError(
            f"{path}: a fit of an earlier {hand} hand (digest {r['fitted_from']}; the table's is now "
            f"{hand_digest(base)}), which would be applied on top of the new one: fit it again with record fit-hand"
        )
    try:
        vals = {k: tuple(float(v) for v in r[k]) for k in FIT_KEYS if r.get(k) is not None}
        sizes = dict(offset=3, turn_deg=3, gains=5, closure_offsets=5, lengths=5)
        bad = [k for k, v in vals.items() if len(v) != sizes[k] or not all(np.isfinite(v))]
    except (TypeError, ValueError):
        bad = ["a value that is not a list of numbers"]
    if bad:
        raise DatasetError(f"{path}: bad fit values: {', '.join(bad)}")
    spec = fitted(base, **vals)
    digest = hashlib.sha1(json.dumps(vals, sort_keys=True).encode()).hexdigest()[:8]
    return register_hand(replace(spec, name=f"{hand}@fit-{digest}"))


def _body_words(tol: float | None) -> str:
    return "tips only" if tol is None else f"hand body inside by at most {tol * 100:g} cm before it"


def format_fit_hand(r: dict[str, Any]) -> str:
    ho = r["held_out_agreement_by_stage"]
    lines = [
        f"{r['dataset']} ({r['task']}, {r['hand']} hand): {r['grasped_demos']} grasped demos",
        f"  held-out kinematic grasp agreement (±{r['agreement_rows']} rows, {_body_words(r.get('body_tol'))}, "
        f"{r['folds']}-fold): "
        f"{r['held_out_agreement_before']:.0%} as designed -> "
        + " -> ".join(f"{ho[s]:.0%} + {s}" for s in r["stages"])
        + " (each fold's fit)",
        f"  on all demos: agreement {r['agreement_before']:.0%} -> {r['agreement_after']:.0%}; "
        f"wrist-frame offset {r['offset']} m (spread across folds {r['offset_spread_across_folds']})",
    ]
    if "turn_deg" in r:
        lines.append(
            f"  turn on the wrist (roll, pitch, yaw; within ±{r['turn_bound_deg']:g} deg): {r['turn_deg']} deg "
            f"(spread across folds {r['turn_spread_across_folds']})"
        )
    if "gains" in r:
        lines.append(
            f"  channel mapping per finger (thumb..little): gains {r['gains']} within {r['gain_bounds']}, "
            f"closure offsets {r['closure_offsets']} within {r['closure_offset_bounds']} "
            f"(spread across folds {r['gain_spread_across_folds']}, {r['closure_offset_spread_across_folds']})"
        )
    for p, v in r.get("held_out_by_set", {}).items():
        lines.append(
            f"  {v['task']} ({p}, {v['grasped_demos']} grasped): held out {v['held_out_before']:.0%} -> "
            f"{v['held_out_after']:.0%}; all demos {v['agreement_before']:.0%} -> {v['agreement_after']:.0%}"
        )
    if "lengths" in r:
        lines.append(
            f"  phalanx length scales (thumb..little, within {r['length_bounds']}): {r['lengths']} "
            f"(spread across folds {r['length_spread_across_folds']})"
        )
    return "\n".join(lines)
