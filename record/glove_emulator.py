"""A VMG glove behind a pseudo-terminal, speaking the protocol byte for byte (record/glove_protocol.py).

The driver opens the pty's slave path with pyserial exactly as it opens /dev/ttyUSB0. The emulator
streams the frames pushed to it (or a whole script) as type-1 packets at `rate_hz`, stamped with
each frame's script time, so a recorder can take "the sample for control step k" deterministically;
it records every command it receives (start/stop, vibration) and injects faults on request.
"""

from __future__ import annotations

import os
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mjx_scenes.frames import IDENTITY_QUAT

from .glove_protocol import (
    CMD_STREAM,
    CMD_VIBRO,
    MODE_QUAT_FINGERS,
    MODE_STOP,
    PacketFramer,
    SensorPacket,
    encode_packet,
    vibration_levels,
)


@dataclass(frozen=True)
class GloveFrame:
    """What the glove measures at script time `t_ms`: raw sensors and the IMU quaternions."""

    t_ms: int
    sensors: np.ndarray  # (23,) raw
    wrist_quat: np.ndarray = field(default_factory=lambda: np.array(IDENTITY_QUAT))
    hand_quat: np.ndarray = field(default_factory=lambda: np.array(IDENTITY_QUAT))


@dataclass(frozen=True)
class Fault:
    """A fault injected before packet number `at_packet` (or, with `at_ms`, before the first packet of a
    frame stamped at or after it): 'garbage' (n random bytes), 'bad_checksum', 'truncate' (the packet
    cut short), 'pause' (seconds of silence), 'disconnect' (the pty closes)."""

    at_packet: int
    kind: str
    amount: float = 16
    at_ms: int | None = None

    def due(self, packets_sent: int, t_ms: int) -> bool:
        return t_ms >= self.at_ms if self.at_ms is not None else packets_sent >= self.at_packet


class GloveEmulator:
    def __init__(self, rate_hz: float = 100.0, glove_id: int = 0x0035, faults: tuple[Fault, ...] = (), seed: int = 0):
        self.rate_hz, self.glove_id = rate_hz, glove_id
        self.faults = sorted(faults, key=lambda f: f.at_packet)
        self.rng = np.random.default_rng(seed)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.streaming = False
        self.vibrations: list[np.ndarray] = []  # per received vibration packet: levels (%), our finger order
        self.commands: list[tuple[int, bytes]] = []
        self.packets_sent = 0
        self.disconnected = False
        self._frames: deque[GloveFrame] = deque()
        self._current: GloveFrame | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._framer = PacketFramer(stream=False)
        self._threads = [
            threading.Thread(target=self._read_loop, daemon=True, name="glove-emu-rx"),
            threading.Thread(target=self._write_loop, daemon=True, name="glove-emu-tx"),
        ]

    # ---- control -------------------------------------------------------------------------
    def start(self) -> GloveEmulator:
        for t in self._threads:
            t.start()
        return self

    def push(self, frame: GloveFrame) -> None:
        """Queue a frame; the latest queued frame is streamed until the next one arrives."""
        with self._lock:
            self._frames.append(frame)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> GloveEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- threads -------------------------------------------------------------------------
    def _read_loop(self) -> None:
        import select

        while not self._stop.is_set() and not self.disconnected:
            r, _, _ = select.select([self.master], [], [], 0.02)
            if not r:
                continue
            try:
                data = os.read(self.master, 512)
            except OSError:
                return
            for cmd, payload in self._framer.feed(data):
                with self._lock:
                    self.commands.append((cmd, payload))
                    if cmd == CMD_STREAM and payload:
                        self.streaming = payload[0] != MODE_STOP
                    elif cmd == CMD_VIBRO and len(payload) >= 5:
                        self.vibrations.append(vibration_levels(payload))

    def _next_frame(self) -> GloveFrame | None:
        with self._lock:
            if self._frames:
                self._current = self._frames.popleft()
            return self._current

    def _write_loop(self) -> None:
        period = 1.0 / self.rate_hz
        while not self._stop.is_set():
            time.sleep(period)
            if not self.streaming or self.disconnected:
                continue
            frame = self._next_frame()
            if frame is None:
                continue
            pkt = encode_packet(
                SensorPacket(
                    MODE_QUAT_FINGERS, self.glove_id, frame.t_ms, frame.sensors, 3900, frame.wrist_quat, frame.hand_quat
                )
            )
            for f in [f for f in self.faults if f.due(self.packets_sent, frame.t_ms)]:
                self.faults.remove(f)
                pkt = self._inject(f, pkt)
                if self.disconnected:
                    return
            if pkt:
                try:
                    os.write(self.master, pkt)
                except OSError:
                    return
            self.packets_sent += 1

    def _inject(self, f: Fault, pkt: bytes) -> bytes:
        if f.kind == "garbage":
            os.write(self.master, self.rng.integers(0, 256, int(f.amount), dtype=np.uint8).tobytes())
            return pkt
        if f.kind == "bad_checksum":
            b = bytearray(pkt)
            b[-2] ^= 0x5A
            return bytes(b)
        if f.kind == "truncate":
            return pkt[: len(pkt) // 2]
        if f.kind == "pause":
            time.sleep(f.amount)
            return pkt
        if f.kind == "disconnect":
            self.disconnected = True
            os.close(self.master)
            return b""
        raise ValueError(f"unknown fault {f.kind!r}")
