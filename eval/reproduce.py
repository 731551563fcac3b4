"""Closed-loop reproductions: the trained reach / manipulation nets drive the hand, B environments at
once in MJX (one jitted program), or one at a time in CPU MuJoCo (the reference, same policy code).

Per control step (the thesis' online loop): both nets predict the next iteration from each env's
window, chosen by its phase; the prediction is unscaled and turned into a world wrist target
through the env's current reference (the object before the grasp, the target's start pose after);
the physics runs 0.2 s with the grasp rules every substep; the measured iteration (the pose the
hand reached, the channels the net asked for, as the thesis fed back) joins the window. At the
grasp the manipulation net's window is built by the configured phase start. At the end the task
predicate gives the outcome.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_scenes.control import Command
from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.mjx_sim import EnvState, MjxSim, SimConsts
from mjx_scenes.scene import Scene
from record.dataset import Dataset
from record.iteration import hand_pose_from_iteration, iteration_from_poses
from train.data import POSE
from train.experiment import TrainedNet, load_trained
from train.models import ModelConfig, build, predict

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class Policy:
    """Both nets and the frames their iterations are expressed in."""

    reach: TrainedNet
    manip: TrainedNet
    convention: str
    phase_start: str
    c_obj: np.ndarray  # Unity model frame of the object (thesis convention), else identity
    c_tgt: np.ndarray
    target_pos: np.ndarray  # the manipulation reference: the target's start pose in the data's frame
    target_quat: np.ndarray


def load_policy(workdir: str, data: str) -> Policy:
    reach, manip = load_trained(workdir, "reach"), load_trained(workdir, "manip")
    ds = Dataset(data)
    frames = ds.manifest.provenance.get("unity_frames") or {}
    thesis = reach.convention == "thesis"
    # the target's start pose (fixed in every demo), read from a held-out demo: a dataset cut down to
    # its test demos (what travels to a GPU machine) still serves
    d0 = ds.load(json.loads((Path(workdir) / "summary.json").read_text())["test_demos"][0])
    return Policy(reach, manip, reach.convention, manip.phase_start,
                  np.asarray(frames.get("object", IDENTITY), float) if thesis else IDENTITY,
                  np.asarray(frames.get("target", IDENTITY), float) if thesis else IDENTITY,
                  d0.target_pos[0].copy(), d0.target_quat[0].copy())


class PolicyArrays(NamedTuple):
    """The numbers of a trained pair, passed to the jitted program as arguments (not baked in as
    constants), so every run of one architecture on one scene shares one compile."""

    reach: Any  # flax params
    manip: Any
    reach_lo: Any
    reach_span: Any
    manip_lo: Any
    manip_span: Any
    c_obj: Any
    c_tgt: Any
    target_pos: Any
    target_quat: Any


def policy_arrays(p: Policy) -> PolicyArrays:
    f = lambda x: np.asarray(x, np.float32)  # noqa: E731
    return PolicyArrays(p.reach.params, p.manip.params, f(p.reach.scaler.lo), f(p.reach.scaler.span),
                        f(p.manip.scaler.lo), f(p.manip.scaler.span), f(p.c_obj), f(p.c_tgt), f(p.target_pos),
                        f(p.target_quat))


def predict_next(cfg: ModelConfig, params: Any, lo: Any, span: Any, win: Any) -> Any:
    """One window (10, 20) -> the next iteration, unscaled (the Scaler's arithmetic, traceable)."""
    x = ((win - lo) / span)[None].astype(jnp.float32)
    return predict(cfg, build(cfg).apply(params, x))[0] * span + lo


def _predict(net: TrainedNet, win: Any) -> Any:
    s = net.scaler
    return predict_next(net.model_cfg, net.params, jnp.asarray(s.lo), jnp.asarray(s.span), win)


def phase_start_window(win: Any, it_reach: Any, it_manip: Any, strategy: str, xp: Any = jnp) -> Any:
    """The manipulation net's first window at the grasp: 9 prefix rows + the first manip iteration."""
    reach_rows = xp.concatenate([win[2:], it_reach[None]], axis=0)  # the last 9 reach iterations
    if strategy == "repeat":
        pre = xp.broadcast_to(it_manip, reach_rows.shape)
    elif strategy == "shifted":
        pre = reach_rows + xp.concatenate([xp.zeros(13), (it_manip - it_reach)[POSE]])
    else:
        pre = reach_rows
    return xp.concatenate([pre, it_manip[None]], axis=0)


class ReproLog(NamedTuple):
    grasped: Any
    released: Any
    phase: Any
    obj_pos: Any
    hand_pos: Any
    qpos: Any  # the whole state per control step: a CPU MuJoCo replay renders it (eval render)


class BatchedReproduction:
    """B reproductions in MJX: `run(arrays, obj_pos, obj_quat, windows)` -> final state, per-step logs and
    the goal check.

    One instance (one compile) per scene, pair of architectures, convention, phase start and horizon;
    the trained numbers come in as `PolicyArrays`."""

    def __init__(self, scene: Scene, reach_cfg: ModelConfig, manip_cfg: ModelConfig, convention: str,
                 phase_start: str, horizon: int, sharding: Any = None):
        if scene.mocap_id < 0:
            raise ValueError("the batched evaluator drives a mocap wrist (SceneConfig(wrist='mocap'))")
        self.scene, self.horizon = scene, horizon
        self.reach_cfg, self.manip_cfg, self.convention, self.phase_start = reach_cfg, manip_cfg, convention, phase_start
        self.sim = MjxSim(scene, sharding)
        m = scene.model
        self.hand_qpos = int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hand_free")])
        # The MJX model and home state are program arguments (MjxSim's SimConsts), not constants baked
        # into the compiled program.
        self.consts = self.sim.consts
        self._jit = jax.jit(jax.vmap(self._run_and_judge, in_axes=(None, None, 0, 0, 0)))
        self._compiled: dict[Any, Any] = {}
        self.compile_s: dict[Any, float] = {}

    def run(self, a: PolicyArrays, obj_pos: Any, obj_quat: Any, win0: Any) -> tuple[EnvState, ReproLog, Any]:
        return self._jit(self.consts, a, obj_pos, obj_quat, win0)

    def execute(self, *args: Any) -> tuple[EnvState, ReproLog, Any]:
        """`run` compiled ahead of time per argument shape and sharding (timed in compile_s), so a
        chunk's wall time is all run time."""
        import time

        key = tuple((x.shape, str(getattr(x, "sharding", None))) for x in args[1:])
        if key not in self._compiled:
            t0 = time.perf_counter()
            self._compiled[key] = self._jit.lower(self.consts, *args).compile()
            self.compile_s[key] = time.perf_counter() - t0
        return self._compiled[key](self.consts, *args)

    def _reset(self, c: SimConsts, a: PolicyArrays, obj_pos: Any, obj_quat: Any, win: Any) -> EnvState:
        env = self.sim._reset(c, obj_pos, obj_quat)
        hp, hq = hand_pose_from_iteration(win[-1], obj_pos, obj_quat, a.c_obj, self.convention, jnp)
        d = env.data
        i = self.hand_qpos
        qpos = d.qpos.at[i:i + 3].set(hp).at[i + 3:i + 7].set(hq)
        d = d.replace(qpos=qpos, mocap_pos=d.mocap_pos.at[self.scene.mocap_id].set(hp),
                      mocap_quat=d.mocap_quat.at[self.scene.mocap_id].set(hq))
        return env._replace(data=d)

    def _run(self, c: SimConsts, a: PolicyArrays, obj_pos: Any, obj_quat: Any, win0: Any) -> tuple[EnvState, ReproLog]:
        s, conv = self.scene, self.convention
        env = self._reset(c, a, obj_pos, obj_quat, win0)

        def step(carry, _):
            env, win, phase = carry
            d = env.data
            o_pos, o_quat = d.qpos[s.object_qpos[:3]], d.qpos[s.object_qpos[3:]]
            it = jnp.where(phase, predict_next(self.manip_cfg, a.manip, a.manip_lo, a.manip_span, win),
                           predict_next(self.reach_cfg, a.reach, a.reach_lo, a.reach_span, win))
            ref_pos = jnp.where(phase, a.target_pos, o_pos)
            ref_quat = jnp.where(phase, a.target_quat, o_quat)
            c_ref = jnp.where(phase, a.c_tgt, a.c_obj)
            hp, hq = hand_pose_from_iteration(it, ref_pos, ref_quat, c_ref, conv, jnp)
            env, log = self.sim._control_step(c, env, Command(hp, hq, it[:13]))
            switch = log.grasped & ~phase
            o_pos, o_quat = log.obj_pos, log.obj_quat
            it_r = iteration_from_poses(it[:13], log.hand_pos, log.hand_quat, o_pos, o_quat, a.c_obj, conv, jnp)
            it_m = iteration_from_poses(it[:13], log.hand_pos, log.hand_quat, a.target_pos, a.target_quat, a.c_tgt,
                                        conv, jnp)
            new_phase = phase | switch
            normal = jnp.concatenate([win[1:], jnp.where(new_phase, it_m, it_r)[None]], axis=0)
            # The window stays float32 (the nets' input, as in the CPU reference) when physics is float64.
            win = jnp.where(switch, phase_start_window(win, it_r, it_m, self.phase_start), normal).astype(win.dtype)
            return (env, win, new_phase), ReproLog(log.grasped, log.released, new_phase, o_pos, log.hand_pos,
                                                   env.data.qpos)

        (env, _, _), logs = jax.lax.scan(step, (env, win0.astype(jnp.float32), jnp.asarray(False)), None,
                                         length=self.horizon)
        return env, logs

    def _run_and_judge(self, c: SimConsts, a: PolicyArrays, obj_pos: Any, obj_quat: Any,
                       win0: Any) -> tuple[EnvState, ReproLog, Any]:
        """The reproduction and the task predicate at its end, one program."""
        env, logs = self._run(c, a, obj_pos, obj_quat, win0)
        return env, logs, self.sim._goal(env)


def cpu_reproduction(sim: CpuSim, policy: Policy, obj_pos: np.ndarray, obj_quat: np.ndarray, win0: np.ndarray,
                     horizon: int, predict: dict[str, Any]) -> dict[str, Any]:
    """One reproduction in CPU MuJoCo with the same policy arithmetic (the reference evaluator)."""
    p, s = policy, sim.scene
    sim.reset(obj_pos, obj_quat)
    m, d = sim.model, sim.data
    a = int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hand_free")])
    hp, hq = hand_pose_from_iteration(win0[-1], obj_pos, obj_quat, p.c_obj, p.convention)
    d.qpos[a:a + 3], d.qpos[a + 3:a + 7] = hp, hq
    d.mocap_pos[s.mocap_id], d.mocap_quat[s.mocap_id] = hp, hq
    mujoco.mj_forward(m, d)
    win, phase = win0.astype(np.float32), False
    grasp_step = release_step = -1
    for k in range(horizon):
        o_pos, o_quat = sim.object_pose()
        it = np.asarray(predict["manip" if phase else "reach"](jnp.asarray(win)), dtype=np.float64)
        ref = (p.target_pos, p.target_quat, p.c_tgt) if phase else (o_pos, o_quat, p.c_obj)
        hp, hq = hand_pose_from_iteration(it, *ref, p.convention)
        rep = sim.control_step(Command(hp, hq, it[:13]))
        hp, hq = sim.hand_pose()
        o_pos, o_quat = sim.object_pose()
        it_r = iteration_from_poses(it[:13], hp, hq, o_pos, o_quat, p.c_obj, p.convention)
        it_m = iteration_from_poses(it[:13], hp, hq, p.target_pos, p.target_quat, p.c_tgt, p.convention)
        switch = rep.grasped and not phase
        if rep.grasped and grasp_step < 0:
            grasp_step = k
        if rep.released and release_step < 0:
            release_step = k
        if switch:
            win = phase_start_window(win, it_r, it_m, p.phase_start, np).astype(np.float32)
            phase = True
        else:
            win = np.concatenate([win[1:], (it_m if phase else it_r)[None]]).astype(np.float32)
        if rep.numerical_failure:
            break
    g = sim.goal()
    return dict(grasp_step=grasp_step, release_step=release_step, goal=g, numerical=sim.numerical_failure)

