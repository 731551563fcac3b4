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

Kinematics only: each reach row's tips are computed once in the wrist's frame, so an offset costs a
rotation per row. Held-out validation: the demos are split into k folds; each fold's agreement is
measured with the offset (and lengths) fitted on the other folds, before the final fit on all demos.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from mjx_scenes.frames import quat_conj, quat_mul, quat_rotate
from mjx_scenes.scene import make_scene
from mjx_scenes.tasks import Part

from .dataset import Dataset, DatasetError
from .fit_geometry import AGREEMENT_ROWS, agreement_rate, first_grasp_rows, kfold_splits
from .hand_tips import finger_bases, in_frame, scaled_about, tips_world

COARSE = np.arange(-0.08, 0.0801, 0.02)  # m, per axis of the wrist frame
FINE = np.arange(-0.015, 0.01501, 0.005)
FINER = np.arange(-0.004, 0.00401, 0.002)
LENGTH_BOUNDS = (0.85, 1.15)
LENGTH_SCALES = np.round(np.arange(LENGTH_BOUNDS[0], LENGTH_BOUNDS[1] + 1e-9, 0.05), 2)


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
        )

    def scaled(self, scales: np.ndarray | None) -> np.ndarray:
        """The tips with each finger's phalanges scaled about its base (None: as designed)."""
        if scales is None:
            return self.tips
        return scaled_about(self.tips, self.bases[None], scales)


def wrist_tracks(path: str, hand: str | None = None) -> WristTracks:
    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, hand or ds.manifest.hand)
    tips, wp, wq, rows, names = [], [], [], [], []
    for name in ds.names():
        demo = ds.load(name)
        g = demo.grasp_row - 1
        if g < 0:
            continue
        world = tips_world(scene, demo, range(g + 1))
        tips.append(in_frame(world, demo.hand_pos[: g + 1, None], demo.hand_quat[: g + 1, None]))
        oi = quat_conj(demo.object_quat[0])
        wp.append(quat_rotate(oi, demo.hand_pos[: g + 1] - demo.object_pos[0]))
        wq.append(quat_mul(np.broadcast_to(oi, (g + 1, 4)), demo.hand_quat[: g + 1]))
        rows.append(g)
        names.append(name)
    if not names:
        raise DatasetError(f"{path}: no grasped demo to fit the hand to")
    seg = np.r_[0, np.cumsum([len(t) for t in tips])]
    return WristTracks(
        np.concatenate(tips),
        np.concatenate(wp),
        np.concatenate(wq),
        seg,
        np.array(rows, dtype=int),
        names,
        scene.hand.tip_radius,
        finger_bases(scene),
    )


def predicted_rows(
    tr: WristTracks, parts: tuple[Part, ...], offset: np.ndarray, lengths: np.ndarray | None = None
) -> np.ndarray:
    """Per demo, the first reach row of the grasp rule (fit_geometry.first_grasp_rows) with the hand
    moved by `offset` (m) in the wrist's frame and its fingers scaled by `lengths` (None: as designed)."""
    tips = tr.scaled(lengths)
    finite = np.isfinite(tips[..., :1])
    pts = tr.wrist_pos[:, None, :] + quat_rotate(tr.wrist_quat[:, None, :], np.where(finite, tips, 0.0) + offset)
    return first_grasp_rows(np.where(finite, pts, np.inf), tr.seg, parts, tr.tip_radius)


def agreement(tr: WristTracks, parts: tuple[Part, ...], offset: np.ndarray, lengths: np.ndarray | None = None) -> float:
    return agreement_rate(predicted_rows(tr, parts, offset, lengths), tr.grasp_rows)


def fit_lengths(
    tr: WristTracks, parts: tuple[Part, ...], offset: np.ndarray, sweeps: int = 2
) -> tuple[np.ndarray, float]:
    """Per-finger length scales in LENGTH_SCALES by coordinate descent (the offset fixed); among equal
    agreements the scale nearer 1 (the rig's lengths unless the data say otherwise). A finger the hand
    lacks stays at 1."""
    s = np.ones(len(tr.bases))
    best = agreement(tr, parts, offset, s)
    for _ in range(sweeps):
        for f in np.flatnonzero(np.isfinite(tr.bases[:, 0])):
            for v in LENGTH_SCALES:
                c = s.copy()
                c[f] = v
                a = agreement(tr, parts, offset, c)
                if a > best + 1e-9 or (abs(a - best) <= 1e-9 and abs(v - 1.0) < abs(s[f] - 1.0)):
                    best, s = a, c
    return s, best


