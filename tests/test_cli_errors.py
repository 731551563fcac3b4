"""A user's mistake ends in one clean line, never a traceback (issue 17 §2).

Each case runs the real command line as a subprocess, on temporary copies of real thesis data, and
checks the exit code (2 usage, 1 data), that the message names the file or value and the problem,
and that stderr holds no traceback. Kept light: no evaluation compile, two epochs of a tiny net.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from .paths import REPO, thesis_demos

# the cubeNoHap set holds four demos saved twice, byte for byte
NOHAP_DUPLICATES = [[48, 53], [58, 60], [122, 125], [168, 170]]


def run(*args: str, ok: tuple[int, ...] | None = None, timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    """`python -m <args>`; never a traceback, never mujoco-mjx's Warp notice."""
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(REPO / ".jax_cache"))
    proc = subprocess.run(
        [sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO, env=env, **kw
    )
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "Failed to import" not in proc.stdout + proc.stderr, proc.stdout + proc.stderr
    if ok is not None:
        assert proc.returncode in ok, (proc.returncode, proc.stderr[-2000:])
    return proc


@pytest.fixture(scope="module")
def nohap(tmp_path_factory):
    """The real cubeNoHap set imported once through the CLI: (dataset folder, the import's run)."""
    out = tmp_path_factory.mktemp("cli") / "nohap"
    proc = run(
        "record",
        "import-thesis",
        str(thesis_demos() / "cubeNoHap"),
        "--task",
        "cube_slot",
        "--haptic",
        "off",
        "-o",
        str(out),
        "--json",
        ok=(0,),
    )
    return out, proc


def _copy(ds: Path, tmp_path: Path) -> Path:
    dst = tmp_path / ds.name
    shutil.copytree(ds, dst)
    return dst


# --- import -----------------------------------------------------------------------------------------


def test_import_flags_byte_identical_duplicates(nohap):
    ds, proc = nohap
    s = json.loads(proc.stdout)
    assert s["imported"] == 200 and [d["demos"] for d in s["duplicates"]] == NOHAP_DUPLICATES
    folder = thesis_demos() / "cubeNoHap"
    for a, b in NOHAP_DUPLICATES:  # a warning naming both files of each pair
        line = next(ln for ln in proc.stderr.splitlines() if f"reach{b}.txt" in ln)
        assert line.startswith("warning: ") and str(folder / f"reach{a}.txt") in line and "byte-identical" in line
    entry = {d["name"]: d for d in json.loads((ds / "manifest.json").read_text())["demos"]}
    assert "byte_identical_duplicate" in entry["demo_00053"]["notes"]
    assert "byte_identical_duplicate" not in entry["demo_00048"]["notes"]


def test_import_warns_of_an_empty_manip_file(tmp_path):
    src, folder = thesis_demos() / "cubeFit", tmp_path / "src"
    folder.mkdir()
    for n in (1, 2):
        shutil.copy(src / f"reach{n}.txt", folder)
    shutil.copy(src / "manip1.txt", folder)
    (folder / "manip2.txt").write_text("")
    proc = run(
        "record", "import-thesis", str(folder), "--task", "cube_slot", "-o", str(tmp_path / "out"), "--json", ok=(0,)
    )
    assert f"warning: {folder / 'manip2.txt'}: empty manip file" in proc.stderr
    s = json.loads(proc.stdout)
    assert s["empty_manip"] == [str(folder / "manip2.txt")] and s["never_grasped"] == ["demo_00002"]


def _unreadable_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "broken"
    folder.mkdir()
    for n in (1, 2):
        lines = (thesis_demos() / "cubeFit" / f"reach{n}.txt").read_text().splitlines()
        lines[30] = "abc"
        (folder / f"reach{n}.txt").write_text("\n".join(lines))
        shutil.copy(thesis_demos() / "cubeFit" / f"manip{n}.txt", folder)
    return folder


def test_an_import_that_writes_nothing_fails_and_leaves_nothing(tmp_path, nohap):
    folder = _unreadable_folder(tmp_path)
    out = tmp_path / "out"
    proc = run("record", "import-thesis", str(folder), "--task", "cube_slot", "-o", str(out), ok=(1,))
    assert f"error: {folder}: none of its 2 demos could be imported" in proc.stderr
    assert not out.exists()
    # --resume into an existing dataset that gains nothing: it fails and the dataset is as it was
    ds = _copy(nohap[0], tmp_path)
    before = (ds / "manifest.json").read_bytes()
    run("record", "import-thesis", str(folder), "--task", "cube_slot", "-o", str(ds), "--resume", ok=(1,))
    assert (ds / "manifest.json").read_bytes() == before and len(list((ds / "demos").glob("*.npz"))) == 200


def test_import_help_describes_task_hand_and_haptic():
    proc = run("record", "import-thesis", "--help", ok=(0,))
    text = " ".join(proc.stdout.split())
    assert "the task the demos perform" in text and "the hand model" in text and "vibration feedback" in text
    assert "{hammer_shelf,bottle_base,can_box,knife_base,mug_base,cube_slot}" in text


# --- usage: exit 2 ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "cmd",
    [
        ["record", "synth", "--task", "nope", "-n", "2", "-o", "X"],
        ["record", "session", "--task", "nope", "--glove", "direct:x.npz", "-o", "X"],
        ["record", "import-thesis", "F", "--task", "nope", "-o", "X"],
        ["eval", "pipeline", "--task", "nope"],
    ],
)
def test_an_unknown_task_is_a_usage_error(cmd, tmp_path):
    proc = run(*[str(tmp_path / a) if a in ("X", "F") else a for a in cmd], ok=(2,))
    assert "argument --task: invalid choice: 'nope'" in proc.stderr and "cube_slot" in proc.stderr
    assert not (tmp_path / "X").exists()


