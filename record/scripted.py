"""Scripted grasp-and-lift (and place) through the same command interface a glove uses.

A plan is a list of 5 Hz `Command`s (wrist pose + 13 channels) computed open loop from
the spawn pose alone, so the very same commands can be replayed in CPU MuJoCo and in
MJX (the parity test, the benchmarks). The scripted demonstrator (record/synth.py) plans
its grasp with `plan_grasp_and_place` and adds what a person does on top.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from mjx_scenes.control import Command
from mjx_scenes.cpu_sim import CpuSim, home_command
from mjx_scenes.frames import quat_conj, quat_mul, quat_normalize, quat_rotate
from mjx_scenes.hands import FINGERS, N_CHANNELS, joint_targets, recorded_channels
from mjx_scenes.rules import first_step
from mjx_scenes.scene import Scene
from mjx_scenes.success import goal_origin


@dataclass(frozen=True)
class ScriptConfig:
    speed: float = 0.25  # m/s of wrist translation (the thesis' keyboard moved at 0.1 m/s)
    turn_rate_deg: float = 120.0  # deg/s of wrist rotation
    close_steps: int = 5  # control steps to ramp the fingers closed
    open_steps: int = 1  # control steps to open at the goal: at once, as a person lets go
    settle_steps: int = 3
    place: bool = True  # carry to the target and release; False = grasp-and-lift only
    lift_success_height: float = 0.08  # lifted = object origin this much above its spawn, held


@dataclass(frozen=True)
class Plan:
    commands: list[Command]
    phases: list[str]  # one label per command


@functools.lru_cache(maxsize=256)
def pinch_center(scene: Scene, closure_channels: tuple[float, ...], width: float) -> tuple[np.ndarray, float]:
    """Hand-frame midpoint of thumb and index tips at the closure where their gap is `width`.

    Found by forward kinematics of the hand alone, so it adapts to every hand model; cached,
    since every plan of a scene asks the same question.
    """
    m = scene.model
    d = mujoco.MjData(m)
    thumb, index = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{f}_tip") for f in FINGERS[:2])
    best = (np.inf, np.zeros(3), 0.0)
    for s in np.linspace(0.0, 1.0, 41):
        d.qpos[scene.finger_qpos] = joint_targets(np.asarray(closure_channels) * s, scene.cmap)
        mujoco.mj_kinematics(m, d)
        hp, hq = d.xpos[scene.hand_body], d.xquat[scene.hand_body]
        t = quat_rotate(quat_conj(hq), d.site_xpos[thumb] - hp)
        i = quat_rotate(quat_conj(hq), d.site_xpos[index] - hp)
        gap = np.linalg.norm(t - i) - 2 * scene.hand.tip_radius
        err = abs(gap - width)
        if err < best[0]:
            best = (err, 0.5 * (t + i), s)
    return best[1], best[2]


def _segment(a: Command, b: Command, cfg: ScriptConfig, period: float, min_steps: int = 1) -> list[Command]:
    dist = float(np.linalg.norm(np.asarray(b.wrist_pos) - np.asarray(a.wrist_pos)))
    dot = abs(float(np.dot(a.wrist_quat, b.wrist_quat)))
    angle = np.degrees(2 * np.arccos(min(1.0, dot)))
    n = max(min_steps, int(np.ceil(dist / (cfg.speed * period))), int(np.ceil(angle / (cfg.turn_rate_deg * period))))
    qb = np.asarray(b.wrist_quat) * (1.0 if np.dot(a.wrist_quat, b.wrist_quat) >= 0 else -1.0)
    out = []
    for k in range(1, n + 1):
        s = k / n
        out.append(
            Command(
                (1 - s) * np.asarray(a.wrist_pos) + s * np.asarray(b.wrist_pos),
                quat_normalize((1 - s) * np.asarray(a.wrist_quat) + s * qb),
                (1 - s) * np.asarray(a.channels) + s * np.asarray(b.channels),
            )
        )
    return out


def plan_grasp_and_place(
    scene: Scene, obj_pos: np.ndarray, obj_quat: np.ndarray, cfg: ScriptConfig = ScriptConfig()
) -> Plan:
    """The open-loop command sequence for one spawn."""
    task, g = scene.task, scene.task.grasp
    q_yaw = quat_mul(np.asarray(obj_quat), quat_conj(np.asarray(task.object_quat)))
    wrist_quat = quat_mul(q_yaw, np.asarray(g.wrist_quat))
    close = recorded_channels(scene.hand, np.asarray(g.close, dtype=float))  # as the hand reads them (Vizzy: T, I, M)
    center, _ = pinch_center(scene, tuple(close), g.width + g.margin)
    point = np.asarray(obj_pos) + quat_rotate(np.asarray(obj_quat), np.asarray(g.point))
    wrist_grasp = point - quat_rotate(wrist_quat, center)
    up = np.array([0.0, 0.0, 1.0])
    open_ch = np.zeros(N_CHANNELS)

    cmds: list[Command] = []
    phases: list[str] = []

    def go(target: Command, phase: str, min_steps: int = 1) -> None:
        seg = _segment(cmds[-1], target, cfg, scene.config.control_period, min_steps)
        cmds.extend(seg)
        phases.extend([phase] * len(seg))

    cmds.append(home_command(scene))
    phases.append("start")
    go(Command(wrist_grasp + g.approach_height * up, wrist_quat, open_ch), "approach")
    go(Command(wrist_grasp, wrist_quat, open_ch), "descend")
    go(Command(wrist_grasp, wrist_quat, close), "close", cfg.close_steps)
    go(Command(wrist_grasp, wrist_quat, close), "close", cfg.settle_steps)
    lifted = Command(wrist_grasp + g.lift_height * up, wrist_quat, close)
    go(lifted, "lift")
    if cfg.place:
        # Object pose in the hand at the planned grasp -> wrist pose that puts the object on the goal.
        rel_pos = quat_rotate(quat_conj(wrist_quat), np.asarray(obj_pos) - wrist_grasp)
        rel_quat = quat_mul(quat_conj(wrist_quat), np.asarray(obj_quat))
        goal_quat = quat_mul(np.asarray(g.place_rotation), np.asarray(obj_quat))
        goal_pos = goal_origin(task, goal_quat)
        w_quat = quat_mul(goal_quat, quat_conj(rel_quat))
        w_pos = goal_pos + 0.01 * up - quat_rotate(w_quat, rel_pos)
        go(Command(w_pos + g.approach_height * up, w_quat, close), "carry")
        go(Command(w_pos, w_quat, close), "lower")
        go(Command(w_pos, w_quat, open_ch), "release", cfg.open_steps)
        go(Command(w_pos, w_quat, open_ch), "release", cfg.settle_steps)
        go(Command(w_pos + 0.08 * up, w_quat, open_ch), "retreat")
        go(Command(w_pos + 0.08 * up, w_quat, open_ch), "settle", 2 * cfg.settle_steps)
    return Plan(cmds, phases)


@dataclass
class ScriptResult:
    task: str
    hand: str
    grasped: bool
    grasp_step: int  # control step of the grasp, -1 if none
    lifted: bool
    released: bool
    release_step: int
    success: bool  # the task's goal predicate at the end (place runs only)
    fell_off: bool
    position_error: float
    tilt_deg: float
    fingers_at_grasp: list[str]
    numerical_failure: bool
    steps: int


def run_plan(
    sim: CpuSim, plan: Plan, cfg: ScriptConfig = ScriptConfig(), on_step: Callable[[int, str], None] | None = None
) -> ScriptResult:
    """Execute a plan in CPU MuJoCo and summarise what the rules and the goal said.

    on_step(k, phase) is called after each control step (e.g. to take a picture).
    """
    spawn_pos, _ = sim.object_pose()
    grasped, released = [], []
    lifted = False
    fingers: list[str] = []
    for k, (cmd, phase) in enumerate(zip(plan.commands, plan.phases)):
        rep = sim.control_step(cmd)
        if rep.grasped:  # fires once (no re-grasp)
            fingers = [f for f, t in zip(FINGERS, sim.state.frozen) if t]
        grasped.append(rep.grasped)
        released.append(rep.released)
        if on_step is not None:
            on_step(k, phase)
        if phase == "lift" and bool(sim.state.held):
            lifted |= bool(sim.object_pose()[0][2] - spawn_pos[2] >= cfg.lift_success_height)
        if rep.numerical_failure:
            break
    goal = sim.goal()
    grasp_step, release_step = first_step(grasped), first_step(released)
    return ScriptResult(
        task=sim.scene.task.name,
        hand=sim.scene.hand.name,
        grasped=grasp_step >= 0,
        grasp_step=grasp_step,
        lifted=lifted,
        released=release_step >= 0,
        release_step=release_step,
        success=bool(goal.success) and cfg.place,
        fell_off=bool(goal.fell_off),
        position_error=float(goal.position_error),
        tilt_deg=float(goal.tilt_deg),
        fingers_at_grasp=fingers,
        numerical_failure=sim.numerical_failure,
        steps=len(plan.commands),
    )
