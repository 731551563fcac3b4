"""The VMG30/VMG35 serial protocol (thesis-system.md §2.5), as pure byte functions.

Host -> glove commands are `$`, command, length, payload..., checksum, `#`, the checksum being the
low 8 bits of the sum of every preceding byte (`$` included). Glove -> host stream packets are
`$`, 0x0A, L, payload (big-endian), checksum, `#`, where L counts from the length byte itself up
to and including the checksum. `PacketFramer` cuts a byte stream into packets and resynchronises
after garbage, counting what it threw away; the driver and the emulator share these functions so
that they cannot drift apart.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

HEADER = 0x24  # '$'
TERMINATOR = 0x23  # '#'
PKT_STREAM = 0x0A
CMD_STREAM = 0x0A
CMD_VIBRO = 0x60
MODE_STOP, MODE_QUAT_FINGERS, MODE_RAW_FINGERS = 0, 1, 3
N_SENSORS = 23
BAUDRATE = 230400
# Vibration motors in the glove's order: thumb, index, ring, middle, little (§2.4/§2.5);
# our fingers are ordered thumb, index, middle, ring, little.
MOTOR_ORDER = (0, 1, 3, 2, 4)
MAX_PACKET = 2 + 255 + 1


def checksum(data: bytes) -> int:
    return sum(data) & 0xFF


def command(cmd: int, payload: bytes) -> bytes:
    """A host -> glove command; the length byte counts itself, the payload and the checksum."""
    body = bytes([HEADER, cmd, len(payload) + 2]) + payload
    return body + bytes([checksum(body), TERMINATOR])


def start_streaming(mode: int = MODE_QUAT_FINGERS) -> bytes:
    return command(CMD_STREAM, bytes([mode]))


def stop_streaming() -> bytes:
    return command(CMD_STREAM, bytes([MODE_STOP]))


def vibration(levels_percent: np.ndarray | list[float]) -> bytes:
    """The vibrotactile packet for per-finger levels in percent (thumb, index, middle, ring, little)."""
    lv = np.clip(np.asarray(levels_percent, dtype=float), 0.0, 100.0)
    motors = [int(255 * lv[f] / 100.0) for f in MOTOR_ORDER]
    return command(CMD_VIBRO, bytes(motors + [motors[-1]]))  # the last motor byte is sent twice


def vibration_levels(packet_payload: bytes) -> np.ndarray:
    """Inverse of `vibration` on a received payload: per-finger levels in percent, our finger order."""
    out = np.zeros(5)
    for k, f in enumerate(MOTOR_ORDER):
        out[f] = packet_payload[k] * 100.0 / 255.0
    return out


@dataclass(frozen=True)
class SensorPacket:
    """One decoded stream packet. Quaternions are w-first, in the glove's IMU frames."""

    packet_type: int
    glove_id: int
    timestamp_ms: int
    sensors: np.ndarray  # (23,) raw uint16
    battery: int
    wrist_quat: np.ndarray | None = None  # type 1 only
    hand_quat: np.ndarray | None = None


def encode_packet(p: SensorPacket) -> bytes:
    payload = struct.pack(">BHI", p.packet_type, p.glove_id, p.timestamp_ms & 0xFFFFFFFF)
    if p.packet_type == MODE_QUAT_FINGERS:
        q = np.concatenate([p.wrist_quat, p.hand_quat])
        payload += struct.pack(">8i", *(int(round(v * 65536.0)) for v in q))
    payload += struct.pack(f">{N_SENSORS}H", *(int(v) for v in np.clip(p.sensors, 0, 65535)))
    payload += struct.pack(">H", p.battery)
    length = 1 + len(payload) + 1
    body = bytes([HEADER, PKT_STREAM, length]) + payload
    return body + bytes([checksum(body), TERMINATOR])


def decode_payload(payload: bytes) -> SensorPacket:
    """Decode the bytes between the length byte and the checksum; ValueError if the layout is wrong."""
    ptype, gid, ts = struct.unpack_from(">BHI", payload, 0)
    off, wq, hq = 7, None, None
    need = 7 + (32 if ptype == MODE_QUAT_FINGERS else 0) + 2 * N_SENSORS + 2
    if len(payload) < need:
        raise ValueError(f"packet type {ptype} needs {need} payload bytes, got {len(payload)}")
    if ptype == MODE_QUAT_FINGERS:
        q = np.array(struct.unpack_from(">8i", payload, off), dtype=float) / 65536.0
        wq, hq, off = q[:4], q[4:], off + 32
    sensors = np.array(struct.unpack_from(f">{N_SENSORS}H", payload, off), dtype=np.int64)
    (battery,) = struct.unpack_from(">H", payload, off + 2 * N_SENSORS)
    return SensorPacket(ptype, gid, ts, sensors, battery, wq, hq)


@dataclass
class FramerStats:
    packets: int = 0
    bad_checksum: int = 0
    bad_terminator: int = 0
    bad_layout: int = 0
    garbage_bytes: int = 0

    @property
    def corrupt(self) -> int:
        return self.bad_checksum + self.bad_terminator + self.bad_layout


@dataclass
class PacketFramer:
    """Cut a byte stream into packets; on any inconsistency drop one byte and look for the next header.

    `header` = the two bytes a packet starts with: stream packets from the glove ($, 0x0A), or
    None to accept any command byte (the emulator framing host commands).
    """

    stream: bool = True
    stats: FramerStats = field(default_factory=FramerStats)
    _buf: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        """Add bytes; return the complete, valid (command, payload) pairs found so far."""
        self._buf.extend(data)
        out: list[tuple[int, bytes]] = []
        buf = self._buf
        while True:
            start = buf.find(bytes([HEADER]))
            if start < 0:
                self.stats.garbage_bytes += len(buf)
                buf.clear()
                break
            if start:
                self.stats.garbage_bytes += start
                del buf[:start]
            if len(buf) < 3:
                break
            cmd, length = buf[1], buf[2]
            if (self.stream and cmd != PKT_STREAM) or length < 2:
                self.stats.garbage_bytes += 1
                del buf[:1]
                continue
            total = 2 + length + 1
            if len(buf) < total:
                break
            chk, term = buf[2 + length - 1], buf[total - 1]
            if chk != checksum(bytes(buf[: 2 + length - 1])):
                self.stats.bad_checksum += 1
                del buf[:1]
                continue
            if term != TERMINATOR:
                self.stats.bad_terminator += 1
                del buf[:1]
                continue
            out.append((cmd, bytes(buf[3 : 2 + length - 1])))
            del buf[:total]
            self.stats.packets += 1
        return out

    def packets(self, data: bytes) -> list[SensorPacket]:
        """Stream packets decoded from the new bytes; layout errors are counted, not raised."""
        out = []
        for _, payload in self.feed(data):
            try:
                out.append(decode_payload(payload))
            except (ValueError, struct.error):
                self.stats.packets -= 1
                self.stats.bad_layout += 1
        return out
