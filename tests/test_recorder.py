"""The recorder and sessions end to end: CPU MuJoCo, the glove emulator behind a real pty, the dataset on disk."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from record.dataset import FIELDS, Dataset
from record.glove_emulator import Fault
from record.session import close_cached_links, run_session, run_synth
from record.viewer_session import KEY_ENTER, KeyboardState

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def synth_cube(tmp_path_factory):
    """Two synthetic cube demos through the emulator, with their glove scripts saved."""
    root = tmp_path_factory.mktemp("synth")
    s = run_synth(
        "cube_slot", 2, str(root / "ds"), haptic=True, seed=3, scripts_dir=str(root / "scripts"), progress=False
    )
    close_cached_links()
    return root, s


def test_synth_writes_successful_cube_demos(synth_cube):
    root, s = synth_cube
    ds = Dataset(root / "ds")
    assert len(ds) == 2 and s.demos_written == 2
    assert s.successes >= 1, s
    d = ds.load(0)
    assert d.grasp_row > 0 and d.flag[d.grasp_row - 1] == 1 and d.flag[-1] == 1
    # the thumb touched as the grasp fired: `touch` is each 0.2 s row's last substep (StepReport.touch), and on the
    # refitted 5 cm cube (12th session) the thumb's contact has ended by the end of the grasp row's step in 21 of
    # 40 demos, so the rows up to the grasp are read
    assert d.touch[max(0, d.grasp_row - 3) : d.grasp_row, 0].any()
    assert ds.manifest.haptic is True and ds.manifest.calibration["source"] == "thesis"


def test_emulated_session_equals_the_script_fed_directly(synth_cube, tmp_path):
    root, _ = synth_cube
    script = root / "scripts" / "script_00000.npz"
    em = run_session("cube_slot", f"emulate:{script}", str(tmp_path / "em"))
    run_session("cube_slot", f"direct:{script}", str(tmp_path / "di"))
    a, b = Dataset(tmp_path / "em").load(0), Dataset(tmp_path / "di").load(0)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    # ... and equal to what the synthetic run itself recorded through its live emulator
    c = Dataset(root / "ds").load(0)
    np.testing.assert_array_equal(a.channels, c.channels)
    np.testing.assert_array_equal(a.hand_pos, c.hand_pos)
    # the emulator received the vibration commands the touches imply (changes, plus refreshes)
    changes = 1 + int(np.sum(np.any(np.diff(a.touch, axis=0) != 0, axis=1)))
    assert em.emulator_vibrations >= changes - 1 and em.glove["corrupt"] == 0
    assert em.glove["vibration_packets"] >= changes - 1


def test_disconnect_mid_demo_keeps_finished_demos_and_drops_the_partial(synth_cube, tmp_path):
    root, _ = synth_cube
    script = root / "scripts" / "script_00001.npz"
    out = str(tmp_path / "ds")
    first = run_session("cube_slot", f"emulate:{script}", out)
    assert first.demos_written == 1 and first.stopped_because == "done"
    s = run_session(
        "cube_slot", f"emulate:{script}", out, demos=2, emulator_faults=(Fault(0, "disconnect", at_ms=3000),)
    )
    assert s.stopped_because.startswith("glove lost") and s.demos_written == 0
    ds = Dataset(out)
    assert len(ds) == 1 and not ds.orphans()
    ds.load(0)


def test_silence_and_garbage_mid_session_are_survived(synth_cube, tmp_path):
    root, _ = synth_cube
    script = root / "scripts" / "script_00001.npz"
    s = run_session(
        "cube_slot",
        f"emulate:{script}",
        str(tmp_path / "ds"),
        emulator_faults=(
            Fault(0, "garbage", 300, at_ms=1000),
            Fault(0, "bad_checksum", at_ms=1200),
            Fault(0, "truncate", at_ms=1400),
            Fault(0, "pause", 3.0, at_ms=2000),
        ),
    )
    assert s.stopped_because == "done" and s.demos_written == 1
    assert s.glove["corrupt"] >= 1 and s.glove["garbage_bytes"] > 0 and s.glove["silences"] >= 1
    direct = run_session("cube_slot", f"direct:{script}", str(tmp_path / "di"))
    assert direct.demos_written == 1
    np.testing.assert_array_equal(Dataset(tmp_path / "ds").load(0).channels, Dataset(tmp_path / "di").load(0).channels)


def test_kill_9_of_the_recorder_leaves_only_whole_demos(tmp_path):
    out = tmp_path / "ds"
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    p = subprocess.Popen(
        [sys.executable, "-m", "record", "synth", "--task", "cube_slot", "-n", "50", "-o", str(out), "--json"],
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            if (out / "manifest.json").exists() and len(Dataset(out)) >= 2:
                break
            time.sleep(0.2)
        time.sleep(0.7)  # somewhere inside the next demo
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    ds = Dataset(out)
    assert 2 <= len(ds) < 50
    for i in range(len(ds)):
        assert len(ds.load(i)) > 5
    assert len(ds.orphans()) <= 1  # at most one whole file written just before its manifest entry


def test_keyboard_presses_become_one_step_holds():
    kb = KeyboardState(0.2)
    for key in (ord("W"), ord("W"), ord("D")):
        kb.press(key)
    k1, k2, k3 = kb.take(), kb.take(), kb.take()
    np.testing.assert_allclose(k1.held, [0.2, 0.2, 0.0])
    np.testing.assert_allclose(k2.held, [0.0, 0.2, 0.0])
    np.testing.assert_allclose(k3.held, [0.0, 0.0, 0.0])
    kb.press(KEY_ENTER)
    assert kb.take().end_demo and not kb.take().end_demo
