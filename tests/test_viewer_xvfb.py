"""The interactive recording path as a person uses it, on a real X display (Xvfb): `record session
--viewer` with the glove on a serial port (the emulator behind a pty), keys typed into mujoco's
viewer window (xdotool, through XTEST as a keyboard), and screenshots of the display (xwd) that
must show the scene. CI installs the three tools (.ci/run); without them this test fails, saying so.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
from PIL import Image

from record.calibration import THESIS_CALIBRATION
from record.dataset import Dataset
from record.glove_emulator import GloveEmulator, GloveFrame

from .paths import REPO

TOOLS = {"Xvfb": "xvfb", "xwd": "x11-apps", "xdotool": "xdotool"}
PRESSES = 3  # W presses: each holds W for one control step, 0.02 m along +y


def read_xwd(data: bytes) -> np.ndarray:
    """An xwd (X Window Dump, version 7) ZPixmap of a TrueColor screen as an (H, W, 3) uint8 array."""
    h = struct.unpack(">25I", data[:100])
    header_size, version, fmt, _, width, height = h[:6]
    byte_order, bits_per_pixel, bytes_per_line, ncolors = h[7], h[11], h[12], h[19]
    assert version == 7 and fmt == 2 and bits_per_pixel in (24, 32), h
    bpp = bits_per_pixel // 8
    start = header_size + 12 * ncolors
    rows = np.frombuffer(data, np.uint8, height * bytes_per_line, start).reshape(height, bytes_per_line)
    px = rows[:, : width * bpp].reshape(height, width, bpp).astype(np.uint32)
    order = range(bpp) if byte_order == 0 else range(bpp - 1, -1, -1)  # 0: least significant byte first
    value = sum(px[..., i] << (8 * k) for k, i in enumerate(order))
    out = []
    for mask in h[14:17]:  # red, green, blue masks
        shift = (mask & -mask).bit_length() - 1
        out.append(((value & mask) >> shift).astype(np.uint8))
    return np.stack(out, -1)


@pytest.fixture(scope="module")
def display(tmp_path_factory):
    """A fresh Xvfb server on a display number it picks itself (-displayfd: no clash with another)."""
    missing = [f"{tool} (apt package {pkg})" for tool, pkg in TOOLS.items() if shutil.which(tool) is None]
    if missing:
        pytest.fail(
            "the viewer test needs " + ", ".join(missing) + ": apt-get install -y xvfb x11-apps xdotool"
            " (.ci/run installs them)"
        )
    log = tmp_path_factory.mktemp("xvfb") / "xvfb.log"
    read, write = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", "1280x720x24", "-nolisten", "tcp"],
        pass_fds=(write,),
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
    )
    os.close(write)
    try:
        with os.fdopen(read) as f:
            number = f.readline().strip()  # written once the server accepts clients
        if not number:
            pytest.fail(f"Xvfb did not start: {log.read_text()[-2000:]}")
        yield f":{number}"
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def _x(env: dict, *args: str) -> str:
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=30, check=True).stdout


def _window_picture(env: dict, wid: str) -> np.ndarray:
    """A screenshot of the whole display (xwd -root), cut to the viewer's window."""
    geo = dict(line.split("=") for line in _x(env, "xdotool", "getwindowgeometry", "--shell", wid).split())
    shot = subprocess.run(["xwd", "-root", "-silent"], env=env, capture_output=True, timeout=30, check=True).stdout
    x, y, w, h = (int(geo[k]) for k in ("X", "Y", "WIDTH", "HEIGHT"))
    return read_xwd(shot)[y : y + h, x : x + w]


