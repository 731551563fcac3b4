"""Fit where a hand model's fingers sit on the wrist to a dataset's grasps, with k-fold validation.

Why: a recorded demo gives the wrist pose and the channels; our hand model turns them into fingertip
positions. If the model's palm sits elsewhere on the wrist than the recording rig's did (the thesis'
iCub prefab has its palm 0.13 m from the wrist, §2.7), the tips pass beside the object and the
replays never grasp, whatever the object's geometry. The fit searches one rigid offset of the whole
hand in the wrist's frame (the palm and every finger base together) that makes our thumb and another
tip meet the task's object at the recorded grasp row (±2 rows, and not before): the kinematic grasp
agreement of `fit_geometry`, but moving the hand instead of the object.

Kinematics only: each reach row's tips are computed once in the wrist's frame, so an offset costs a
rotation per row. Held-out validation: the demos are split into k folds; each fold's agreement is
measured with the offset fitted on the other folds, before the final fit on all demos.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from mjx_scenes.frames import quat_conj, quat_mul, quat_rotate
from mjx_scenes.hands import FINGERS, joint_targets
from mjx_scenes.scene import make_scene
from mjx_scenes.tasks import Part

from .dataset import Dataset, DatasetError
from .fit_geometry import AGREEMENT_ROWS, part_distance

COARSE = np.arange(-0.08, 0.0801, 0.02)  # m, per axis of the wrist frame
FINE = np.arange(-0.015, 0.01501, 0.005)
FINER = np.arange(-0.004, 0.00401, 0.002)


@dataclass(frozen=True)
class WristTracks:
    """Per grasped demo: its reach rows' tips in the wrist frame, and the wrist's pose in the object's frame."""

    tips_wrist: list[np.ndarray]  # (rows, 5, 3); inf for a finger the hand lacks
    wrist_pos_obj: list[np.ndarray]  # (rows, 3)
    wrist_quat_obj: list[np.ndarray]  # (rows, 4)
    grasp_rows: np.ndarray  # the recorded grasp row of each demo
    names: list[str]
    tip_radius: float

    def flat(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every demo's rows stacked (tips, wrist pos, wrist quat) and the demos' row offsets (n + 1)."""
        if not hasattr(self, "_flat"):
            seg = np.r_[0, np.cumsum([len(t) for t in self.tips_wrist])]
            object.__setattr__(self, "_flat", (np.concatenate(self.tips_wrist), np.concatenate(self.wrist_pos_obj),
                                               np.concatenate(self.wrist_quat_obj), seg))
        return self._flat

    def subset(self, idx: np.ndarray) -> WristTracks:
        return WristTracks([self.tips_wrist[i] for i in idx], [self.wrist_pos_obj[i] for i in idx],
                           [self.wrist_quat_obj[i] for i in idx], self.grasp_rows[idx], [self.names[i] for i in idx],
                           self.tip_radius)


def wrist_tracks(path: str, hand: str | None = None) -> WristTracks:
    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, hand or ds.manifest.hand)
    m, d = scene.model, mujoco.MjData(scene.model)
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{f}_tip") for f in FINGERS]
    tips, wp, wq, rows, names = [], [], [], [], []
    for name in ds.names():
        demo = ds.load(name)
        g = demo.grasp_row - 1
        if g < 0:
            continue
        track = np.full((g + 1, len(FINGERS), 3), np.inf)
        for r in range(g + 1):
            d.qpos[scene.hand_qpos] = np.concatenate([demo.hand_pos[r], demo.hand_quat[r]])
            d.qpos[scene.finger_qpos] = joint_targets(demo.channels[r], scene.cmap)
            mujoco.mj_kinematics(m, d)
            qi = quat_conj(demo.hand_quat[r])
            for k, s in enumerate(sites):
                if s >= 0:
                    track[r, k] = quat_rotate(qi, d.site_xpos[s] - demo.hand_pos[r])
        oi = quat_conj(demo.object_quat[0])
        tips.append(track)
        wp.append(quat_rotate(oi, demo.hand_pos[:g + 1] - demo.object_pos[0]))
        wq.append(quat_mul(np.broadcast_to(oi, (g + 1, 4)), demo.hand_quat[:g + 1]))
        rows.append(g)
        names.append(name)
    return WristTracks(tips, wp, wq, np.array(rows, dtype=int), names, scene.hand.tip_radius)


def predicted_rows(tr: WristTracks, parts: tuple[Part, ...], offset: np.ndarray) -> np.ndarray:
    """Per demo, the first reach row where the thumb and another tip touch the object (-1: never),
    with the hand moved by `offset` (m) in the wrist's frame. All demos' rows at once."""
    tips, p, q, seg = tr.flat()
    finite = np.isfinite(tips[..., 0])
    local = np.where(finite[..., None], tips, 0.0) + offset
    pts = p[:, None, :] + quat_rotate(q[:, None, :], local)
    dist = np.min([part_distance(pts, part) for part in parts], axis=0)
    touch = (dist <= tr.tip_radius) & finite
    fires = touch[:, 0] & touch[:, 1:].any(-1)
    row = np.arange(len(fires)) - np.repeat(seg[:-1], np.diff(seg))  # row number within its demo
    out = np.full(len(seg) - 1, -1)
    demo = np.repeat(np.arange(len(seg) - 1), np.diff(seg))[fires]
    first = np.unique(demo, return_index=True)  # fires is in demo order: the first hit of each demo
    out[first[0]] = row[fires][first[1]]
    return out


def agreement(tr: WristTracks, parts: tuple[Part, ...], offset: np.ndarray) -> float:
    pred = predicted_rows(tr, parts, offset)
    return float(np.mean((pred >= 0) & (np.abs(pred - tr.grasp_rows) <= AGREEMENT_ROWS))) if len(pred) else 0.0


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


def fit_hand(path: str, folds: int = 5, seed: int = 0, hand: str | None = None) -> dict[str, Any]:
    """The wrist offset of the dataset's hand (or `hand`), k-fold held-out agreement, and the final fit."""
    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, hand or ds.manifest.hand)
    parts = scene.task.object_parts
    tr = wrist_tracks(path, hand)
    n = len(tr.names)
    if n < folds:
        raise DatasetError(f"{path}: {n} grasped demos, fewer than the {folds} folds of the validation")
    order = np.random.default_rng(seed).permutation(n)
    per_fold = []
    for k in range(folds):
        test = np.sort(order[k::folds])
        train = np.setdiff1d(np.arange(n), test)
        off, a_train = fit_offset(tr.subset(train), parts)
        held = tr.subset(test)
        per_fold.append(dict(fold=k, demos=len(test), offset=[round(float(v), 4) for v in off],
                             train_agreement=round(a_train, 4),
                             held_out_before=round(agreement(held, parts, np.zeros(3)), 4),
                             held_out_after=round(agreement(held, parts, off), 4)))
    off, a_all = fit_offset(tr, parts)
    offs = np.array([f["offset"] for f in per_fold])
    return dict(dataset=str(path), task=ds.manifest.task, hand=scene.hand.name, grasped_demos=n, folds=folds, seed=seed,
                held_out_agreement_before=round(float(np.mean([f["held_out_before"] for f in per_fold])), 4),
                held_out_agreement_after=round(float(np.mean([f["held_out_after"] for f in per_fold])), 4),
                offset_spread_across_folds=[round(float(v), 4) for v in offs.std(0)],
                per_fold=per_fold, offset=[round(float(v), 4) for v in off],
                agreement_before=round(agreement(tr, parts, np.zeros(3)), 4), agreement_after=round(a_all, 4),
                agreement_rows=AGREEMENT_ROWS)


def format_fit_hand(r: dict[str, Any]) -> str:
    return "\n".join([
        f"{r['dataset']} ({r['task']}, {r['hand']} hand): {r['grasped_demos']} grasped demos",
        f"  held-out kinematic grasp agreement (±{r['agreement_rows']} rows, {r['folds']}-fold): "
        f"{r['held_out_agreement_before']:.0%} as designed -> {r['held_out_agreement_after']:.0%} with each fold's fit",
        f"  wrist-frame offset on all demos: {r['offset']} m (spread across folds {r['offset_spread_across_folds']}); "
        f"agreement {r['agreement_before']:.0%} -> {r['agreement_after']:.0%}",
    ])
