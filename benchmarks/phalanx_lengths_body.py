"""Per-finger phalanx length scales scored on the hand-body consistent share (fit_geometry.consistent, the body
test on), 5-fold held out: the exploratory check behind the README's `fit-hand --lengths` table (which scores
the tips alone, as fit-hand does). A finger's tips and phalanx points scale about its base; the palm stays.

    python benchmarks/phalanx_lengths_body.py DATA [DATA ...] [--out benchmarks/results/phalanx_lengths_body.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjx_scenes.hands import FINGERS, joint_targets  # noqa: E402
from mjx_scenes.scene import make_scene  # noqa: E402
from record.dataset import Dataset  # noqa: E402
from record.fit_geometry import TipTracks, agreement, kfold_splits  # noqa: E402
from record.fit_hand import LENGTH_SCALES  # noqa: E402
from record.hand_tips import CAPSULE_STATIONS, PALM_GRID, _body_geoms, body_radii, in_frame  # noqa: E402


def tracks_with_bases(path: str):
    """Tips, body points and finger bases over every grasped demo's reach rows (object frame at spawn), and
    each body point's finger (-1: the palm)."""
    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, ds.manifest.hand)
    m, d = scene.model, mujoco.MjData(scene.model)
    caps, boxes = _body_geoms(scene)

    def finger_of(b: int) -> int:
        while b > 0:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or ""
            for k, f in enumerate(FINGERS):
                if name.startswith(f + "_"):
                    return k
            b = int(m.body_parentid[b])
        return -1

    pt_finger = np.array(
        [finger_of(int(m.geom_bodyid[g])) for g in caps for _ in CAPSULE_STATIONS]
        + [-1] * (len(PALM_GRID) ** 2 * len(boxes))
    )
    bases = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{f}_1") for f in FINGERS]
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{f}_tip") for f in FINGERS]
    grid = np.array([(a, b, 0.0) for a in PALM_GRID for b in PALM_GRID])
    st = np.asarray(CAPSULE_STATIONS)[:, None]
    out = dict(tips=[], body=[], bases=[], rows=[])
    for demo in ds:
        g = demo.grasp_row - 1
        if g < 0:
            continue
        tips, body, base = np.zeros((g + 1, 5, 3)), np.zeros((g + 1, len(pt_finger), 3)), np.zeros((g + 1, 5, 3))
        for i in range(g + 1):
            d.qpos[scene.hand_qpos] = np.concatenate([demo.hand_pos[i], demo.hand_quat[i]])
            d.qpos[scene.finger_qpos] = joint_targets(demo.channels[i], scene.cmap)
            mujoco.mj_kinematics(m, d)
            tips[i], base[i] = d.site_xpos[sites], d.xpos[bases]
            pts = [d.geom_xpos[q] + st * (d.geom_xmat[q].reshape(3, 3)[:, 2] * m.geom_size[q][1]) for q in caps]
            pts += [d.geom_xpos[q] + (grid * m.geom_size[q]) @ d.geom_xmat[q].reshape(3, 3).T for q in boxes]
            body[i] = np.concatenate(pts)
        for key, v in (("tips", tips), ("body", body), ("bases", base)):
            out[key].append(in_frame(v, demo.object_pos[0], demo.object_quat[0]))
        out["rows"].append(g)
    return scene, out, pt_finger


def scaled_tracks(scene, tr, pt_finger, s, idx) -> TipTracks:
    s = np.asarray(s, dtype=float)
    f = np.maximum(pt_finger, 0)
    on = (pt_finger >= 0)[None, :, None]
    tips = [tr["bases"][i] + s[None, :, None] * (tr["tips"][i] - tr["bases"][i]) for i in idx]
    body = [
        np.where(on, tr["bases"][i][:, f] + s[f][None, :, None] * (tr["body"][i] - tr["bases"][i][:, f]), tr["body"][i])
        for i in idx
    ]
    return TipTracks(tips, np.asarray(tr["rows"])[list(idx)], scene.hand.tip_radius, body, body_radii(scene))


def fit(scene, tr, pt_finger, idx, parts):
    s = np.ones(5)
    best = agreement(scaled_tracks(scene, tr, pt_finger, s, idx), parts, 0.01)
    for _ in range(2):
        for k in range(5):
            for v in LENGTH_SCALES:
                c = s.copy()
                c[k] = v
                a = agreement(scaled_tracks(scene, tr, pt_finger, c, idx), parts, 0.01)
                if a > best + 1e-9 or (abs(a - best) < 1e-9 and abs(v - 1) < abs(s[k] - 1)):
                    best, s = a, c
    return s, best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data", nargs="+")
    ap.add_argument("--out", default="benchmarks/results/phalanx_lengths_body.json")
    args = ap.parse_args()
    rows = []
    for path in args.data:
        scene, tr, pt_finger = tracks_with_bases(path)
        parts, n = scene.task.object_parts, len(tr["rows"])
        ones = np.ones(5)
        s_all, a_all = fit(scene, tr, pt_finger, range(n), parts)
        held = []
        for _, train, test in kfold_splits(n, 5, 0):
            sk, _ = fit(scene, tr, pt_finger, train, parts)
            held.append(
                (
                    agreement(scaled_tracks(scene, tr, pt_finger, ones, test), parts, 0.01),
                    agreement(scaled_tracks(scene, tr, pt_finger, sk, test), parts, 0.01),
                    sk.tolist(),
                )
            )
        row = dict(
            dataset=path,
            task=scene.task.name,
            demos=n,
            consistent_design=round(agreement(scaled_tracks(scene, tr, pt_finger, ones, range(n)), parts, 0.01), 4),
            lengths=s_all.tolist(),
            consistent_fit=round(a_all, 4),
            held_out_design=round(float(np.mean([h[0] for h in held])), 4),
            held_out_fit=round(float(np.mean([h[1] for h in held])), 4),
            fold_lengths=[h[2] for h in held],
        )
        rows.append(row)
        print(
            f"{row['task']:14s} held-out consistent {row['held_out_design']:.1%} -> {row['held_out_fit']:.1%}; "
            f"all demos {row['consistent_design']:.1%} -> {row['consistent_fit']:.1%} at {row['lengths']}",
            flush=True,
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(dict(command=" ".join(sys.argv), rows=rows), indent=1))


if __name__ == "__main__":
    main()