def fit_offset(tr: WristTracks, parts: tuple[Part, ...]) -> tuple[np.ndarray, float]:
    """Coarse-to-fine grid over the offset; among equal agreements the smaller offset (the model as
    designed unless the data say otherwise)."""

    def search(cands):
        best = (-1.0, np.inf, np.zeros(3))
        for c in cands:
            c = np.asarray(c, dtype=float)
            a, size = agreement(tr, parts, c), float(np.abs(c).sum())
            if a > best[0] + 1e-9 or (abs(a - best[0]) <= 1e-9 and size < best[1]):
                best = (a, size, c)
        return best

    a, _, c = search(itertools.product(COARSE, COARSE, COARSE))
    for grid in (FINE, FINER):
        a, _, c = search(c + np.array(f) for f in itertools.product(grid, grid, grid))
    return c, a


def fit_hand(
    path: str, folds: int = 5, seed: int = 0, hand: str | None = None, lengths: bool = False
) -> dict[str, Any]:
    """The wrist offset of the dataset's hand (or `hand`), and with `lengths` each finger's length scale,
    k-fold held-out agreement, and the final fit."""
    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, hand or ds.manifest.hand)
    parts = scene.task.object_parts
    tr = wrist_tracks(path, hand)
    n = len(tr.grasp_rows)
    per_fold = []
    for k, train, test in kfold_splits(n, folds, seed, where=f"{path}: "):
        fit_tr = tr.subset(train)
        off, a_train = fit_offset(fit_tr, parts)
        sc, a_train = fit_lengths(fit_tr, parts, off) if lengths else (None, a_train)
        held = tr.subset(test)
        per_fold.append(
            dict(
                fold=k,
                demos=len(test),
                offset=[round(float(v), 4) for v in off],
                train_agreement=round(a_train, 4),
                held_out_before=round(agreement(held, parts, np.zeros(3)), 4),
                held_out_after=round(agreement(held, parts, off, sc), 4),
            )
        )
        if lengths:
            per_fold[-1].update(
                lengths=[round(float(v), 2) for v in sc], held_out_offset_only=round(agreement(held, parts, off), 4)
            )
    off, a_all = fit_offset(tr, parts)
    offs = np.array([f["offset"] for f in per_fold])
    extra: dict[str, Any] = {}
    if lengths:
        sc, a_len = fit_lengths(tr, parts, off)
        lens = np.array([f["lengths"] for f in per_fold])
        extra = dict(
            lengths=[round(float(v), 2) for v in sc],
            length_bounds=list(LENGTH_BOUNDS),
            length_spread_across_folds=[round(float(v), 3) for v in lens.std(0)],
            held_out_agreement_offset_only=round(float(np.mean([f["held_out_offset_only"] for f in per_fold])), 4),
            agreement_with_lengths=round(a_len, 4),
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
        offset=[round(float(v), 4) for v in off],
        agreement_before=round(agreement(tr, parts, np.zeros(3)), 4),
        agreement_after=round(a_all, 4),
        agreement_rows=AGREEMENT_ROWS,
        **extra,
    )


def format_fit_hand(r: dict[str, Any]) -> str:
    lines = [
        f"{r['dataset']} ({r['task']}, {r['hand']} hand): {r['grasped_demos']} grasped demos",
        f"  held-out kinematic grasp agreement (±{r['agreement_rows']} rows, {r['folds']}-fold): "
        f"{r['held_out_agreement_before']:.0%} as designed -> {r['held_out_agreement_after']:.0%} with each fold's fit",
        f"  wrist-frame offset on all demos: {r['offset']} m (spread across folds {r['offset_spread_across_folds']}); "
        f"agreement {r['agreement_before']:.0%} -> {r['agreement_after']:.0%}",
    ]
    if "lengths" in r:
        lines.append(
            f"  phalanx length scales (thumb..little, within {r['length_bounds']}): {r['lengths']} "
            f"(spread across folds {r['length_spread_across_folds']}); held out: offset alone "
            f"{r['held_out_agreement_offset_only']:.0%}, with lengths {r['held_out_agreement_after']:.0%}; "
            f"all demos {r['agreement_after']:.0%} -> {r['agreement_with_lengths']:.0%}"
        )
    return "\n".join(lines)