def _skin(img: np.ndarray) -> np.ndarray:
    """Pixels of the hand's skin colour (builder.SKIN, lit): warm, red > green > blue; the viewer's
    panels are grey, dark red and blue, the table white, the floor blue-grey."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return (r > 150) & (r > g) & (g > b) & (r - b > 40) & (r - b < 140)


def _frame(t_ms: int, channels: float) -> GloveFrame:
    return GloveFrame(t_ms, THESIS_CALIBRATION.raw_for(np.full(13, channels)), np.array([1.0, 0.0, 0.0, 0.0]))


@pytest.mark.timeout(300)
def test_viewer_session_on_a_real_display_records_glove_and_keys_and_draws_the_scene(display, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env.update(DISPLAY=display, MUJOCO_GL="glfw", JAX_PLATFORMS="cpu")  # as a person runs it: a GLFW window
    out, log = tmp_path / "ds", tmp_path / "session.log"
    with GloveEmulator(rate_hz=100) as emu:
        emu.push(_frame(0, 100.0))  # an open hand, streamed until the next frame
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "record",
                "session",
                "--task",
                "cube_slot",
                "--glove",
                emu.port,
                "--viewer",
                "-o",
                str(out),
                "--json",
            ],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=log.open("w"),
            text=True,
        )
        try:
            wid, deadline = "", time.monotonic() + 120
            while not wid and time.monotonic() < deadline:
                assert proc.poll() is None, f"the session ended early: {log.read_text()[-3000:]}"
                r = subprocess.run(
                    ["xdotool", "search", "--onlyvisible", "--name", "MuJoCo"],
                    env=env,
                    capture_output=True,
                    text=True,
                    timeout=30,
                )
                wid = r.stdout.split()[0] if r.stdout.split() else ""
                time.sleep(0.2)
            assert wid, "no viewer window appeared on the display"
            # the viewer shows LOADING... until its first frame of the scene: wait for the hand to be drawn
            deadline = time.monotonic() + 60
            while _skin(before := _window_picture(env, wid)).sum() < 100 and time.monotonic() < deadline:
                time.sleep(0.5)
            Image.fromarray(before).save(tmp_path / "before.png")
            # a blank or flat window has a handful of colours; the drawn viewer ~1,000 (panels' text, lit scene).
            # Counted at full resolution: a 1-in-4 subsample gave 200-213, too near any threshold (CI failed at 200)
            assert len(np.unique(before.reshape(-1, 3), axis=0)) > 100, "a blank or flat picture"
            assert _skin(before).sum() >= 100, f"the hand is not on screen (see {tmp_path / 'before.png'})"
            white = (before.min(-1) > 235).mean()
            assert 0.02 < white < 0.9, f"the white table should fill part of the window, not {white:.0%}"

            emu.push(_frame(1, 400.0))  # the glove half closes
            time.sleep(1.0)
            _x(env, "xdotool", "windowfocus", "--sync", wid)  # no window manager: give it the keyboard
            _x(env, "xdotool", "key", "--delay", "150", *["w"] * PRESSES)
            time.sleep(1.5)
            after = _window_picture(env, wid)
            Image.fromarray(after).save(tmp_path / "after.png")
            changed = np.any(after != before, axis=-1).sum()
            assert changed > 50, "the viewer's picture did not follow the hand"
            _x(env, "xdotool", "key", "Return")  # ends the demo
            stdout, _ = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, (proc.returncode, log.read_text()[-3000:])  # and the viewer closed cleanly
    s = json.loads(stdout)
    assert s["demos_written"] == 1 and s["ended_by"] == {"key": 1} and s["stopped_because"] == "done", s
    assert s["glove"]["packets"] > 0 and s["glove"]["corrupt"] == 0 and not s["glove"]["lost"]
    d = Dataset(out).load(0)
    assert d.info["ended_by"] == "key"
    np.testing.assert_allclose(d.hand_pos[-1, 1] - d.hand_pos[0, 1], PRESSES * 0.02, atol=0.005)  # W: +y
    np.testing.assert_allclose(d.hand_pos[-1, [0, 2]], d.hand_pos[0, [0, 2]], atol=0.005)
    np.testing.assert_allclose(d.channels[0], 100.0, atol=3)  # the glove's frames, as streamed
    np.testing.assert_allclose(d.channels[-1], 400.0, atol=3)
