"""The recorder: CPU MuJoCo at the simulation rate, the glove and keyboard as input, one iteration
every control period into the dataset (thesis-system.md §2.1).

Inputs each control step k: a glove sample (raw sensors -> 13 channels by the calibration, IMU
quaternion -> wrist orientation) and the keyboard (how long each translation key was held during
the step; the wrist moves at 0.1 m/s along world axes, as the thesis' W/S, A/D, Q/E). The rules of
mjx_scenes decide grasp, freeze and release; every substep's fingertip touches become vibration
commands to the glove. The demo is written atomically when it ends (goal reached, failed, key, or
time out); a crash, Ctrl-C or a lost glove leaves the finished demos intact and no partial one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from mjx_scenes.control import Command
from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.frames import HAND_REST_QUAT, quat_mul, quat_normalize
from mjx_scenes.hands import FINGERS, recorded_channels
from mjx_scenes.scene import Scene

from . import glove_protocol as gp
from .calibration import THESIS_CALIBRATION, Calibration
from .dataset import PHASE_MANIP, PHASE_REACH, Demo
from .glove import Glove

KEY_SPEED = 0.1  # m/s, the thesis' keyboard translation


@dataclass
class Keys:
    """Seconds each translation axis was held during the step, signed: (A/D, W/S, Q/E) = (x, y, z)."""

    held: np.ndarray = field(default_factory=lambda: np.zeros(3))
    end_demo: bool = False


class GloveInput(Protocol):
    def begin_demo(self) -> None: ...

    def sample(self, k: int, period: float) -> gp.SensorPacket: ...

    def vibrate(self, levels_percent: np.ndarray) -> None: ...


class SerialGlove:
    """A Glove driver as recorder input. lockstep: take the packet stamped for step k (emulator
    scripts, reproducible); otherwise the newest packet (a person wearing a real glove)."""

    EPOCH_GAP_MS = 10_000

    def __init__(self, glove: Glove, lockstep: bool):
        self.glove, self.lockstep = glove, lockstep
        self.epoch_ms = 0

    def begin_demo(self) -> None:
        """Lockstep stamps restart per demo after the newest packet seen, so a stale packet of the
        previous demo (a glove keeps re-sending its last frame) can never pass for step k."""
        newest = self.glove.newest_timestamp()
        self.epoch_ms = 0 if newest is None else newest + self.EPOCH_GAP_MS

    def sample(self, k: int, period: float) -> gp.SensorPacket:
        if self.lockstep:
            return self.glove.sample_at(self.epoch_ms + int(round(k * period * 1000)))
        return self.glove.latest()

    def vibrate(self, levels_percent: np.ndarray) -> None:
        self.glove.vibrate(levels_percent)


class DirectGlove:
    """The same frames without the serial link: encoded and decoded through the packet format so the
    values (16.16 quaternions, uint16 sensors) are exactly what the link would deliver."""

    def __init__(self, frame_for: Callable[[int], gp.SensorPacket]):
        self.frame_for = frame_for
        self.vibrations: list[np.ndarray] = []
        self._last = None
        self.epoch_ms = 0

    def begin_demo(self) -> None:
        pass

    def sample(self, k: int, period: float) -> gp.SensorPacket:
        framer = gp.PacketFramer()
        (p,) = framer.packets(gp.encode_packet(self.frame_for(k)))
        return p

    def vibrate(self, levels_percent: np.ndarray) -> None:
        lv = np.asarray(levels_percent, float)
        if self._last is None or not np.array_equal(lv, self._last):
            self._last = lv.copy()
            self.vibrations.append(gp.vibration_levels(gp.vibration(lv)[3:8]))


def imu_to_wrist(imu_quat: np.ndarray, yaw0_quat: np.ndarray | None = None) -> np.ndarray:
    """Wrist orientation in our world from the glove's wrist IMU quaternion (w-first).

    The IMU's identity is the rig's rest pose (palm down, fingers +y); the heading of the first
    sample is removed by the caller's `yaw0_quat` (the thesis' yaw0), so the glove's compass
    direction does not matter.
    """
    q = quat_normalize(np.asarray(imu_quat, float))
    if yaw0_quat is not None:
        q = quat_mul(yaw0_quat, q)
    return quat_normalize(quat_mul(q, np.asarray(HAND_REST_QUAT)))


@dataclass
class DemoOutcome:
    demo: Demo
    grasp_row: int
    release_row: int
    success: bool
    ended_by: str  # success / failed / key / timeout
    vibration_changes: int


@dataclass(frozen=True)
class RecorderConfig:
    max_seconds: float = 40.0
    rows_after_success: int = 2
    haptics: bool = True  # send vibration commands (the glove's motors); off = the NoHap condition


class Recorder:
    def __init__(
        self,
        scene: Scene,
        glove: GloveInput,
        calibration: Calibration = THESIS_CALIBRATION,
        config: RecorderConfig = RecorderConfig(),
    ):
        self.scene, self.glove, self.calibration, self.config = scene, glove, calibration, config
        self.sim = CpuSim(scene)
        self.period = scene.config.control_period

    def record(
        self,
        spawn_pos: np.ndarray,
        spawn_quat: np.ndarray,
        keys_for: Callable[[int, CpuSim], Keys],
        before_step: Callable[[int, CpuSim], None] | None = None,
        after_step: Callable[[int, CpuSim], None] | None = None,
    ) -> DemoOutcome:
        """One demonstration from this spawn. keys_for(k, sim) gives the keyboard for step k;
        before_step lets a scripted demonstrator push its glove frame for step k first."""
        sim, task = self.sim, self.scene.task
        sim.reset(spawn_pos, spawn_quat)
        self.glove.begin_demo()
        wrist_pos = np.add(task.object_pos, task.hand_start_offset)  # the rig does not move with the spawn (§1.6)
        rows: dict[str, list] = {
            k: []
            for k in (
                "hand_pos",
                "hand_quat",
                "object_pos",
                "object_quat",
                "target_pos",
                "target_quat",
                "channels",
                "phase",
                "touch",
                "flag",
            )
        }
        grasp_row = release_row = -1
        levels = np.zeros(5)
        changes, ended_by, after_success = 0, "timeout", -1
        yaw0 = None
        for k in range(int(round(self.config.max_seconds / self.period))):
            if before_step is not None:
                before_step(k, sim)
            pkt = self.glove.sample(k, self.period)
            keys = keys_for(k, sim)
            if yaw0 is None:
                yaw0 = _heading_removal(pkt.wrist_quat)
            channels = recorded_channels(self.scene.hand, self.calibration.channels(pkt.sensors))
            wrist_quat = imu_to_wrist(pkt.wrist_quat, yaw0)
            wrist_pos = wrist_pos + KEY_SPEED * np.clip(keys.held, -self.period, self.period)
            rep = sim.control_step(Command(wrist_pos, wrist_quat, channels))
            new_levels = np.where(rep.touch, 100.0, 0.0) if self.config.haptics else np.zeros(5)
            if not np.array_equal(new_levels, levels):
                changes += 1
                levels = new_levels
            self.glove.vibrate(levels)
            hp, hq = sim.hand_pose()
            op, oq = sim.object_pose()
            phase = PHASE_MANIP if grasp_row >= 0 else PHASE_REACH
            if rep.grasped and grasp_row < 0:
                grasp_row = k + 1  # this row is the flagged last reach row; manip starts next
            if rep.released and release_row < 0:
                release_row = k
            for name, v in (
                ("hand_pos", hp),
                ("hand_quat", hq),
                ("object_pos", op),
                ("object_quat", oq),
                ("target_pos", task.target_pos),
                ("target_quat", task.target_quat),
                ("channels", channels),
                ("phase", phase),
                ("touch", rep.touch.astype(np.int8)),
                ("flag", 1 if rep.grasped else 0),
            ):
                rows[name].append(np.asarray(v))
            if after_step is not None:
                after_step(k, sim)
            if rep.numerical_failure:
                ended_by = "failed"
                break
            if keys.end_demo:
                ended_by = "key"
                break
            goal = sim.goal()
            if after_success < 0 and bool(goal.success):
                after_success = k
            if after_success >= 0 and k - after_success >= self.config.rows_after_success:
                ended_by = "success"
                break
            if bool(goal.fell_off):
                ended_by = "failed"
                break
        self.glove.vibrate(np.zeros(5))
        rows["flag"][-1] = np.asarray(1)  # the quit row
        demo = Demo(
            **{k: np.stack(v) for k, v in rows.items()},
            info=dict(
                spawn_pos=np.asarray(spawn_pos).tolist(),
                spawn_quat=np.asarray(spawn_quat).tolist(),
                ended_by=ended_by,
                release_row=release_row,
                fingers_frozen=[f for f, t in zip(FINGERS, sim.state.frozen) if t],
            ),
        )
        return DemoOutcome(demo, grasp_row, release_row, ended_by == "success", ended_by, changes)


def _heading_removal(q: np.ndarray) -> np.ndarray:
    """The yaw-only rotation that turns the first IMU sample's heading to zero (the thesis' yaw0)."""
    w, x, y, z = np.asarray(q, float)
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([np.cos(-yaw / 2), 0.0, 0.0, np.sin(-yaw / 2)])
