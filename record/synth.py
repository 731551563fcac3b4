"""The scripted virtual demonstrator: a simulated person wearing the glove, moving the wrist with the
keyboard, feeling (or not) the fingertip vibrations, recorded by the same `Recorder` as a person.

Per demo it draws a spawn (the task's spawn range, optional yaw) and a style (speed, via-point
offsets, pauses, aim error), then per control step decides a glove frame (raw sensors through the
inverse calibration, the IMU quaternion of the wrist) and the keys held. The wrist follows minimum-jerk
segments between waypoints (the scripted plan's approach and grasp poses, record/scripted.py), capped
by the keyboard's 0.1 m/s: reach, a pause, close, lift, carry to the goal, release (the hand spread
wider than the calibrated open hand), retreat. With haptics, each finger stops closing a step or so
after its vibration starts; without, the closure is judged by eye (a noisy target, deeper or
shallower). A grasp that does not fire once the fingers stop (with haptics: also a thumb that felt
nothing), or an object that does not lift, is retried from where the object is now (`retries`), then
given up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.frames import (
    HAND_REST_QUAT,
    quat_conj,
    quat_mul,
    quat_normalize,
    quat_rotate,
)
from mjx_scenes.hands import N_CHANNELS
from mjx_scenes.scene import Scene
from mjx_scenes.spawn import sample_spawn_np
from mjx_scenes.success import goal_origin

from .calibration import THESIS_CALIBRATION, Calibration
from .glove_emulator import GloveFrame
from .recorder import KEY_SPEED, Keys, RecorderConfig
from .scripted import ScriptConfig, plan_grasp_and_place

# Channels driven by each finger's closure (thumb, index, middle, ring, little); 12 = abduction mean.
FINGER_CHANNELS = ((0, 1, 10, 11), (2, 3), (4, 5), (6, 7), (8, 9))
MAX_WAIT_ROWS = 40  # rows (8 s) the demonstrator waits, at most, for a let-go object to come to rest
# rows at rest before the demonstrator ends the demo: more than the recorder's rows_after_success, so a
# success is seen before the end key
REST_ROWS = RecorderConfig.rows_after_success + 1


@dataclass(frozen=True)
class SynthConfig:
    haptic: bool = True
    peak_speed: float = 0.09  # m/s along the path (the keyboard caps each axis at 0.1 m/s)
    speed_jitter: float = 0.25  # per demo, relative
    via_jitter: float = 0.015  # m, random offset of the approach via-point
    aim_sd_haptic: float = 0.003  # m, where the pinch lands relative to the plan
    aim_sd_nohaptic: float = 0.006
    close_rate: float = 0.2  # closure fraction per control step
    preshape: float = 0.15  # closure while approaching
    squeeze: float = 0.05  # extra closure after feeling contact
    nohap_closure_mean: float = 0.85
    nohap_closure_sd: float = 0.15
    max_pause_steps: int = 2
    retries: int = 1
    release_spread: float = -0.6  # closure when letting go (negative = wider than the calibrated open hand)


def min_jerk(s: float) -> float:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


class Demonstrator:
    """One demo's decisions; `frame(k, sim, felt)` and `keys(k, sim)` are called by the recorder's hooks."""

    def __init__(
        self,
        scene: Scene,
        spawn_pos: np.ndarray,
        spawn_quat: np.ndarray,
        cfg: SynthConfig,
        rng: np.random.Generator,
        calibration: Calibration = THESIS_CALIBRATION,
    ):
        self.scene, self.cfg, self.rng, self.cal = scene, cfg, rng, calibration
        self.period = scene.config.control_period
        task = scene.task
        self.speed = cfg.peak_speed * (1.0 - cfg.speed_jitter * rng.random())
        plan = plan_grasp_and_place(scene, spawn_pos, spawn_quat, ScriptConfig(place=False))
        ends = {ph: c for c, ph in zip(plan.commands, plan.phases)}  # the last command of each phase
        aim = rng.normal(0.0, cfg.aim_sd_haptic if cfg.haptic else cfg.aim_sd_nohaptic, 3) * np.array([1, 1, 0.5])
        self.grasp_pos = np.asarray(ends["descend"].wrist_pos) + aim
        self.grasp_quat = np.asarray(ends["descend"].wrist_quat)
        via = np.asarray(ends["approach"].wrist_pos) + aim + np.r_[rng.normal(0, cfg.via_jitter, 2), 0.0]
        self.start_pos = np.add(task.object_pos, task.hand_start_offset)
        self.close = np.asarray(task.grasp.close, float)
        self.wrist_cmd = self.start_pos.copy()  # mirrors the recorder's keyboard integration
        self.closure = np.zeros(5)
        self.stopped = np.zeros(5, bool)
        self.lag = rng.integers(0, 2, 5)
        self.felt_since = np.full(5, -1)
        self.nohap_target = float(np.clip(rng.normal(cfg.nohap_closure_mean, cfg.nohap_closure_sd), 0.3, 1.3))
        self.retries_left = cfg.retries
        self.stage = "reach"
        self.segments: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]] = []
        self._seg_k = 0  # steps done in the current segment
        self._quat = np.asarray(HAND_REST_QUAT)
        self._pos = self.start_pos.copy()
        self._go(via, self.grasp_quat)
        self._go(self.grasp_pos, self.grasp_quat)
        self.wait = int(rng.integers(0, cfg.max_pause_steps + 1))
        self.end = False
        self.idle = 0
        self.rest_rows = 0  # consecutive rows the let-go object has been at rest

    # ---- motion --------------------------------------------------------------------------
    def _go(self, pos: np.ndarray, quat: np.ndarray, min_steps: int = 1) -> None:
        p0, q0 = self._pos, self._quat
        d = float(np.linalg.norm(pos - p0))
        ang = 2 * np.degrees(np.arccos(min(1.0, abs(float(np.dot(q0, quat))))))
        n = max(min_steps, int(np.ceil(1.875 * d / self.speed / self.period)), int(np.ceil(ang / 90.0 / self.period)))
        self.segments.append((p0.copy(), np.asarray(pos, float).copy(), q0.copy(), np.asarray(quat, float).copy(), n))
        self._pos, self._quat = np.asarray(pos, float).copy(), np.asarray(quat, float).copy()

    def _advance(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """The desired wrist pose for this step; True when no segment is left."""
        if not self.segments:
            return self._pos, self._quat, True
        p0, p1, q0, q1, n = self.segments[0]
        self._seg_k += 1
        s = min_jerk(min(1.0, self._seg_k / n))
        q1s = q1 if np.dot(q0, q1) >= 0 else -q1
        pos, quat = p0 + s * (p1 - p0), quat_normalize((1 - s) * q0 + s * q1s)
        if self._seg_k >= n:
            self.segments.pop(0)
            self._seg_k = 0
        return pos, quat, not self.segments

    # ---- decisions -----------------------------------------------------------------------
    def decide(self, k: int, sim: CpuSim, felt: np.ndarray) -> tuple[GloveFrame, Keys]:
        cfg, held = self.cfg, bool(sim.state.held)
        pos, quat, done = self._advance()
        if self.stage == "reach":
            self.closure[:] = cfg.preshape
            if done:
                self.stage = "pause_close"
        elif self.stage == "pause_close":
            self.wait -= 1
            if self.wait < 0:
                self.stage = "close"
        elif self.stage == "close":
            self._close_fingers(k, felt)
            if held:
                self.stage = "lift"
                self._plan_lift()
            elif self.stopped.all() or (self.cfg.haptic and self._thumb_felt_nothing()):
                self._retry_or_give_up(sim)
        elif self.stage in ("lift", "carry"):
            if done and self.stage == "lift":
                if not held or not self._object_lifted(sim):
                    self._retry_or_give_up(sim)
                else:
                    self.stage = "carry"
                    self._plan_place(sim)
            elif done:
                self.stage = "release"
        elif self.stage == "release":
            # Spread the hand wide: the channels go below the calibrated open value (as 30 % of the
            # thesis' values do), so even a grasp caught with the fingers barely closed is released.
            self.closure[:] = cfg.release_spread
            self.stage = "retreat"
            self._go(self._pos + np.array([0.0, 0.0, 0.08]), self._quat, 2)
        elif self.stage == "retreat" and done:
            # Wait for the let-go object to come to rest (a can on its side rolls along the box floor for a
            # second or two), as a person would before ending the demo, at most MAX_WAIT_ROWS.
            self.idle += 1
            self.rest_rows = self.rest_rows + 1 if bool(sim.goal().at_rest) else 0
            self.end = (self.idle > 4 and self.rest_rows > REST_ROWS) or self.idle > MAX_WAIT_ROWS
        elif self.stage == "give_up":
            self.idle += 1
            self.end = self.idle > 2
        keys = Keys(np.clip((pos - self.wrist_cmd) / KEY_SPEED, -self.period, self.period), self.end)
        self.wrist_cmd = self.wrist_cmd + KEY_SPEED * keys.held
        channels = self._channels()
        imu = quat_mul(quat, quat_conj(np.asarray(HAND_REST_QUAT)))
        return GloveFrame(int(round(k * self.period * 1000)), self.cal.raw_for(channels), imu), keys

    def _channels(self) -> np.ndarray:
        ch = np.zeros(N_CHANNELS)
        for f, cols in enumerate(FINGER_CHANNELS):
            ch[list(cols)] = self.close[list(cols)] * self.closure[f]
        ch[12] = self.close[12] * float(self.closure[1:].mean())
        return ch

    def _close_fingers(self, k: int, felt: np.ndarray) -> None:
        cfg = self.cfg
        for f in range(5):
            if self.stopped[f]:
                continue
            if cfg.haptic:
                if felt[f] > 0 and self.felt_since[f] < 0:
                    self.felt_since[f] = k
                if self.felt_since[f] >= 0 and k - self.felt_since[f] >= self.lag[f]:
                    self.closure[f] += cfg.squeeze
                    self.stopped[f] = True
                    continue
                limit = 1.0
            else:
                limit = self.nohap_target
            self.closure[f] = min(limit, self.closure[f] + cfg.close_rate)
            if self.closure[f] >= limit:
                self.stopped[f] = True

    def _thumb_felt_nothing(self) -> bool:
        return bool(self.stopped[0] and self.felt_since[0] < 0)

    def _object_lifted(self, sim: CpuSim) -> bool:
        return bool(sim.object_pose()[0][2] > self.scene.task.object_pos[2] + 0.03)

    def _retry_or_give_up(self, sim: CpuSim) -> None:
        if self.retries_left <= 0 or bool(sim.state.held):
            self.stage = "give_up"
            self.closure[:] = 0.0
            return
        self.retries_left -= 1
        # Open, back off, look again: aim at the object where it is now (it may have been pushed).
        self.closure[:] = self.cfg.preshape
        self.stopped[:] = False
        self.felt_since[:] = -1
        op, oq = sim.object_pose()
        plan = plan_grasp_and_place(self.scene, op, oq, ScriptConfig(place=False))
        ends = {ph: c for c, ph in zip(plan.commands, plan.phases)}
        self.grasp_pos = np.asarray(ends["descend"].wrist_pos) + self.rng.normal(0.0, 0.002, 3)
        self.segments.clear()
        self._seg_k = 0
        self._go(self._pos + np.array([0.0, 0.0, 0.05]), self._quat)
        self._go(self.grasp_pos, self.grasp_quat)
        self.stage = "reach"

    def _plan_lift(self) -> None:
        self.segments.clear()
        self._seg_k = 0
        self._go(self._pos + np.array([0.0, 0.0, self.scene.task.grasp.lift_height]), self._quat)

    def _plan_place(self, sim: CpuSim) -> None:
        """Where the wrist must go to put the object's goal centre on the goal, from what is seen now."""
        task = self.scene.task
        hp, hq = sim.hand_pose()
        op, oq = sim.object_pose()
        rel_p, rel_q = quat_rotate(quat_conj(hq), op - hp), quat_mul(quat_conj(hq), oq)
        goal_q = quat_mul(np.asarray(task.grasp.place_rotation), np.asarray(oq))
        goal_q = quat_normalize(goal_q)
        goal_o = goal_origin(task, goal_q)
        w_q = quat_mul(goal_q, quat_conj(rel_q))
        w_p = goal_o + np.array([0.0, 0.0, 0.012]) - quat_rotate(w_q, rel_p)
        up = np.array([0.0, 0.0, task.grasp.approach_height])
        self.segments.clear()
        self._seg_k = 0
        self._go(w_p + up, w_q)
        self._go(w_p, w_q, 2)


def demo_spawns(scene: Scene, n: int, seed: int, yaw_deg: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """n spawns from the task's distribution, reproducible from the seed."""
    return sample_spawn_np(np.random.default_rng(seed), scene.task, n, yaw_range_deg=yaw_deg)
