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
from mjx_scenes.hands import channel_map, turn_quat, with_closure_map
from mjx_scenes.scene import make_scene
from mjx_scenes.tasks import Part

from .dataset import Dataset, DatasetError
from .fit_geometry import AGREEMENT_ROWS, agreement_rate, first_grasp_rows, kfold_splits
from .hand_tips import finger_bases, scaled_about, wrist_frame_tips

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
        )

    def scaled(self, scales: np.ndarray | None) -> np.ndarray:
        """The tips with each finger's phalanges scaled about its base (None: as designed)."""
        if scales is None:
            return self.tips
        return scaled_about(self.tips, self.bases[None], scales)


def wrist_tracks(path: str, hand: str | None = None) -> WristTracks:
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
    return WristTracks(
        wrist_frame_tips(scene, channels, scene.cmap.open_rad, scene.cmap.closed_rad),
        np.concatenate(wp),
        np.concatenate(wq),
        seg,
        np.array(rows, dtype=int),
        names,
        scene.hand.tip_radius,
        finger_bases(scene),
        channels,
    )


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
    return replace(tr, tips=wrist_frame_tips(scene, tr.channels, *mapping.arrays(scene)))


def predicted_rows(
    tr: WristTracks,
    parts: tuple[Part, ...],
    offset: np.ndarray,
    lengths: np.ndarray | None = None,
    turn: np.ndarray | None = None,
) -> np.ndarray:
    """Per demo, the first reach row of the grasp rule (fit_geometry.first_grasp_rows) with the hand's fingers
    scaled by `lengths` (None: as designed), turned by `turn` (a quaternion, None: not) about the wrist's origin
    and moved by `offset` (m), all in the wrist's frame."""
    tips = tr.scaled(lengths)
    finite = np.isfinite(tips[..., :1])
    local = np.where(finite, tips, 0.0)
    if turn is not None:
        local = quat_rotate(np.asarray(turn, dtype=float), local)
    pts = tr.wrist_pos[:, None, :] + quat_rotate(tr.wrist_quat[:, None, :], local + offset)
    return first_grasp_rows(np.where(finite, pts, np.inf), tr.seg, parts, tr.tip_radius)


def agreement(
    tr: WristTracks,
    parts: tuple[Part, ...],
    offset: np.ndarray,
    lengths: np.ndarray | None = None,
    turn: np.ndarray | None = None,
) -> float:
    return agreement_rate(predicted_rows(tr, parts, offset, lengths, turn), tr.grasp_rows)


