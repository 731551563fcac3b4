"""`record fit-hand` on the thesis' real iCub set: the fit finds the wrist offset the hand table holds,
recovers it from the model as it was before the fit, and its k-fold held-out agreement says it generalises."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np

from mjx_scenes.hands import ICUB_WRIST_OFFSET
from mjx_scenes.scene import make_scene
from record.fit_hand import agreement, fit_hand, fit_offset, wrist_tracks
from record.import_thesis import import_thesis

from .paths import REPO, thesis_demos


def test_the_icub_fit_generalises_and_recovers_the_offset_from_the_unfitted_model(tmp_path):
    ds = tmp_path / "icub"
    import_thesis(thesis_demos() / "iCub" / "hammer", ds, "hammer_shelf", hand="icub", progress=False)
    r = fit_hand(str(ds), folds=5)
    assert r["grasped_demos"] == 100 and len(r["per_fold"]) == 5
    assert all(f["demos"] == 20 for f in r["per_fold"])
    # the table's offset is the fit: nothing more to move, and demos no fold was fitted on agree
    assert max(abs(v) for v in r["offset"]) <= 0.005, r["offset"]
    assert r["held_out_agreement_after"] >= 0.55 and r["agreement_after"] >= 0.6, r

    tr = wrist_tracks(str(ds))
    parts = make_scene("hammer_shelf", "icub").task.object_parts
    d = np.asarray(ICUB_WRIST_OFFSET)
    before = replace(tr, tips=tr.tips - d)  # the rigid offset undone: the model before the fit
    assert agreement(before, parts, np.zeros(3)) < 0.1
    found, a = fit_offset(before, parts)
    np.testing.assert_allclose(found, d, atol=0.006)
    assert a >= 0.6


def test_fit_hand_cli_prints_json_and_refuses_more_folds_than_demos(tmp_path):
    ds = tmp_path / "vizzy"
    import_thesis(thesis_demos() / "Vizzy" / "hammer", ds, "hammer_shelf", hand="vizzy", progress=False)
    run = [sys.executable, "-m", "record", "fit-hand", str(ds)]
    p = subprocess.run(run + ["--folds", "3", "--json"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads(p.stdout)
    assert s["hand"] == "vizzy" and s["folds"] == 3 and s["held_out_agreement_after"] >= 0.5, s
    p = subprocess.run(run + ["--folds", "1000"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert p.returncode == 1 and "Traceback" not in p.stderr and "fewer than the 1000 folds" in p.stderr
