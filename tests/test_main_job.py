"""The README's main job, end to end, as a user runs it (a subprocess on built-in defaults)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

from mjx_scenes.tasks import TASK_NAMES


@pytest.mark.timeout(600)
def test_demo_grasps_lifts_and_places_every_task_and_pictures_each_scene(tmp_path, gl_backend):
    out = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "record", "demo", "--hands", "skeletal", "--out", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout)
    assert summary == json.loads((out / "summary.json").read_text())
    rows = {r["task"]: r for r in summary["results"]}
    assert set(rows) == set(TASK_NAMES)
    for task, r in rows.items():
        assert r["grasped"] and r["lifted"], (task, r)
        assert "thumb" in r["fingers_at_grasp"] and len(r["fingers_at_grasp"]) >= 2
        assert r["released"] and r["release_step"] > r["grasp_step"]
    assert sum(r["success"] for r in rows.values()) >= 5
    # Offscreen rendering works on this machine kind (EGL here; OSMesa is the fallback).
    assert gl_backend in ("egl", "osmesa") and summary["gl_backend"] == gl_backend
    for task in TASK_NAMES:
        img = Image.open(out / f"{task}__skeletal.png")
        assert img.size == (960, 720)
        assert len(np.unique(np.asarray(img.convert("L").resize((64, 48))))) > 20  # a picture, not a blank frame


def test_demo_rejects_unknown_names(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "record", "demo", "--tasks", "hammer", "--no-render", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "unknown task 'hammer'" in proc.stderr


@pytest.mark.timeout(900)
def test_pipeline_runs_scenes_record_train_eval_end_to_end(tmp_path):
    """`make demo` = python -m eval pipeline: every stage runs and hands its output to the next, on the
    main job's nets (64 units) on 20 synthetic cube demos (seed 0), with 30 epochs and 8 reproductions
    instead of the main job's 40 demos, 80 epochs and 16 (half the recording, for CI's time): the grounded
    loop in CPU MuJoCo, from held-out starts, grasps and places the cube in its slot (measured 8/8 at these
    sizes, as at 40 demos and 40 epochs; the nets alone 7/16 of the main job's 16; the thesis' loop 0/16).
    This is CI's small closed loop that must succeed."""
    out = tmp_path / "pipe"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "eval",
            "pipeline",
            "--demos",
            "20",
            "--epochs",
            "30",
            "--reproductions",
            "8",
            "--backend",
            "cpu",
            "--no-pictures",
            "--out",
            str(out),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = json.loads(proc.stdout)
    st = s["stages"]
    assert st["scenes"]["placed"] >= 5 and st["record"]["demos"] == 20 and st["record"]["successes"] == 20
    assert set(st["train"]["nets"]) == {"reach", "manip"}
    ev = st["eval"]
    assert ev["n"] == 8 and sum(ev["outcomes"].values()) == 8 and ev["backend"] == "cpu_mujoco"
    assert 8 - ev["outcomes"].get("never_grasped", 0) >= 6, ev["outcomes"]
    assert ev["successes"] >= 6, ev["outcomes"]
    assert (out / "eval" / "records.parquet").exists() and (out / "run" / "checkpoints" / "manip" / "best").exists()


@pytest.mark.timeout(900)
def test_pipeline_with_candidates_picks_one_by_rollouts_from_training_starts(tmp_path):
    """`eval pipeline --candidates 2`: two nets on one split (seeds 0 and 1, split seed 0), each judged by
    closed-loop rollouts from its training demos' starts (never the test demos'), the chosen one
    evaluated; tiny sizes, the wiring is what is tested (the selection itself: tests/test_eval.py)."""
    from eval.pipeline import PipelineConfig, run_pipeline

    out = tmp_path / "pipe"
    s = run_pipeline(
        PipelineConfig(
            demos=6,
            epochs=2,
            hidden=8,
            reproductions=2,
            horizon=15,
            candidates=2,
            select_reproductions=2,
            backend="cpu",
            pictures=False,
            out=str(out),
        ),
        progress=False,
    )
    sel = s["stages"]["select"]
    runs = {str(out / "run" / "seed_0"), str(out / "run" / "seed_1")}
    assert sel["starts"] == "train" and {r["workdir"] for r in sel["ranking"]} == runs and sel["chosen"] in runs
    assert s["stages"]["eval"]["workdir"] == sel["chosen"] and s["stages"]["train"]["candidates"] == 2
    summaries = [json.loads((Path(r) / "summary.json").read_text()) for r in sorted(runs)]
    assert summaries[0]["test_demos"] == summaries[1]["test_demos"] and summaries[0]["config"]["seed"] == 0
    assert summaries[1]["config"]["seed"] == 1 and summaries[1]["config"]["split_seed"] == 0
    recs = pq.read_table(out / "select" / "candidate_0" / "records.parquet").to_pylist()
    assert {r["start_demo"] for r in recs} <= set(summaries[0]["train_demos"])
    assert json.loads((out / "summary.json").read_text())["stages"]["select"]["chosen"] == sel["chosen"]
