"""`record fit-hand` on the thesis' real iCub set: the fit finds the wrist offset the hand table holds,
recovers it from the model as it was before the fit, and its k-fold held-out agreement says it generalises."""

from __future__ import annotations

import itertools
import json
import shutil
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from mjx_scenes import hands
from mjx_scenes.frames import quat_rotate
from mjx_scenes.hands import ICUB_WRIST_OFFSET
from mjx_scenes.scene import make_scene
from record.fit_hand import agreement, fit_hand, fit_offset, format_fit_hand, wrist_tracks
from record.import_thesis import import_thesis

from .paths import REPO, thesis_demos


def test_the_icub_fit_generalises_and_recovers_the_offset_from_the_unfitted_model(tmp_path, monkeypatch):
    ds = tmp_path / "icub"
    import_thesis(thesis_demos() / "iCub" / "hammer", ds, "hammer_shelf", hand="icub", progress=False)
    r = fit_hand(str(ds), folds=5, body_tol=None)  # the table's iCub entry is the tips-only fit
    assert r["grasped_demos"] == 100 and r["body_tol"] is None and len(r["per_fold"]) == 5
    assert all(f["demos"] == 20 for f in r["per_fold"])
    # the table's offset is the fit: nothing more to move, and demos no fold was fitted on agree
    assert max(abs(v) for v in r["offset"]) <= 0.005, r["offset"]
    assert r["held_out_agreement_after"] >= 0.55 and r["agreement_after"] >= 0.6, r

    tr = wrist_tracks(str(ds))
    parts = make_scene("hammer_shelf", "icub").task.object_parts
    # the rig before the 21st session's fit (hands.icub_rig), then its 17th-session offset undone: the model before
    monkeypatch.setitem(hands.HANDS, "icub_rig", replace(hands.icub_rig(), name="icub_rig"))
    rig = wrist_tracks(str(ds), hand="icub_rig")
    d = np.asarray(ICUB_WRIST_OFFSET)
    before = replace(rig, tips=rig.tips - d)
    assert agreement(tr, parts, np.zeros(3)) > agreement(rig, parts, np.zeros(3)) + 0.05  # the turn's gain
    assert agreement(before, parts, np.zeros(3)) < 0.1
    found, a = fit_offset(before, parts)
    np.testing.assert_allclose(found, d, atol=0.006)
    assert a >= 0.6


