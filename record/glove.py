"""VMG30/VMG35 glove driver over a serial port (pyserial): streaming, framing, vibration, faults.

A reader thread frames packets (record/glove_protocol.py), keeps the recent ones, counts garbage and
corrupt packets, and notices silence: after `silence_s` without a packet it reconnects (close,
reopen, restart streaming) up to `reconnects` times, then marks the glove lost; `GloveLost` is
raised to whoever waits for a sample, so a recorder can stop cleanly (finished demos are already
on disk). Vibration levels are re-sent on change and at least every 1.5 s (the thesis' driver).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np
import serial

from . import glove_protocol as gp

VIBRATION_REFRESH_S = 1.5
START_RESEND_S = 0.5  # the start command is repeated this often until the first packet after an open


class GloveLost(RuntimeError):
    """The glove stopped answering (unplugged, powered off) and reconnecting did not help."""


@dataclass
class GloveStats:
    packets: int = 0
    corrupt: int = 0
    garbage_bytes: int = 0
    silences: int = 0
    reconnects: int = 0
    vibration_packets: int = 0
    lost: bool = False


class Glove:
    def __init__(
        self,
        port: str,
        baudrate: int = gp.BAUDRATE,
        silence_s: float = 2.0,
        reconnects: int = 3,
        keep: int = 4096,
        open_wait_s: float = 0.0,
    ):
        self.port_name, self.baudrate = port, baudrate
        self.silence_s, self.max_reconnects, self.open_wait_s = silence_s, reconnects, open_wait_s
        self.stats = GloveStats()
        self._framer = gp.PacketFramer(stream=True)
        self._recent: deque[gp.SensorPacket] = deque(maxlen=keep)
        self._cv = threading.Condition()
        self._stop = threading.Event()
        self._ser: serial.Serial | None = None
        self._thread: threading.Thread | None = None
        self._levels = np.zeros(5)
        self._levels_sent_at = -np.inf
        self._last_packet = time.monotonic()
        self._wlock = threading.Lock()
        self._awaiting_stream, self._start_sent_at = False, -np.inf

    # ---- link --------------------------------------------------------------------------
    def _open_port(self, boot_wait: bool = True) -> None:
        """Open the port and ask for the stream. Only the first open waits for the glove to boot (the
        thesis waits 4 s): a reconnect must not leave the recorder on a stale frame for that long, so a
        glove still booting after one gets the start command again (`_run`) until packets flow."""
        self._ser = serial.serial_for_url(
            self.port_name,
            baudrate=self.baudrate,
            bytesize=serial.EIGHTBITS,
            parity=serial.PARITY_NONE,
            stopbits=serial.STOPBITS_ONE,
            timeout=0.01,
        )
        if boot_wait and self.open_wait_s:
            time.sleep(self.open_wait_s)
        self._send_start()
        self._last_packet = time.monotonic()
        self._awaiting_stream = True

    def _send_start(self) -> None:
        with self._wlock:
            self._ser.write(gp.start_streaming(gp.MODE_QUAT_FINGERS))
        self._start_sent_at = time.monotonic()

    def open(self) -> Glove:
        try:
            self._open_port()
        except serial.SerialException as e:
            raise GloveLost(f"glove on {self.port_name}: cannot open ({e})") from None
        self._thread = threading.Thread(target=self._run, daemon=True, name="glove-rx")
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._ser is not None:
            try:
                self._ser.write(gp.vibration(np.zeros(5)) + gp.stop_streaming())
                self._ser.close()
            except (serial.SerialException, OSError):
                pass

    def __enter__(self) -> Glove:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def _reconnect(self) -> bool:
        self.stats.silences += 1
        for _ in range(self.max_reconnects):
            if self._stop.is_set():
                return False
            self.stats.reconnects += 1
            try:
                if self._ser is not None:
                    self._ser.close()
                self._open_port(boot_wait=False)
                return True
            except (serial.SerialException, OSError):
                time.sleep(min(0.5, self.silence_s))
        return False

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                # all that waits, not a fixed chunk: a reader that fell behind (a busy recorder) catches up
                # at once, so latest() stays the glove's newest frame; and at least one byte, not 256, so a
                # lone packet is read when it arrives, not at the 10 ms timeout (measured: 8 synthetic demos
                # through the emulator 20.3 -> 13.6 s, the same files; 11.2 s with no serial link)
                data = self._ser.read(max(1, self._ser.in_waiting))
                self._refresh_vibration()
            except (serial.SerialException, OSError, TypeError, AttributeError):
                data, silent = b"", True
            else:
                silent = not data and time.monotonic() - self._last_packet > self.silence_s
            if data:
                pkts = self._framer.packets(data)
                s = self._framer.stats
                self.stats.corrupt, self.stats.garbage_bytes = s.corrupt, s.garbage_bytes
                if pkts:
                    self._last_packet = time.monotonic()
                    self._awaiting_stream = False
                    with self._cv:
                        self._recent.extend(pkts)
                        self.stats.packets += len(pkts)
                        self._cv.notify_all()
            if self._awaiting_stream and time.monotonic() - self._start_sent_at > START_RESEND_S:
                try:
                    self._send_start()  # a glove that was booting when the command came did not hear it
                except (serial.SerialException, OSError):
                    pass
            if silent and not self._reconnect():
                with self._cv:
                    self.stats.lost = True
                    self._cv.notify_all()
                return

    # ---- samples -----------------------------------------------------------------------
    def newest_timestamp(self) -> int | None:
        with self._cv:
            return self._recent[-1].timestamp_ms if self._recent else None

    def latest(self, timeout: float = 1.0) -> gp.SensorPacket:
        return self.sample_at(-1, timeout)

    def sample_at(self, t_ms: int, timeout: float = 5.0) -> gp.SensorPacket:
        """The first packet stamped at or after `t_ms` (-1: the newest), waiting up to `timeout` s.

        With a real glove the stamps are the glove's clock; with the emulator they are script time,
        which makes recordings through the serial link reproducible.
        """
        deadline = time.monotonic() + timeout
        with self._cv:
            while True:
                if self._recent:
                    if t_ms < 0:
                        return self._recent[-1]
                    for p in self._recent:
                        if p.timestamp_ms >= t_ms:
                            return p
                if self.stats.lost:
                    raise GloveLost(
                        f"glove on {self.port_name}: no packets for {self.silence_s} s and "
                        f"{self.max_reconnects} reconnects failed"
                    )
                left = deadline - time.monotonic()
                if left <= 0:
                    raise GloveLost(f"glove on {self.port_name}: no sample for t={t_ms} ms within {timeout} s")
                self._cv.wait(min(left, 0.05))

    # ---- vibration ---------------------------------------------------------------------
    def vibrate(self, levels_percent: np.ndarray) -> None:
        """Set the five motors (thumb, index, middle, ring, little; percent); sent now if changed."""
        lv = np.asarray(levels_percent, dtype=float)
        if not np.array_equal(lv, self._levels):
            self._levels = lv.copy()
            self._send_vibration()

    def _send_vibration(self) -> None:
        if self._ser is None:
            return
        try:
            with self._wlock:
                self._ser.write(gp.vibration(self._levels))
                self.stats.vibration_packets += 1
        except (serial.SerialException, OSError):
            pass  # the reader notices the lost link
        self._levels_sent_at = time.monotonic()

    def _refresh_vibration(self) -> None:
        if time.monotonic() - self._levels_sent_at >= VIBRATION_REFRESH_S:
            self._send_vibration()

    def summary(self) -> dict:
        return asdict(self.stats)