def test_an_unknown_sweep_preset_is_a_usage_error(tmp_path):
    proc = run("train", "sweep", "--data", "D", "--configs", "small,nope", "--workdir", str(tmp_path / "w"), ok=(2,))
    assert "argument --configs: unknown preset 'nope'" in proc.stderr and "mlp1" in proc.stderr


@pytest.mark.parametrize(
    "flag,value,problem",
    [
        ("--n", "0", "must be at least 1, got 0"),
        ("--batch", "-4", "must be at least 1, got -4"),
        ("--horizon", "-1", "must be 0 or more, got -1"),
        ("--n", "x", "'x' is not an integer"),
    ],
)
def test_eval_counts_are_checked(flag, value, problem):
    proc = run("eval", "reproduce", "--workdir", "W", flag, value, ok=(2,))
    assert f"argument {flag}: {problem}" in proc.stderr


def test_eval_pipeline_counts_are_checked():
    proc = run("eval", "pipeline", "--reproductions", "0", ok=(2,))
    assert "argument --reproductions: must be at least 1" in proc.stderr
    proc = run("eval", "pipeline", "--horizon", "-5", ok=(2,))
    assert "argument --horizon: must be 0 or more" in proc.stderr


def test_horizon_0_still_means_auto_and_mjx_is_quiet(tmp_path):
    """--horizon 0 passes the flags (documented: 1.2 x the longest demo); the missing workdir is then a
    data error. This path imports mujoco.mjx: run() checks that its Warp notice is gone."""
    proc = run("eval", "reproduce", "--workdir", str(tmp_path / "nowhere"), "--horizon", "0", ok=(1,))
    assert proc.stderr.startswith(f"error: {tmp_path / 'nowhere'}")


# --- data: exit 1 ----------------------------------------------------------------------------------


def test_eval_select_names_a_missing_candidate_and_refuses_the_test_starts(tmp_path):
    proc = run("eval", "select", "--workdir", str(tmp_path / "nowhere"), ok=(1,))
    assert (
        str(tmp_path / "nowhere" / "summary.json") in proc.stderr and "not a finished training workdir" in proc.stderr
    )
    proc = run("eval", "select", "--workdir", str(tmp_path), "--starts", "test", ok=(2,))
    assert "invalid choice: 'test'" in proc.stderr


def test_replay_of_a_demo_past_the_end(nohap):
    proc = run("record", "replay", str(nohap[0]), "--demo", "200", ok=(1,))
    assert proc.stderr.strip() == f"error: {nohap[0]}: no demo 200; it holds 200 demos (indices 0..199)"