def test_fit_hand_cli_prints_json_and_refuses_more_folds_than_demos(tmp_path):
    ds = tmp_path / "vizzy"
    import_thesis(thesis_demos() / "Vizzy" / "hammer", ds, "hammer_shelf", hand="vizzy", progress=False)
    run = [sys.executable, "-m", "record", "fit-hand", str(ds)]
    p = subprocess.run(
        run + ["--folds", "3", "--lengths", "--body-tol", "off", "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads(p.stdout)
    assert s["body_tol"] is None and "tips only" in format_fit_hand(s)
    assert s["hand"] == "vizzy" and s["folds"] == 3 and s["held_out_agreement_offset_only"] >= 0.5, s
    # Vizzy has no little finger: its scale stays at the design's 1.0; the others within the bounds
    assert len(s["lengths"]) == 5 and s["lengths"][4] == 1.0 and all(0.85 <= v <= 1.15 for v in s["lengths"]), s
    assert all(len(f["lengths"]) == 5 for f in s["per_fold"])
    p = subprocess.run(run + ["--folds", "1000"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert p.returncode == 1 and "Traceback" not in p.stderr and "fewer than the 1000 folds" in p.stderr


def test_fit_hand_cli_fits_turn_and_mapping_within_bounds_and_reports_each_stage(tmp_path):
    """Every stage on 24 real Vizzy demos (a copy of their files, to keep it quick): the JSON has the held-out
    agreement after each stage, the turn, gains and closure offsets within their bounds (Vizzy's missing little
    finger at the design's), progress lines on stderr, and the printed summary names each stage."""
    src = tmp_path / "src"
    src.mkdir()
    for i in range(1, 25):
        for kind in ("reach", "manip"):
            shutil.copy(thesis_demos() / "Vizzy" / "hammer" / f"{kind}{i}.txt", src / f"{kind}{i}.txt")
    ds = tmp_path / "vizzy"
    import_thesis(src, ds, "hammer_shelf", hand="vizzy", progress=False)
    run = [sys.executable, "-m", "record", "fit-hand", str(ds), "--folds", "2", "--turn", "--mapping", "--lengths"]
    p = subprocess.run(run + ["--json"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads(p.stdout)
    assert s["stages"] == ["offset", "turn", "mapping", "lengths"]
    assert s["body_tol"] == 0.01  # the default: the body test of fit-geometry
    assert set(s["held_out_agreement_by_stage"]) == set(s["stages"])
    assert s["held_out_agreement_after"] == s["held_out_agreement_by_stage"]["lengths"]
    assert all(abs(v) <= s["turn_bound_deg"] for v in s["turn_deg"]), s["turn_deg"]
    lo, hi = s["gain_bounds"]
    assert all(lo <= v <= hi for v in s["gains"]) and s["gains"][4] == 1.0 and s["closure_offsets"][4] == 0.0, s
    lo, hi = s["closure_offset_bounds"]
    assert all(lo <= v <= hi for v in s["closure_offsets"]), s
    assert "fit-hand fold 1/2: mapping" in p.stderr and "fit-hand all demos: turn" in p.stderr, p.stderr[-2000:]
    text = format_fit_hand(s)  # what the command prints without --json
    assert "+ mapping" in text and "turn on the wrist" in text and "channel mapping per finger" in text, text
    assert "hand body inside by at most 1 cm" in text, text


def test_scaled_tips_are_the_kinematics_of_a_hand_with_those_lengths_and_the_search_recovers_one(tmp_path, monkeypatch):
    """`fit-hand --lengths`: a finger's tips scaled about its base (WristTracks.scaled) equal our kinematics
    of the hand with those phalanx lengths (hands.with_lengths); and with the index shortened by 1/1.15,
    which costs the iCub set a fifth of its agreement, the search finds the index at 1.15 again."""
    from mjx_scenes import hands
    from record.dataset import Dataset
    from record.fit_hand import fit_lengths
    from record.hand_tips import in_frame, tips_world

    ds = tmp_path / "icub"
    import_thesis(thesis_demos() / "iCub" / "hammer", ds, "hammer_shelf", hand="icub", progress=False)
    tr = wrist_tracks(str(ds))
    s = np.array([0.9, 1.1, 1.0, 0.85, 1.15])
    monkeypatch.setitem(hands.HANDS, "icub_lengths", replace(hands.with_lengths(hands.HANDS["icub"], s), name="x"))
    scene = make_scene("hammer_shelf", "icub_lengths")
    demo = Dataset(str(ds)).load(tr.names[0])
    g = int(tr.grasp_rows[0])
    local = in_frame(tips_world(scene, demo, range(g + 1)), demo.hand_pos[: g + 1, None], demo.hand_quat[: g + 1, None])
    np.testing.assert_allclose(local, tr.scaled(s)[: g + 1], atol=1e-6)
    assert np.abs(local - tr.tips[: g + 1]).max() > 0.005  # the lengths do move the tips

    parts = make_scene("hammer_shelf", "icub").task.object_parts
    short = np.ones(5)
    short[1] = 1 / 1.15
    shortened = replace(tr, tips=tr.scaled(short))
    before, a0 = agreement(shortened, parts, np.zeros(3)), agreement(tr, parts, np.zeros(3))
    assert before < a0 - 0.1, (before, a0)
    found, a = fit_lengths(shortened, parts, np.zeros(3))
    assert found[1] == pytest.approx(1.15) and a >= a0, (found, a, a0)
    assert all(0.85 <= v <= 1.15 for v in found)


def test_a_mapping_and_a_turn_are_the_kinematics_of_the_hand_built_with_them(tmp_path, monkeypatch):
    """`fit-hand --mapping --turn`: the tips the searches score (`mapped`, a turn of the tips about the wrist) are
    the kinematics of the hand table entry they would write (hands.with_closure_map, hands.turned), on real
    iCub rows; the design's mapping leaves the recorded kinematics as they are."""
    from mjx_scenes import hands
    from mjx_scenes.frames import quat_mul, quat_rotate
    from record.fit_hand import Mapping, mapped, turn_quat
    from record.hand_tips import wrist_frame_tips

    ds = tmp_path / "icub"
    import_thesis(thesis_demos() / "iCub" / "hammer", ds, "hammer_shelf", hand="icub", progress=False)
    tr = wrist_tracks(str(ds)).subset(np.arange(8))
    scene = make_scene("hammer_shelf", "icub")
    design = wrist_frame_tips(scene, tr.channels, scene.cmap.open_rad, scene.cmap.closed_rad)
    np.testing.assert_allclose(design, tr.tips, atol=1e-5)
    assert mapped(tr, scene, Mapping()) is tr

    m = Mapping((1.1, 0.8, 1.2, 1.0, 0.9), (0.05, -0.1, 0.0, 0.1, 0.0))
    entry = hands.with_closure_map(hands.HANDS["icub"], m.gains, m.offsets)
    monkeypatch.setitem(hands.HANDS, "icub_mapped", replace(entry, name="icub_mapped"))
    built = make_scene("hammer_shelf", "icub_mapped")
    tips = mapped(tr, scene, m).tips
    np.testing.assert_allclose(tips, wrist_frame_tips(built, tr.channels, built.cmap.open_rad, built.cmap.closed_rad))
    moved = np.linalg.norm(tips - tr.tips, axis=-1).max(0)
    assert moved[1] > 0.005 and moved[3] > 0.005, moved  # the index's gain and the ring's offset move their tips
    # the closure scales of the closing-range scans are the mapping with no offsets
    scaled = hands.with_closure_scales(hands.HANDS["icub"], m.gains)
    assert scaled == hands.with_closure_map(hands.HANDS["icub"], m.gains, (0.0,) * 5)

    q = turn_quat([10.0, -5.0, 15.0])
    monkeypatch.setitem(hands.HANDS, "icub_turned", replace(hands.turned(hands.HANDS["icub"], tuple(q)), name="t"))
    turned = make_scene("hammer_shelf", "icub_turned")
    np.testing.assert_allclose(
        wrist_frame_tips(turned, tr.channels, turned.cmap.open_rad, turned.cmap.closed_rad),
        quat_rotate(q, tr.tips),
        atol=1e-6,
    )
    palm = turned.model.geom("hand_palm")
    np.testing.assert_allclose(palm.pos, quat_rotate(q, np.asarray(hands.HANDS["icub"].palm_pos)), atol=1e-9)
    np.testing.assert_allclose(palm.quat, quat_mul(q, np.asarray(hands.HANDS["icub"].palm_quat)), atol=1e-9)


def test_the_turn_and_mapping_searches_undo_a_perturbation_within_their_bounds(tmp_path, monkeypatch):
    """The hand turned 10 deg off about the wrist, or the thumb's and index's closures off by a tenth of their ranges, costs the
    iCub set agreement; each search gets it back at least to the unperturbed model's (on these 40 demos other
    optima score higher still) and stays within its bounds."""
    from mjx_scenes import hands
    from mjx_scenes.frames import quat_conj, quat_rotate
    from record.fit_hand import (
        CLOSURE_OFFSET_BOUNDS,
        GAIN_BOUNDS,
        TURN_BOUND,
        fit_mapping,
        fit_turn,
        turn_quat,
    )
    from record.hand_tips import wrist_frame_tips

    ds = tmp_path / "icub"
    import_thesis(thesis_demos() / "iCub" / "hammer", ds, "hammer_shelf", hand="icub", progress=False)
    tr = wrist_tracks(str(ds)).subset(np.arange(40))
    scene = make_scene("hammer_shelf", "icub")
    parts = scene.task.object_parts
    a0 = agreement(tr, parts, np.zeros(3))

    off_turn = replace(tr, tips=quat_rotate(quat_conj(turn_quat([0.0, 10.0, 0.0])), tr.tips))
    assert agreement(off_turn, parts, np.zeros(3)) < a0 - 0.1
    t, off, a = fit_turn(off_turn, parts, np.zeros(3))
    assert a >= a0 and np.all(np.abs(t) <= TURN_BOUND) and np.all(np.abs(off) <= 0.02), (t, off, a, a0)
    assert a == pytest.approx(agreement(off_turn, parts, off, None, turn_quat(t)))

    wrong = [0.1, 0.1, 0.0, 0.0, 0.0]  # the thumb and the index closed by a tenth of their range more
    entry = hands.with_closure_map(hands.HANDS["icub"], (1.0,) * 5, tuple(wrong))
    monkeypatch.setitem(hands.HANDS, "icub_off", replace(entry, name="icub_off"))
    bad_scene = make_scene("hammer_shelf", "icub_off")
    bad = replace(tr, tips=wrist_frame_tips(bad_scene, tr.channels, bad_scene.cmap.open_rad, bad_scene.cmap.closed_rad))
    assert agreement(bad, parts, np.zeros(3)) < a0 - 0.05
    m, a = fit_mapping(bad, bad_scene, parts, np.zeros(3))
    assert a >= a0, (m, a, a0)
    assert all(GAIN_BOUNDS[0] <= k <= GAIN_BOUNDS[1] for k in m.gains), m
    assert all(CLOSURE_OFFSET_BOUNDS[0] <= b <= CLOSURE_OFFSET_BOUNDS[1] for b in m.offsets), m


def test_replay_takes_a_fit_hand_result_and_refuses_one_of_another_hand(tmp_path):
    """`record replay --hand-fit FIT.json` replays with the hand the fit describes: a fit that changes nothing
    replays exactly as the table's hand, a fitted turn and offset place the tips where the fit scored them, and
    a file that is no fit of this dataset's hand is one error line naming it."""
    from record.fit_hand import hand_from_fit, turn_quat
    from record.hand_tips import wrist_frame_tips
    from record.replay import replay_dataset

    ds = tmp_path / "icub"
    import_thesis(thesis_demos() / "iCub" / "hammer", ds, "hammer_shelf", hand="icub", progress=False)
    none = tmp_path / "none.json"
    none.write_text(json.dumps(dict(hand="icub", offset=[0, 0, 0], turn_deg=[0, 0, 0], gains=[1] * 5)))
    demos = [0, 1]
    base = replay_dataset(str(ds), demos, progress=False)
    same = replay_dataset(str(ds), demos, progress=False, hand_fit=str(none))
    assert same["hand_fit"] == str(none) and same["hand_model"].startswith("icub@fit-")
    assert same["per_demo"] == base["per_demo"] and same["outcomes"] == base["outcomes"]

    moved = tmp_path / "moved.json"
    moved.write_text(json.dumps(dict(hand="icub", offset=[0.01, -0.02, 0.005], turn_deg=[5, 0, -10])))
    name = hand_from_fit(str(moved), "icub")
    tr = wrist_tracks(str(ds)).subset(np.arange(3))
    s = make_scene("hammer_shelf", name)
    got = wrist_frame_tips(s, tr.channels, s.cmap.open_rad, s.cmap.closed_rad)
    want = quat_rotate(turn_quat([5.0, 0.0, -10.0]), tr.tips) + np.array([0.01, -0.02, 0.005])
    np.testing.assert_allclose(got, want, atol=1e-6)

    other = tmp_path / "skeletal.json"
    other.write_text(json.dumps(dict(hand="skeletal", offset=[0, 0, 0])))
    for bad, says in ((other, "a fit of the skeletal hand"), (tmp_path / "missing.json", "not a readable fit-hand")):
        p = subprocess.run(
            [sys.executable, "-m", "record", "replay", str(ds), "--demo", "0", "--hand-fit", str(bad)],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr[-2000:]
        assert str(bad) in p.stderr and says in p.stderr, p.stderr


def test_the_body_test_is_fit_geometrys_with_the_hand_moved_and_rejects_a_hand_pushed_into_the_mug(tmp_path):
    """`fit-hand --body-tol`: on the real mugPlace set the body points in the wrist's frame are our kinematics of
    the hand's body (hand_points_world), the per-demo verdicts at the design equal fit-geometry's body test; the
    21st session's tips-only mug fit (4 cm down into the mug, whose replays collapsed to 1 %) is consistent in
    far fewer demos than its tips say, and the body-aware offset search (on 60 demos) never picks such a hand."""
    from record.dataset import Dataset
    from record.fit_geometry import BODY_TOL, tip_tracks
    from record.fit_geometry import consistent as geometry_consistent
    from record.fit_hand import _best_first, consistent
    from record.hand_tips import hand_points_world, in_frame

    ds = tmp_path / "mug"  # the whole set: its Unity frames are inferred from the folder (import_thesis)
    import_thesis(thesis_demos() / "mugPlace", ds, "mug_base", progress=False)
    tr = wrist_tracks(str(ds), body=True)
    scene = make_scene("mug_base", "skeletal")
    parts = scene.task.object_parts
    demo = Dataset(str(ds)).load(tr.names[0])
    g = int(tr.grasp_rows[0])
    _, body = hand_points_world(scene, demo, range(g + 1))
    local = in_frame(body, demo.hand_pos[: g + 1, None], demo.hand_quat[: g + 1, None])
    np.testing.assert_allclose(local, tr.body[: g + 1], atol=1e-6)

    design = consistent(tr, parts, np.zeros(3), body_tol=BODY_TOL)
    np.testing.assert_array_equal(design, geometry_consistent(tip_tracks(str(ds)), parts, BODY_TOL))
    tips = consistent(tr, parts, np.zeros(3))
    assert design.sum() < tips.sum(), (design.sum(), tips.sum())  # the body test does reject grasps here

    tr = tr.subset(np.arange(60))
    pushed = np.array([-0.012, -0.007, -0.04])  # the tips-only fit's offset (benchmarks/results/hand_fits)
    a_tips = agreement(tr, parts, pushed)
    a_body = agreement(tr, parts, pushed, body_tol=BODY_TOL)
    assert a_tips > agreement(tr, parts, np.zeros(3)) and a_body < a_tips / 2, (a_tips, a_body)
    # the searches score the body only where the tips' agreement (its upper bound) could beat the best so far:
    # the same choice as scoring every candidate
    grid = [np.array(c) for c in itertools.product((-0.04, 0.0, 0.04), (-0.04, 0.0, 0.04), (-0.04, 0.0, 0.04))]
    sizes = [float(np.abs(c).sum()) for c in grid]
    scored = []

    def exact(c):
        scored.append(c)
        return agreement(tr, parts, c, body_tol=BODY_TOL)

    pruned = _best_first(grid, sizes, exact, lambda c: agreement(tr, parts, c))
    n_pruned = len(scored)
    full = _best_first(grid, sizes, exact)
    assert pruned[0] == full[0] and np.array_equal(pruned[2], full[2]) and n_pruned < len(grid), (pruned, full)

    found, a = fit_offset(tr, parts, body_tol=BODY_TOL)
    assert a == pytest.approx(agreement(tr, parts, found, body_tol=BODY_TOL))
    assert a >= agreement(tr, parts, np.zeros(3), body_tol=BODY_TOL) and a > a_body, (found, a, a_body)


def _first_demos(ds, n: int, dst):
    """A dataset of the first n demos of an imported one (its manifest, Unity frames included, kept)."""
    m = json.loads((ds / "manifest.json").read_text())
    m["demos"] = m["demos"][:n]
    (dst / "demos").mkdir(parents=True)
    for d in m["demos"]:
        shutil.copy(ds / "demos" / f"{d['name']}.npz", dst / "demos")
    (dst / "manifest.json").write_text(json.dumps(m))
    return dst


def test_one_fit_over_several_sets_scores_each_against_its_own_object_and_refuses_two_hands(tmp_path):
    """`record fit-hand A B`: one hand fitted to the grasps of two real sets of different tasks (24 mugPlace and
    24 cubeFit demos), each scored against its own object: the pooled agreement is the sets' own, weighted by
    their demos, each set's held-out agreement is reported, and a set of another hand is one error line."""
    for folder, task in (("mugPlace", "mug_base"), ("cubeFit", "cube_slot")):
        import_thesis(thesis_demos() / folder, tmp_path / f"all_{task}", task, progress=False)
    mug = _first_demos(tmp_path / "all_mug_base", 24, tmp_path / "mug")
    cube = _first_demos(tmp_path / "all_cube_slot", 24, tmp_path / "cube")
    run = [sys.executable, "-m", "record", "fit-hand", str(mug), str(cube), "--folds", "2"]
    p = subprocess.run(run + ["--json"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads(p.stdout)
    assert s["datasets"] == [str(mug), str(cube)] and s["tasks"] == ["mug_base", "cube_slot"], s
    by = s["held_out_by_set"]
    assert sum(v["grasped_demos"] for v in by.values()) == s["grasped_demos"] > 40
    # the pooled agreement is each set's against its own object (every demo held out once: the folds' mean is
    # the pooled one up to the folds' sizes)
    pooled = sum(v["agreement_after"] * v["grasped_demos"] for v in by.values()) / s["grasped_demos"]
    assert pooled == pytest.approx(s["agreement_after"], abs=1e-3), (pooled, s["agreement_after"])
    for path, task in ((mug, "mug_base"), (cube, "cube_slot")):
        tr = wrist_tracks(str(path), body=True)
        parts = make_scene(task, "skeletal").task.object_parts
        own = agreement(tr, parts, np.asarray(s["offset"]), body_tol=s["body_tol"])
        assert by[str(path)]["agreement_after"] == pytest.approx(own, abs=1e-4), (task, own, by[str(path)])
        assert by[str(path)]["agreement_before"] == pytest.approx(
            agreement(tr, parts, np.zeros(3), body_tol=s["body_tol"]), abs=1e-4
        )
    assert "cube_slot (" in format_fit_hand(s) and "mug_base + cube_slot" in format_fit_hand(s)
    # the folds and the final fit in three processes: the same fit, number for number
    p = subprocess.run(run + ["--workers", "3", "--json"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert json.loads(p.stdout) == s

    vizzy = tmp_path / "vizzy"
    import_thesis(thesis_demos() / "Vizzy" / "hammer", vizzy, "hammer_shelf", hand="vizzy", progress=False)
    p = subprocess.run(run[:4] + [str(mug), str(vizzy)], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert str(vizzy) in p.stderr and "one fit is of one hand" in p.stderr, p.stderr
