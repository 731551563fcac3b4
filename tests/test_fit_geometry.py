"""`record fit-geometry`'s score on the thesis' real mug set: the fingertips alone accept a mug the hand's
body is inside of before the grasp; the body test rejects it, and the task table's fit passes it."""

from __future__ import annotations

import json
import subprocess
import sys

from dataclasses import replace

import numpy as np

from mjx_scenes import hands
from mjx_scenes.scene import make_scene
from mjx_scenes.tasks import Fit, Part
from record.fit_geometry import BODY_TOL, Grid, TipTracks, agreement, body_inside, fit_object, held_out, tip_tracks
from record.import_thesis import import_thesis

from .paths import REPO, thesis_demos

# The mug's tips-only fit of the 5th session (1.5x as wide, handle turned 90 deg): 80 % tip agreement, and
# 0 % of the free replays succeeded.
TIPS_ONLY_MUG = Fit((0.05, 0.008, -0.046), 90.0, 1.5)


def _rig(monkeypatch) -> str:
    """The skeletal rig as it was before the 23rd session's wrist offset, under a name of its own: the hand the
    tips-only mug fit was made against (the table's mug has been fitted against the table's hand since then)."""
    monkeypatch.setitem(hands.HANDS, "skeletal_rig", replace(hands.skeletal_rig(), name="skeletal_rig"))
    return "skeletal_rig"