def fit_lengths(
    tr: WristTracks, parts: tuple[Part, ...], offset: np.ndarray, sweeps: int = 2, turn: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """Per-finger length scales in LENGTH_SCALES by coordinate descent (the offset and turn fixed); among equal
    agreements the scale nearer 1 (the rig's lengths unless the data say otherwise). A finger the hand
    lacks stays at 1."""
    s = np.ones(len(tr.bases))
    best = agreement(tr, parts, offset, s, turn)
    for _ in range(sweeps):
        for f in np.flatnonzero(np.isfinite(tr.bases[:, 0])):
            for v in LENGTH_SCALES:
                c = s.copy()
                c[f] = v
                a = agreement(tr, parts, offset, c, turn)
                if a > best + 1e-9 or (abs(a - best) <= 1e-9 and abs(v - 1.0) < abs(s[f] - 1.0)):
                    best, s = a, c
    return s, best


def _best_on_grid(cands: Any, score: Callable[[np.ndarray], float]) -> tuple[float, np.ndarray]:
    """The candidate (a 3-vector) of highest score; among equal scores the smallest (sum of magnitudes): the
    design unless the data say otherwise. What the offset and the turn searches share."""
    best = (-1.0, np.inf, np.zeros(3))
    for c in cands:
        c = np.asarray(c, dtype=float)
        a, size = score(c), float(np.abs(c).sum())
        if a > best[0] + 1e-9 or (abs(a - best[0]) <= 1e-9 and size < best[1]):
            best = (a, size, c)
    return best[0], best[2]


def fit_offset(
    tr: WristTracks, parts: tuple[Part, ...], turn: np.ndarray | None = None, around: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """Coarse-to-fine grid over the offset (or, with `around`, the fine grids about that offset); among equal
    agreements the smaller offset (the model as designed unless the data say otherwise)."""

    def score(c: np.ndarray) -> float:
        return agreement(tr, parts, c, None, turn)

    if around is None:
        a, c = _best_on_grid(itertools.product(COARSE, COARSE, COARSE), score)
    else:
        c = np.asarray(around, dtype=float)
    for grid in (FINE, FINER):
        a, c = _best_on_grid((c + np.array(f) for f in itertools.product(grid, grid, grid)), score)
    return c, a


def fit_turn(tr: WristTracks, parts: tuple[Part, ...], offset: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The hand's turn about the wrist (roll, pitch, yaw in deg, each within TURN_BOUND), coarse then fine with
    the offset fixed, then the offset refined about its value with that turn. Among equal agreements the smaller
    turn. Returns (turn_deg, offset, agreement)."""

    def score(c: np.ndarray) -> float:
        return agreement(tr, parts, offset, None, turn_quat(c))

    _, t = _best_on_grid(itertools.product(TURN_COARSE, TURN_COARSE, TURN_COARSE), score)
    fine = (
        np.clip(t + np.array(f), -TURN_BOUND, TURN_BOUND) for f in itertools.product(TURN_FINE, TURN_FINE, TURN_FINE)
    )
    _, t = _best_on_grid(fine, score)
    off, a = fit_offset(tr, parts, turn_quat(t), around=offset)
    return t, off, a


def fit_mapping(
    tr: WristTracks,
    scene: Any,
    parts: tuple[Part, ...],
    offset: np.ndarray,
    turn: np.ndarray | None = None,
    sweeps: int = 2,
) -> tuple[Mapping, float]:
    """Per finger, the channel mapping's gain (GAINS) and offset (CLOSURE_OFFSETS) by coordinate descent, the
    hand's pose on the wrist fixed; each candidate re-runs the kinematics of every row. Among equal agreements
    the candidate nearer the design (k = 1, b = 0). A finger the hand lacks keeps the design's."""
    cur = Mapping()
    best = agreement(tr, parts, offset, None, turn)
    present = [f for f in range(len(tr.bases)) if np.isfinite(tr.bases[f, 0])]
    for _ in range(sweeps):
        moved = False
        for f in present:
            for k, b in itertools.product(GAINS, CLOSURE_OFFSETS):
                g, o = list(cur.gains), list(cur.offsets)
                if (g[f], o[f]) == (k, b):
                    continue
                g[f], o[f] = float(k), float(b)
                cand = Mapping(tuple(g), tuple(o))
                a = agreement(mapped(tr, scene, cand), parts, offset, None, turn)
                nearer = abs(k - 1.0) + abs(b) < abs(cur.gains[f] - 1.0) + abs(cur.offsets[f])
                if a > best + 1e-9 or (abs(a - best) <= 1e-9 and nearer):
                    best, cur, moved = a, cand, True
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

    def agreement(self, tr: WristTracks, scene: Any, parts: tuple[Part, ...], upto: str = "lengths") -> float:
        """The agreement on `tr` with the stages up to `upto` applied (the offset alone, + the turn, ...)."""
        n = STAGES.index(upto)
        turn = turn_quat(self.turn_deg) if n >= 1 and np.any(self.turn_deg) else None
        t = mapped(tr, scene, self.mapping) if n >= 2 else tr
        return agreement(t, parts, self.offset, self.lengths if n >= 3 else None, turn)


def fit_tracks(
    tr: WristTracks,
    scene: Any,
    parts: tuple[Part, ...],
    turn: bool,
    mapping: bool,
    lengths: bool,
    say: Callable[[str], None] = lambda _: None,
) -> HandFit:
    """The stages asked for, in STAGES order, each with the ones before it fixed (the turn refines the offset);
    `say` hears each stage's result (the CLI's progress)."""
    off, a = fit_offset(tr, parts)
    say(f"offset {np.round(off, 3).tolist()} m: {a:.0%}")
    t = np.zeros(3)
    if turn:
        t, off, a = fit_turn(tr, parts, off)
        say(f"turn {t.tolist()} deg: {a:.0%}")
    tq = turn_quat(t) if np.any(t) else None
    m = Mapping()
    if mapping:
        m, a = fit_mapping(tr, scene, parts, off, tq)
        say(f"mapping gains {list(m.gains)} offsets {list(m.offsets)}: {a:.0%}")
    sc = None
    if lengths:
        sc, a = fit_lengths(mapped(tr, scene, m), parts, off, turn=tq)
        say(f"lengths {sc.tolist()}: {a:.0%}")
    return HandFit(off, t, m, sc, a)


def fit_hand(
    path: str,
    folds: int = 5,
    seed: int = 0,
    hand: str | None = None,
    lengths: bool = False,
    turn: bool = False,
    mapping: bool = False,
    progress: bool = False,
) -> dict[str, Any]:
    """The wrist offset of the dataset's hand (or `hand`), and with `turn`, `mapping` and `lengths` the hand's
    turn on the wrist, each finger's channel gain and offset and each finger's length scale; k-fold held-out
    agreement after each stage, and the final fit on all demos. `progress` reports each fold's stages on stderr
    (a fit with the mapping takes minutes)."""
    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, hand or ds.manifest.hand)
    parts = scene.task.object_parts
    tr = wrist_tracks(path, hand)
    n = len(tr.grasp_rows)
    stages = [s for s, on in zip(STAGES, (True, turn, mapping, lengths)) if on]
    per_fold = []

    def say_for(label: str) -> Callable[[str], None]:
        return (
            (lambda msg: print(f"fit-hand {label}: {msg}", file=sys.stderr, flush=True))
            if progress
            else (lambda _: None)
        )

    for k, train, test in kfold_splits(n, folds, seed, where=f"{path}: "):
        fit = fit_tracks(tr.subset(train), scene, parts, turn, mapping, lengths, say_for(f"fold {k + 1}/{folds}"))
        held = tr.subset(test)
        by_stage = {s: round(fit.agreement(held, scene, parts, s), 4) for s in stages}
        per_fold.append(
            dict(
                fold=k,
                demos=len(test),
                offset=[round(float(v), 4) for v in fit.offset],
                train_agreement=round(fit.train_agreement, 4),
                held_out_before=round(agreement(held, parts, np.zeros(3)), 4),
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
    fit = fit_tracks(tr, scene, parts, turn, mapping, lengths, say_for("all demos"))
    offs = np.array([f["offset"] for f in per_fold])
    extra: dict[str, Any] = dict(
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
        dataset=str(path),
        task=ds.manifest.task,
        hand=scene.hand.name,
        grasped_demos=n,
        folds=folds,
        seed=seed,
        held_out_agreement_before=round(float(np.mean([f["held_out_before"] for f in per_fold])), 4),
        held_out_agreement_after=round(float(np.mean([f["held_out_after"] for f in per_fold])), 4),
        offset_spread_across_folds=[round(float(v), 4) for v in offs.std(0)],
        per_fold=per_fold,
        offset=[round(float(v), 4) for v in fit.offset],
        agreement_before=round(agreement(tr, parts, np.zeros(3)), 4),
        agreement_after=round(fit.train_agreement, 4),
        agreement_rows=AGREEMENT_ROWS,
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

    from mjx_scenes.hands import fitted, get_hand, register_hand

    try:
        r = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: not a readable fit-hand result ({e})") from None
    if not isinstance(r, dict) or "offset" not in r or "hand" not in r:
        raise DatasetError(f"{path}: not a fit-hand result (no 'hand' and 'offset'; write one with fit-hand --json)")
    if r["hand"] != hand:
        raise DatasetError(f"{path}: a fit of the {r['hand']} hand, and this dataset's hand is {hand}")
    try:
        vals = {k: tuple(float(v) for v in r[k]) for k in FIT_KEYS if r.get(k) is not None}
        sizes = dict(offset=3, turn_deg=3, gains=5, closure_offsets=5, lengths=5)
        bad = [k for k, v in vals.items() if len(v) != sizes[k] or not all(np.isfinite(v))]
    except (TypeError, ValueError):
        bad = ["a value that is not a list of numbers"]
    if bad:
        raise DatasetError(f"{path}: bad fit values: {', '.join(bad)}")
    spec = fitted(get_hand(hand), **vals)
    digest = hashlib.sha1(json.dumps(vals, sort_keys=True).encode()).hexdigest()[:8]
    return register_hand(replace(spec, name=f"{hand}@fit-{digest}"))


def format_fit_hand(r: dict[str, Any]) -> str:
    ho = r["held_out_agreement_by_stage"]
    lines = [
        f"{r['dataset']} ({r['task']}, {r['hand']} hand): {r['grasped_demos']} grasped demos",
        f"  held-out kinematic grasp agreement (±{r['agreement_rows']} rows, {r['folds']}-fold): "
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
    if "lengths" in r:
        lines.append(
            f"  phalanx length scales (thumb..little, within {r['length_bounds']}): {r['lengths']} "
            f"(spread across folds {r['length_spread_across_folds']})"
        )
    return "\n".join(lines)
