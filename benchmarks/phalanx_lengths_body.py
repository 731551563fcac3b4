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

import numpy as np  # noqa: E402

from mjx_scenes.frames import quat_rotate  # noqa: E402
from mjx_scenes.scene import make_scene  # noqa: E402
from record.dataset import Dataset  # noqa: E402
from record.fit_geometry import TipTracks, agreement, kfold_splits  # noqa: E402
from record.fit_hand import LENGTH_SCALES  # noqa: E402
from record.hand_tips import (  # noqa: E402
    body_fingers,
    body_radii,
    finger_bases,
    hand_points_world,
    in_frame,
    scaled_about,
)


def tracks_with_bases(path: str):
    """Tips, body points and finger bases over every grasped demo's reach rows (object frame at spawn), and
    each body point's finger (-1: the palm)."""
    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, ds.manifest.hand)
    bases_wrist = finger_bases(scene)
    out = dict(tips=[], body=[], bases=[], rows=[])
    for demo in ds:
        g = demo.grasp_row - 1
        if g < 0:
            continue
        rows = range(g + 1)
        tips, body = hand_points_world(scene, demo, rows)
        base = demo.hand_pos[: g + 1, None] + quat_rotate(demo.hand_quat[: g + 1, None], bases_wrist[None])
        for key, v in (("tips", tips), ("body", body), ("bases", base)):
            out[key].append(in_frame(v, demo.object_pos[0], demo.object_quat[0]))
        out["rows"].append(g)
    return scene, out, body_fingers(scene)


def scaled_tracks(scene, tr, pt_finger, s, idx) -> TipTracks:
    s = np.asarray(s, dtype=float)
    f = np.maximum(pt_finger, 0)
    s_body = np.where(pt_finger >= 0, s[f], 1.0)
    tips = [scaled_about(tr["tips"][i], tr["bases"][i], s) for i in idx]
    body = [scaled_about(tr["body"][i], tr["bases"][i][:, f], s_body) for i in idx]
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