def test_replay_takes_a_touch_distance_and_the_grasp_at_the_recorded_row(nohap):
    """--touch-distance reaches the replay's scene (reported back); a negative one is a usage error; --grasp-at
    recorded grasps at the recorded row."""
    proc = run(
        "record", "replay", str(nohap[0]), "--demo", "0", "--touch-distance", "0.003", "--grasp-at", "recorded",
        "--json", ok=(0,),
    )  # fmt: skip
    s = json.loads(proc.stdout)
    assert s["touch_distance"] == 0.003 and s["grasp_at"] == "recorded"
    assert s["per_demo"][0]["grasp_row"] == s["per_demo"][0]["recorded_grasp_row"]
    proc = run("record", "replay", str(nohap[0]), "--touch-distance", "-0.01", ok=(2,))
    assert "--touch-distance" in proc.stderr


def test_info_into_a_closed_pipe_ends_quietly(nohap):
    proc = subprocess.Popen(
        [sys.executable, "-m", "record", "info", str(nohap[0])],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    proc.stdout.close()  # as `| head` does once it has read enough
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 141
    assert err == "", err


def test_a_glove_that_cannot_be_opened(tmp_path):
    out = tmp_path / "session"
    proc = run(
        "record", "session", "--task", "cube_slot", "--glove", str(tmp_path / "ttyUSB9"), "-o", str(out), ok=(1,)
    )
    assert proc.stderr.startswith(f"error: glove on {tmp_path / 'ttyUSB9'}: cannot open")
    assert not out.exists()  # no empty dataset left behind


def test_a_bad_calibration_file(tmp_path):
    cal = tmp_path / "cal.json"
    cal.write_text('{"offset": [1, 2]}')
    proc = run(
        "record",
        "session",
        "--task",
        "cube_slot",
        "--glove",
        "direct:x.npz",
        "--calibration",
        str(cal),
        "-o",
        str(tmp_path / "s"),
        ok=(1,),
    )
    assert proc.stderr.startswith(f"error: {cal}: ")
    proc = run(
        "record",
        "session",
        "--task",
        "cube_slot",
        "--glove",
        "direct:x.npz",
        "--calibration",
        str(tmp_path / "none.json"),
        "-o",
        str(tmp_path / "s"),
        ok=(1,),
    )
    assert proc.stderr.strip() == f"error: {tmp_path / 'none.json'}: No such file or directory"


@pytest.mark.parametrize(
    "setting, message",
    [
        ("model.chunk=0", "error: model chunk 0: must be >= 1"),
        ("chunk_nets=mainp", "error: chunk_nets 'mainp': unknown net(s) ['mainp']"),
    ],
)
def test_a_bad_model_setting_fails_before_anything_is_written(nohap, tmp_path, setting, message):
    proc = run(
        "train",
        "--data",
        str(nohap[0]),
        "--config",
        "small",
        "--set",
        setting,
        "--workdir",
        str(tmp_path / "run"),
        ok=(1,),
    )
    assert proc.stderr.startswith(message) and not (tmp_path / "run").exists()


def test_train_names_a_missing_dataset_and_makes_no_workdir(tmp_path):
    proc = run(
        "train", "--data", str(tmp_path / "nodata"), "--config", "small", "--workdir", str(tmp_path / "run"), ok=(1,)
    )
    assert proc.stderr.startswith(f"error: {tmp_path / 'nodata' / 'manifest.json'}: no manifest")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("cmd", [("train",), ("train", "sweep")])
@pytest.mark.parametrize(
    "setting, problem",
    [
        ("model.hidden=abc", "'model.hidden=abc': hidden: 'abc' is not a valid int"),
        ("optim.nope=1", "'optim.nope=1': unknown config key 'nope'"),
    ],
)
def test_a_bad_set_value_is_a_usage_error_naming_the_key(tmp_path, cmd, setting, problem):
    proc = run(*cmd, "--data", str(tmp_path / "nodata"), "--workdir", str(tmp_path / "run"), "--set", setting, ok=(2,))
    assert "error: --set" in proc.stderr and problem in proc.stderr and not (tmp_path / "run").exists()


def test_a_bad_sweep_grid_value_is_a_usage_error_before_anything_trains(tmp_path):
    proc = run(
        "train",
        "sweep",
        "--data",
        str(tmp_path / "nodata"),
        "--workdir",
        str(tmp_path / "run"),
        "--grid",
        "model.hidden=8,abc",
        ok=(2,),
    )
    assert "--grid 'model.hidden=abc': hidden: 'abc' is not a valid int" in proc.stderr
    assert not (tmp_path / "run").exists()


def test_a_truncated_demo_is_named_by_train_and_by_check(nohap, tmp_path):
    ds = _copy(nohap[0], tmp_path)
    run("record", "check", str(ds), ok=(0,))
    bad = ds / "demos" / "demo_00002.npz"
    bad.write_bytes(bad.read_bytes()[:300])
    (ds / "demos" / "demo_00009.npz").unlink()
    proc = run("train", "--data", str(ds), "--config", "small", "--workdir", str(tmp_path / "run"), ok=(1,))
    assert proc.stderr.startswith(f"error: {bad}: cannot read demo, the file is damaged (BadZipFile")
    assert f"python -m record check {ds}" in proc.stderr
    proc = run("record", "check", str(ds), "--json", ok=(1,))
    damaged = json.loads(proc.stdout)["damaged"]
    assert [d["file"] for d in damaged] == [str(bad), str(ds / "demos" / "demo_00009.npz")]
    assert "damaged (BadZipFile" in damaged[0]["problem"] and "missing" in damaged[1]["problem"]


def test_a_damaged_checkpoint_falls_back_to_the_intact_step(nohap, tmp_path):
    wd = tmp_path / "run"
    train = [
        "train",
        "--data",
        str(nohap[0]),
        "--config",
        "mlp1",
        "--workdir",
        str(wd),
        "--set",
        "phase_split=false",
        "--set",
        "model.hidden=8",
        "--set",
        "model.layers=1",
        "--set",
        "optim.max_epochs=2",
        "--json",
    ]
    first = json.loads(run(*train, ok=(0,), timeout=300).stdout)
    step = wd / "checkpoints" / "all" / "last" / "2"
    for f in step.rglob("*"):
        if f.is_file():
            f.write_bytes(b"")
    proc = run(*train, "--resume", ok=(0,), timeout=300)
    assert f"warning: checkpoint {step} is damaged" in proc.stderr
    assert "resuming from the intact step 1" in proc.stderr
    again = json.loads(proc.stdout)  # epoch 2 trained again from step 1: the same run (deterministic)
    assert again["nets"]["all"]["epochs"] == 2
    assert np.isclose(again["nets"]["all"]["best_valid_loss"], first["nets"]["all"]["best_valid_loss"], rtol=1e-5)
    assert (wd / "checkpoints" / "all" / "last-2-damaged").is_dir()


# --- the thesis' force-closure files ----------------------------------------------------------------


def test_grasp_quality_reads_the_thesis_qhull_files(tmp_path):
    from eval.grasp_quality import thesis_qhull_points, write_qhull_input

    folder = tmp_path / "forceClosure"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in (1, 2, 10):
        normals = [50 * v / np.linalg.norm(v) for v in rng.normal(size=(4, 3))]
        write_qhull_input(
            str(folder / f"fc{i}.txt"), thesis_qhull_points(normals, list(0.03 * rng.normal(size=(4, 3))))
        )
    (folder / "fc3.txt").write_text("6\n11\n0 0 0 0 0 0\n")
    proc = run("eval", "grasp-quality", "--thesis-qhull", str(folder), "--json", ok=(0,))
    (r,) = json.loads(proc.stdout)["thesis_qhull"]
    assert r["files"] == 4 and r["n"] == 3 and [f["file"] for f in r["per_file"]] == ["fc1.txt", "fc2.txt", "fc10.txt"]
    assert all(f["points"] == 21 and f["fingers"] == 4 for f in r["per_file"])
    assert r["skipped"] == [
        dict(file=str(folder / "fc3.txt"), problem="the count line says 11 points, the file holds 1")
    ]
    text = run("eval", "grasp-quality", "--thesis-qhull", str(folder), ok=(0,)).stdout
    assert "forceClosure" in text and "skipped" in text
    proc = run("eval", "grasp-quality", "--thesis-qhull", str(tmp_path / "none"), ok=(1,))
    assert proc.stderr.strip() == f"error: {tmp_path / 'none'}: not a folder"
