"""The glove protocol, driver and emulator, through a real pseudo-terminal serial port (no mocks)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from record import glove_protocol as gp
from record.calibration import (
    THESIS_CALIBRATION,
    Calibration,
    CalibrationError,
    calibrate,
)
from record.glove import Glove, GloveLost
from record.glove_emulator import Fault, GloveEmulator, GloveFrame


def _frame(k: int, value: float = 0.0) -> GloveFrame:
    return GloveFrame(
        k * 200, THESIS_CALIBRATION.raw_for(np.full(13, value)), np.array([0.9238795, 0.0, 0.0, 0.3826834])
    )


def test_commands_match_the_thesis_bytes():
    # §2.5: start streaming = $, 0x0A, 0x03, mode, checksum, # ; checksum = low byte of the sum so far.
    assert gp.start_streaming(1) == bytes([0x24, 0x0A, 0x03, 0x01, (0x24 + 0x0A + 0x03 + 0x01) & 0xFF, 0x23])
    v = gp.vibration([100, 0, 50, 0, 100])  # thumb, index, middle, ring, little
    assert len(v) == 11 and v[:3] == bytes([0x24, 0x60, 0x08])
    # glove motor order is thumb, index, ring, middle, little, the last byte repeated
    assert list(v[3:9]) == [255, 0, 0, 127, 255, 255]
    np.testing.assert_allclose(gp.vibration_levels(v[3:8]), [100, 0, 127 * 100 / 255, 0, 100])


def test_stream_packet_round_trip_and_length():
    p = gp.SensorPacket(
        1, 0x35, 123456, np.arange(23) * 10, 3900, np.array([1.0, 0, 0, 0]), np.array([0.5, 0.5, 0.5, 0.5])
    )
    b = gp.encode_packet(p)
    assert len(b) == 92 and b[2] == 89  # §2.5: L = 89, a 92-byte frame
    (q,) = gp.PacketFramer().packets(b)
    assert q.timestamp_ms == 123456 and np.array_equal(q.sensors, p.sensors)
    np.testing.assert_allclose(q.hand_quat, p.hand_quat, atol=2e-5)


def test_framer_resynchronises_after_garbage_and_corruption():
    rng = np.random.default_rng(0)
    good = [
        gp.encode_packet(
            gp.SensorPacket(1, 1, k, np.full(23, k), 1, np.array([1.0, 0, 0, 0]), np.array([1.0, 0, 0, 0]))
        )
        for k in range(6)
    ]
    bad = bytearray(good[2])
    bad[-2] ^= 0xFF
    stream = (
        rng.integers(0, 256, 50, dtype=np.uint8).tobytes()
        + good[0]
        + good[1][:40]
        + good[1]
        + bytes(bad)
        + b"$\x0a"
        + good[3]
        + good[4]
        + good[5]
    )
    f = gp.PacketFramer()
    got = []
    for i in range(0, len(stream), 7):  # arbitrary chunking, as a serial port delivers bytes
        got += f.packets(stream[i : i + 7])
    stamps = [p.timestamp_ms for p in got]
    assert stamps[-4:] == [1, 3, 4, 5] and 0 in stamps  # every intact packet after the junk
    assert f.stats.bad_checksum >= 1 and f.stats.garbage_bytes > 0


def test_calibration_formula_and_procedure(tmp_path):
    raw = np.array(THESIS_CALIBRATION.offset) + 0.5 * (
        np.array(THESIS_CALIBRATION.max) - np.array(THESIS_CALIBRATION.offset)
    )
    ch = THESIS_CALIBRATION.channels(raw)
    assert ch.shape == (13,) and np.all(ch == 500)
    assert THESIS_CALIBRATION.channels(np.zeros(23))[0] == int(1000 * (0 - 260) / (760 - 260))  # unclamped, truncated
    rng = np.random.default_rng(1)
    open_s = rng.normal(300, 2, (50, 23))
    fist_s = rng.normal(800, 2, (50, 23))
    c = calibrate(open_s, fist_s)
    assert c.channels(np.full(23, 800.0))[0] == pytest.approx(1000, abs=10)
    c.save(tmp_path / "cal.json")
    assert Calibration.load(tmp_path / "cal.json") == c
    (tmp_path / "bad.json").write_text('{"offset": [1, 2]}')
    with pytest.raises(CalibrationError, match="bad.json"):
        Calibration.load(tmp_path / "bad.json")


def test_driver_reads_the_emulator_and_sends_vibration():
    with GloveEmulator(rate_hz=200) as emu:
        with Glove(emu.port, silence_s=1.0) as g:
            for k in range(5):
                emu.push(_frame(k, 100.0 * k))
                p = g.sample_at(k * 200, timeout=3.0)
                assert p.timestamp_ms == k * 200
                assert THESIS_CALIBRATION.channels(p.sensors)[2] == pytest.approx(100.0 * k, abs=2)
            g.vibrate(np.array([100.0, 100.0, 0.0, 0.0, 0.0]))
            deadline = time.monotonic() + 2.0
            while len(emu.vibrations) < g.stats.vibration_packets and time.monotonic() < deadline:
                time.sleep(0.01)
        assert any(np.array_equal(v, [100, 100, 0, 0, 0]) for v in emu.vibrations)
        deadline = time.monotonic() + 2.0
        while emu.streaming and time.monotonic() < deadline:
            time.sleep(0.01)
        assert emu.streaming is False  # the driver stopped streaming on close
        assert np.array_equal(emu.vibrations[-1], np.zeros(5))  # and switched the motors off


def test_vibration_is_refreshed_at_least_every_1_5_s():
    with GloveEmulator(rate_hz=100) as emu, Glove(emu.port, silence_s=5.0) as g:
        emu.push(_frame(0))
        g.vibrate(np.array([0.0, 100.0, 0.0, 0.0, 0.0]))
        time.sleep(3.4)
        sent = [v for v in emu.vibrations if v[1] == 100.0]
        assert len(sent) >= 3  # the change, then refreshes at ~1.5 s and ~3 s


@pytest.mark.parametrize("fault", [Fault(3, "garbage", 200), Fault(3, "bad_checksum"), Fault(3, "truncate")])
def test_bad_bytes_are_counted_not_fatal(fault):
    with GloveEmulator(rate_hz=200, faults=(fault,)) as emu, Glove(emu.port, silence_s=1.0) as g:
        for k in range(12):
            emu.push(_frame(k))
            assert g.sample_at(k * 200, timeout=3.0).timestamp_ms == k * 200
        s = g.summary()
        assert s["corrupt"] + s["garbage_bytes"] > 0 and s["packets"] >= 12 and not s["lost"]


def test_three_second_silence_is_survived_by_reconnecting():
    with GloveEmulator(rate_hz=100, faults=(Fault(5, "pause", 3.0),)) as emu, Glove(emu.port, silence_s=1.0) as g:
        emu.push(_frame(0))
        g.sample_at(0, timeout=2.0)
        time.sleep(0.3)  # the emulator is now inside its 3 s pause
        emu.push(_frame(1))
        p = g.sample_at(200, timeout=8.0)  # after the pause the stream resumes
        assert p.timestamp_ms == 200
        assert g.stats.silences >= 1 and g.stats.reconnects >= 1 and not g.stats.lost


def test_a_reconnect_does_not_wait_for_a_boot_again():
    """The boot wait (4 s for a real glove) is the first open's: after a hiccup in a running stream the
    recorder must get fresh frames at once, not a stale one for the boot wait (a viewer session on a busy
    machine recorded an old grip for seconds after one)."""
    with (
        GloveEmulator(rate_hz=100, faults=(Fault(5, "pause", 1.0),)) as emu,
        Glove(emu.port, silence_s=0.3, open_wait_s=3.0) as g,
    ):
        emu.push(_frame(0))
        g.sample_at(0, timeout=2.0)
        deadline = time.monotonic() + 5.0
        while g.stats.reconnects == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert g.stats.reconnects >= 1, "the pause was not noticed"
        emu.push(_frame(1))
        p = g.sample_at(200, timeout=2.0)  # the pause ends 0.7 s after the reconnect; the boot wait was 3 s
        assert p.timestamp_ms == 200 and not g.stats.lost


def test_disconnect_is_reported_as_lost():
    with (
        GloveEmulator(rate_hz=100, faults=(Fault(4, "disconnect"),)) as emu,
        Glove(emu.port, silence_s=0.5, reconnects=2) as g,
    ):
        emu.push(_frame(0))
        g.sample_at(0, timeout=2.0)
        with pytest.raises(GloveLost, match=emu.port):
            g.sample_at(10_000, timeout=10.0)
        assert g.stats.lost