def test_the_body_test_rejects_the_tips_only_mug_and_passes_the_tables(tmp_path, monkeypatch):
    ds = tmp_path / "mug"
    import_thesis(thesis_demos() / "mugPlace", ds, "mug_base", haptic=True, progress=False)
    tr = tip_tracks(str(ds), hand=_rig(monkeypatch))
    task = make_scene("mug_base").task
    assert len(tr.tips) == 200 and tr.body[0].shape[1:] == (len(tr.body_radius), 3)
    old = TIPS_ONLY_MUG.parts(task.design_parts)
    assert agreement(tr, old) >= 0.75  # the fingertips alone are content
    assert agreement(tr, old, BODY_TOL) <= 0.02  # but the hand is inside that mug before the grasp
    own = tip_tracks(str(ds))  # the table's mug, fitted against the table's hand: it passes the body test
    assert agreement(own, task.object_parts, BODY_TOL) >= 0.25
    assert agreement(own, task.object_parts, BODY_TOL) <= agreement(own, task.object_parts)

    out = subprocess.run(
        [sys.executable, "-m", "record", "fit-geometry", str(ds), "--no-search", "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    # the command scores the table's mug against the dataset's own hand (the table's skeletal one): as the library does
    assert r["body_tol"] == BODY_TOL and r["tip_agreement_after"] >= r["agreement_after"] >= 0.25
    assert r["agreement_after"] == round(agreement(own, task.object_parts, BODY_TOL), 4)
    assert r["tip_agreement_after"] == round(agreement(own, task.object_parts), 4)
    bad = subprocess.run(
        [sys.executable, "-m", "record", "fit-geometry", str(ds), "--body-tol", "deep"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "--body-tol" in bad.stderr and "Traceback" not in bad.stderr


def test_body_inside_counts_only_the_rows_before_the_grasp():
    ball = (Part("ball", "sphere", (0.05,)),)
    far, inside = (0.0, 0.0, 0.3), (0.0, 0.0, 0.045)  # the second: 13 mm deep for a point of radius 8 mm
    body = [np.array([[far], [inside], [far], [far]])]
    tr = TipTracks([np.zeros((4, 5, 3))], np.array([3]), 0.008, body, np.array([0.008]))
    assert body_inside(tr, ball, np.array([3]), 0.01).tolist() == [True]
    assert body_inside(tr, ball, np.array([1]), 0.01).tolist() == [False]  # row 1 is the grasp row itself
    assert body_inside(tr, ball, np.array([3]), 0.02).tolist() == [False]  # shallower than the tolerance
    assert body_inside(tr, ball, np.array([0]), 0.01).tolist() == [False]


def test_the_search_recovers_a_moved_mug_and_its_folds_score_demos_they_never_saw(tmp_path):
    """The table's mug moved by 2 cm: the search (a small grid around it) finds the table's geometry again,
    and each held-out fold is scored with the fit of the other folds."""
    ds = tmp_path / "mug"
    import_thesis(thesis_demos() / "mugPlace", ds, "mug_base", haptic=True, progress=False)
    tr = tip_tracks(str(ds))  # the whole set the table's mug was fitted on (on its first 60 demos the best is 1 cm off)
    table = make_scene("mug_base").task.object_parts
    moved = Fit((0.02, 0.0, 0.0)).parts(table)
    grid = Grid(shifts=(-0.02, 0.0), yaws_deg=(0.0,), scales=(1.0,))
    r = fit_object(tr, moved, BODY_TOL, grid)
    assert r["agreement_after"] > r["agreement_before"] and r["agreement_after"] >= agreement(tr, table, BODY_TOL)
    np.testing.assert_allclose(r["shift"], (-0.02, 0.0, 0.0), atol=0.0051)  # the fine stage steps by 5 mm
    folds = held_out(tr, moved, table, BODY_TOL, 2, grid=grid)
    assert sorted(f["demos"] for f in folds) == [100, 100]
    assert all(f["held_out_fit"] >= f["held_out_design"] for f in folds), folds


def test_body_inside_reads_each_demo_up_to_its_own_grasp_row():
    """Several demos at once: one never inside, one inside only at its grasp row, one inside before it, and
    demos whose grasp row is 0 (nothing before it to read), in any order."""
    ball = (Part("ball", "sphere", (0.05,)),)
    far, inside = [0.0, 0.0, 0.3], [0.0, 0.0, 0.045]
    body = [
        np.array([[far]] * 3),
        np.array([[far], [far], [inside]]),
        np.array([[inside]]),
        np.array([[far], [inside]]),
    ]
    tr = TipTracks([np.zeros((len(b), 5, 3)) for b in body], np.array([2, 2, 0, 1]), 0.008, body, np.array([0.008]))
    got = body_inside(tr, ball, np.array([3, 2, 0, 2]), 0.01)
    assert got.tolist() == [False, False, False, True]


def test_fit_geometry_cli_refuses_one_fold_and_a_negative_seed(tmp_path):
    for args, key in ((["--folds", "1"], "--folds"), (["--seed", "-1"], "--seed")):
        out = subprocess.run(
            [sys.executable, "-m", "record", "fit-geometry", str(tmp_path / "none"), *args],
            cwd=REPO,
            capture_output=True,
            text=True,
        )
        assert out.returncode == 2 and key in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_every_tasks_table_fit_refits_to_itself_from_its_design():
    """`tasks.refitted` applies a fit the way the table applied its own (design, target shift, rest height, turn):
    the table's fit gives the table's task back on all six, and another fit moves the parts and the goal with it."""
    from mjx_scenes.tasks import TASKS, refitted

    for name, t in TASKS.items():
        assert t.design is not None and refitted(t, t.fit) == t, name
    mug = TASKS["mug_base"]
    moved = refitted(mug, Fit((0.06, -0.008, -0.09), 90.0, 1.3781), name="mug_moved")
    assert moved.name == "mug_moved" and moved.target_pos == mug.target_pos
    assert moved.object_parts != mug.object_parts and moved.goal.center != mug.goal.center


def test_replay_with_an_object_fit_replays_that_object_and_refuses_what_is_not_one(tmp_path):
    """`record replay --object-fit FIT.json` on real mugPlace demos: a fit equal to the table's replays exactly as
    the table does, a moved one replays another object, and a score without a search (`--no-search`), a fit of
    another task or an unreadable file is one error line naming it."""
    from mjx_scenes.tasks import get_task
    from record.replay import replay_dataset

    ds = tmp_path / "mug"
    import_thesis(thesis_demos() / "mugPlace", ds, "mug_base", haptic=True, progress=False)
    t = get_task("mug_base")
    same, moved = tmp_path / "same.json", tmp_path / "moved.json"
    same.write_text(json.dumps(dict(task="mug_base", shift=t.fit.shift, yaw_deg=t.fit.yaw_deg, scale=t.fit.scale)))
    moved.write_text(json.dumps(dict(task="mug_base", shift=[0.0, 0.0, -0.09], yaw_deg=90.0, scale=1.0)))
    demos = [0, 2, 8]
    base = replay_dataset(str(ds), demos, progress=False)
    a = replay_dataset(str(ds), demos, progress=False, object_fit=str(same))
    b = replay_dataset(str(ds), demos, progress=False, object_fit=str(moved))
    assert a["task_model"].startswith("mug_base@fit-") and a["object_fit"] == str(same)
    assert [r["outcome"] for r in a["per_demo"]] == [r["outcome"] for r in base["per_demo"]]
    assert [r["grasp_row"] for r in a["per_demo"]] == [r["grasp_row"] for r in base["per_demo"]]
    assert b["task_model"] != a["task_model"]
    assert [r["grasp_row"] for r in b["per_demo"]] != [r["grasp_row"] for r in base["per_demo"]]

    score = subprocess.run(
        [sys.executable, "-m", "record", "fit-geometry", str(ds), "--no-search", "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert score.returncode == 0 and json.loads(score.stdout)["searched"] is False
    (tmp_path / "score.json").write_text(score.stdout)
    other = tmp_path / "other.json"
    other.write_text(json.dumps(dict(task="cube_slot", shift=[0, 0, 0], yaw_deg=0, scale=1)))
    (tmp_path / "junk.json").write_text("{not json")
    for f, why in (("score.json", "--no-search"), ("other.json", "cube_slot"), ("junk.json", "not a readable")):
        out = subprocess.run(
            [sys.executable, "-m", "record", "replay", str(ds), "--demo", "0", "--object-fit", str(tmp_path / f)],
            cwd=REPO,
            capture_output=True,
            text=True,
        )
        assert out.returncode == 1 and f in out.stderr and why in out.stderr, out.stderr
        assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_replay_with_an_object_mass_moves_what_the_hand_pushes_and_refuses_a_bad_mass(tmp_path):
    """`record replay --object-mass KG` on real knifePlace demos: demo_00004, demo_00012 and demo_00031 are never
    grasped free at the table's knife mass (our hand shoves the knife before the thumb arrives) and are grasped and
    placed with the knife at 3 kg (the 24th session's scan, benchmarks/object_mass_scan.py; demo_00018 and
    demo_00030 until the 25th session's 5 mm touch, which grasps them at the table's mass); the table is
    untouched, and a mass of 0 or inf is one usage line."""
    from mjx_scenes.tasks import get_task
    from record.replay import replay_dataset

    ds = tmp_path / "knife"
    import_thesis(thesis_demos() / "knifePlace", ds, "knife_base", haptic=True, progress=False)
    demos = [3, 11, 30]  # indices of demo_00004, demo_00012, demo_00031 (knifePlace numbers its files from 1)
    base = replay_dataset(str(ds), demos, progress=False)
    assert [r["demo"] for r in base["per_demo"]] == ["demo_00004", "demo_00012", "demo_00031"]
    heavy = replay_dataset(str(ds), demos, progress=False, object_mass=3.0)
    assert base["object_mass"] == get_task("knife_base").object_mass < 3.0
    assert heavy["task_model"] == "knife_base@mass-3" and heavy["object_mass"] == 3.0
    assert [r["outcome"] for r in base["per_demo"]] == ["never_grasped"] * 3
    assert [r["outcome"] for r in heavy["per_demo"]] == ["success"] * 3
    assert get_task("knife_base").object_mass == base["object_mass"]  # the table's entry is not replaced
    for bad in ("0", "inf"):
        out = subprocess.run(
            [sys.executable, "-m", "record", "replay", str(ds), "--demo", "0", "--object-mass", bad],
            cwd=REPO,
            capture_output=True,
            text=True,
        )
        assert out.returncode == 2 and "--object-mass" in out.stderr and "Traceback" not in out.stderr, out.stderr
