"""Closed-loop reproductions: the trained reach / manipulation nets drive the hand, B environments at
once in MJX (one jitted program), or one at a time in CPU MuJoCo (the reference, same policy code).

Per control step the policy (`eval.policies`: a function the evaluator takes, the thesis' loop or
the grounded default) turns what the env measured into a command (wrist pose, 13 channels); the
physics runs 0.2 s with the grasp rules every substep; the measurements go back to the policy. At
the end the task predicate gives the outcome.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_scenes.control import Command
from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.frames import IDENTITY_QUAT
from mjx_scenes.mjx_sim import EnvState, MjxSim, SimConsts, swap_batch_time
from mjx_scenes.rules import first_step
from mjx_scenes.scene import Scene
from record.dataset import Dataset
from record.iteration import CHANNELS, hand_pose_from_iteration
from train.data import fingerprint, keyposes
from train.experiment import TrainedNet, load_trained

from .policies import Observation, PolicyFn, default_policy, make_policy, net_output


# The per-env end results every evaluator backend returns (eval.run's batched MJX, eval.cpu_backend's CPU
# MuJoCo), in one place so the two backends' records cannot drift apart.
ENV_RESULT_FIELDS = (
    "grasp_step",
    "release_step",
    "success",
    "position_error",
    "tilt_deg",
    "touching_target",
    "fell_off",
    "numerical",
)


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
    loop: PolicyFn  # the closed-loop policy function over these nets (eval.policies)


def load_policy(
    workdir: str,
    data: str,
    loop: str | None = None,
    threshold: float = 0.5,
    temporal_ensemble: bool = False,
    latch: tuple[bool, bool] = (False, False),
    keypose: tuple[float, float, float] | None = None,
    keypose_imported: bool = False,
) -> Policy:
    """loop: "grounded" or "thesis"; None takes the grounded loop where the manip net has a release
    head, else the thesis' loop. temporal_ensemble: chunked nets execute ACT's ensemble of their chunks."""
    reach, manip = load_trained(workdir, "reach"), load_trained(workdir, "manip")
    ds = Dataset(data)
    reach, manip = with_keyposes(workdir, ds, reach, manip)
    if not keypose_imported:  # another VE's grasp poses: no servo unless asked (train.data.Keypose.imported)
        reach, manip = (
            replace(n, keypose=None) if n.keypose is not None and n.keypose.imported else n for n in (reach, manip)
        )
    frames = ds.manifest.provenance.get("unity_frames") or {}
    thesis = reach.convention == "thesis"
    # the target's start pose (fixed in every demo), read from a held-out demo: a dataset cut down to
    # its test demos (what travels to a GPU machine) still serves
    d0 = ds.load(json.loads((Path(workdir) / "summary.json").read_text())["test_demos"][0])
    fn = make_policy(
        loop or default_policy(manip.model_cfg),
        reach.model_cfg,
        manip.model_cfg,
        reach.convention,
        manip.phase_start,
        manip.manip_frame,
        threshold,
        temporal_ensemble,
        latch,
        keypose,
    )
    ident = np.asarray(IDENTITY_QUAT)
    return Policy(
        reach,
        manip,
        reach.convention,
        manip.phase_start,
        np.asarray(frames.get("object", ident), float) if thesis else ident,
        np.asarray(frames.get("target", ident), float) if thesis else ident,
        d0.target_pos[0].copy(),
        d0.target_quat[0].copy(),
        fn,
    )


NO_KEYPOSE = np.concatenate([np.zeros(3), IDENTITY_QUAT]).astype(np.float32)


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
    reach_step: Any  # residual nets' step scale (ones for nets that predict the iteration itself)
    manip_step: Any
    grip: Any  # (13,) the channels a decided closing closes to (the training demos' median grip)
    # (7,) the grasp keypose in the object's frame (train.data.keyposes): position, quaternion; the
    # release keypose in the target's; (2,) 1.0 where a net has one (reach, manip), else 0.0: no servo
    reach_key: Any = NO_KEYPOSE
    manip_key: Any = NO_KEYPOSE
    key_on: Any = np.zeros(2, np.float32)


def policy_arrays(p: Policy) -> PolicyArrays:
    f = lambda x: np.asarray(x, np.float32)  # noqa: E731
    return PolicyArrays(
        p.reach.params,
        p.manip.params,
        f(p.reach.scaler.lo),
        f(p.reach.scaler.span),
        f(p.manip.scaler.lo),
        f(p.manip.scaler.span),
        f(p.c_obj),
        f(p.c_tgt),
        f(p.target_pos),
        f(p.target_quat),
        f(_step(p.reach)),
        f(_step(p.manip)),
        f(p.reach.grip if p.reach.grip is not None else p.reach.scaler.hi[CHANNELS]),
        f(_key(p.reach)),
        f(_key(p.manip)),
        f([p.reach.keypose is not None, p.manip.keypose is not None]),
    )


def _key(net: TrainedNet) -> np.ndarray:
    k = net.keypose
    return NO_KEYPOSE if k is None else np.concatenate([k.pos, k.quat])


def with_keyposes(workdir: str, ds: Dataset, reach: TrainedNet, manip: TrainedNet) -> tuple[TrainedNet, TrainedNet]:
    """A run trained before its nets stored their keyposes: computed here from its training demos,
    where the dataset still holds them (a dataset cut down to its test demos leaves them None: no servo).
    Keyposes stored before `Keypose.imported` existed read as this VE's: on the imported dataset the run
    was trained on they are marked imported here (a human set's run of that time was servoed by default)."""
    trained_on = json.loads((Path(workdir) / "model_reach.json").read_text()).get("data_fingerprint")
    same_data = trained_on == fingerprint(ds.path)
    if same_data and ds.manifest.imported:
        reach, manip = (
            replace(n, keypose=replace(n.keypose, imported=True)) if n.keypose is not None else n
            for n in (reach, manip)
        )
    if reach.keypose is not None and manip.keypose is not None:
        return reach, manip
    names = json.loads((Path(workdir) / "summary.json").read_text()).get("train_demos") or []
    if not names or not set(names) <= {e["name"] for e in ds.manifest.demos} or not same_data:
        return reach, manip  # not the dataset it was trained on (synthetic demo names repeat): no servo
    keys = keyposes(ds.path, names, manip.manip_frame)
    return (
        replace(reach, keypose=reach.keypose or keys["reach"]),
        replace(manip, keypose=manip.keypose or keys["manip"]),
    )


def _step(net: TrainedNet) -> np.ndarray:
    return np.ones(len(net.scaler.lo)) if net.step_scale is None else net.step_scale


def predict_next(net: TrainedNet, win: Any) -> Any:
    """One window (10, 20) -> the next iteration of a trained net, unscaled (teacher-forced checks)."""
    sc = net.scaler
    return net_output(
        net.model_cfg, net.params, jnp.asarray(sc.lo), jnp.asarray(sc.span), jnp.asarray(_step(net)), win
    )[0]


class ReproLog(NamedTuple):
    grasped: Any
    released: Any
    phase: Any
    obj_pos: Any
    hand_pos: Any
    qpos: Any  # the whole state per control step: a CPU MuJoCo replay renders it (eval render)


def start_observation(
    hand_pos: Any, hand_quat: Any, obj_pos: Any, obj_quat: Any, win0: Any, xp: Any = jnp
) -> Observation:
    f = xp.asarray(False)
    return Observation(hand_pos, hand_quat, obj_pos, obj_quat, f, f, xp.zeros(5, bool), win0[-1, CHANNELS])


def _f32(tree: Any) -> Any:
    """The policy sees float32 (the nets' input), also when the physics runs in float64."""
    return jax.tree.map(lambda x: x.astype(jnp.float32) if x.dtype.kind == "f" else x, tree)


class BatchedReproduction:
    """B reproductions in MJX: `run(arrays, obj_pos, obj_quat, windows)` -> final state, per-step logs and
    the goal check.

    One instance (one compile) per scene, policy (its family, architectures, convention, phase start)
    and horizon; the trained numbers come in as `PolicyArrays`."""

    def __init__(self, scene: Scene, policy: PolicyFn, horizon: int, sharding: Any = None):
        if scene.mocap_id < 0:
            raise ValueError("the batched evaluator drives a mocap wrist (SceneConfig(wrist='mocap'))")
        self.scene, self.horizon, self.policy = scene, horizon, policy
        self.sim = MjxSim(scene, sharding)
        # The MJX model and home state are program arguments (MjxSim's SimConsts), not constants baked
        # into the compiled program.
        self.consts = self.sim.consts
        self._jit = jax.jit(self._run_and_judge)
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

    def _reset(
        self, c: SimConsts, a: PolicyArrays, obj_pos: Any, obj_quat: Any, win: Any
    ) -> tuple[EnvState, Observation]:
        env = self.sim.reset_env(c, obj_pos, obj_quat)
        hp, hq = hand_pose_from_iteration(win[-1], obj_pos, obj_quat, a.c_obj, self.policy.convention, jnp)
        d = env.data
        qpos = d.qpos.at[self.scene.hand_qpos].set(jnp.concatenate([hp, hq]))
        d = d.replace(
            qpos=qpos,
            mocap_pos=d.mocap_pos.at[self.scene.mocap_id].set(hp),
            mocap_quat=d.mocap_quat.at[self.scene.mocap_id].set(hq),
        )
        return env._replace(data=d), start_observation(hp, hq, obj_pos, obj_quat, win)

    def _run(self, c: SimConsts, a: PolicyArrays, obj_pos: Any, obj_quat: Any, win0: Any) -> tuple[EnvState, ReproLog]:
        """B reproductions (leading env axis on the spawns and windows): a scan over control steps of the
        policy and the physics vmapped over the envs (MjxSim.step_batch says why the vmap is inside)."""
        env, obs = jax.vmap(self._reset, in_axes=(None, None, 0, 0, 0))(c, a, obj_pos, obj_quat, win0)
        pol = self.policy
        act = jax.vmap(pol.act, in_axes=(None, 0, 0))

        def step(carry, _):
            env, pc, obs, phase = carry
            cmd, pc = act(a, pc, obs)
            env, log = self.sim.step_batch(c, env, cmd)
            obs = _f32(
                Observation(
                    log.hand_pos,
                    log.hand_quat,
                    log.obj_pos,
                    log.obj_quat,
                    log.grasped,
                    log.held,
                    log.touch,
                    cmd.channels,
                )
            )
            phase = phase | log.grasped
            return (env, pc, obs, phase), ReproLog(
                log.grasped, log.released, phase, log.obj_pos, log.hand_pos, env.data.qpos
            )

        pc0 = jax.vmap(pol.init, in_axes=(None, 0))(a, win0)
        carry0 = (env, pc0, _f32(obs), jnp.zeros_like(env.numerical_failure))
        (env, _, _, _), logs = jax.lax.scan(step, carry0, None, length=self.horizon)
        return env, swap_batch_time(logs)

    def _run_and_judge(
        self, c: SimConsts, a: PolicyArrays, obj_pos: Any, obj_quat: Any, win0: Any
    ) -> tuple[EnvState, ReproLog, Any]:
        """The reproductions and the task predicate at their end, one program."""
        env, logs = self._run(c, a, obj_pos, obj_quat, win0)
        return env, logs, jax.vmap(self.sim.goal_env)(env)


def cpu_policy_step(policy: Policy) -> Any:
    """The policy's `act`, jitted for one env (the CPU reference's policy: the very same function)."""
    return jax.jit(policy.loop.act)


def cpu_start(
    sim: CpuSim, policy: Policy, arrays: PolicyArrays, obj_pos: np.ndarray, obj_quat: np.ndarray, win0: np.ndarray
) -> tuple[Observation, Any]:
    """A CPU MuJoCo env at its spawn with the hand where the start window's last row puts it, and the
    policy's first observation and carry."""
    s = sim.scene
    sim.reset(obj_pos, obj_quat)
    m, d = sim.model, sim.data
    hp, hq = hand_pose_from_iteration(win0[-1], obj_pos, obj_quat, policy.c_obj, policy.convention)
    d.qpos[s.hand_qpos] = np.concatenate([hp, hq])
    d.mocap_pos[s.mocap_id], d.mocap_quat[s.mocap_id] = hp, hq
    mujoco.mj_forward(m, d)
    obs = start_observation(_np32(hp), _np32(hq), _np32(obj_pos), _np32(obj_quat), _np32(win0), np)
    return obs, policy.loop.init(arrays, jnp.asarray(win0, jnp.float32))


def cpu_step(
    sim: CpuSim, act: Any, arrays: PolicyArrays, carry: Any, obs: Observation
) -> tuple[Any, Any, Any, Observation]:
    """One control step of the policy in CPU MuJoCo: (command, step report, carry, next observation)."""
    cmd, carry = act(arrays, carry, obs)
    cmd = Command(*(np.asarray(x, np.float64) for x in cmd))
    rep = sim.control_step(cmd)
    hp, hq = sim.hand_pose()
    o_pos, o_quat = sim.object_pose()
    obs = Observation(
        _np32(hp),
        _np32(hq),
        _np32(o_pos),
        _np32(o_quat),
        np.bool_(rep.grasped),
        np.bool_(sim.state.held),
        np.asarray(rep.touch, bool),
        _np32(cmd.channels),
    )
    return cmd, rep, carry, obs


def _np32(x: Any) -> np.ndarray:
    return np.asarray(x, np.float32)


def cpu_reproduction(
    sim: CpuSim,
    policy: Policy,
    obj_pos: np.ndarray,
    obj_quat: np.ndarray,
    win0: np.ndarray,
    horizon: int,
    act: Any,
    arrays: PolicyArrays | None = None,
    on_step: Callable[[Any, Any], None] | None = None,
) -> dict[str, Any]:
    """One reproduction in CPU MuJoCo with the same policy function (the reference evaluator, the CPU
    backend and DAgger's rollouts); act: `cpu_policy_step(policy)` (jitted once, reused);
    on_step(carry, report) after each control step (to log states or the policy's windows)."""
    a = policy_arrays(policy) if arrays is None else arrays
    obs, carry = cpu_start(sim, policy, a, obj_pos, obj_quat, win0)
    grasped, released = [], []
    for _ in range(horizon):
        _, rep, carry, obs = cpu_step(sim, act, a, carry, obs)
        grasped.append(rep.grasped)
        released.append(rep.released)
        if on_step is not None:
            on_step(carry, rep)
        if rep.numerical_failure:
            break
    g = sim.goal()
    return dict(
        grasp_step=first_step(grasped),
        release_step=first_step(released),
        goal=g,
        numerical=sim.numerical_failure,
        snap=sim.grasp_snap,
    )
