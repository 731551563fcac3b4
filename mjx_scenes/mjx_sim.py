"""B environments in MJX, driven by `Command`s through the shared rules (jax.numpy).

`MjxSim` owns one jitted program per scene: a `lax.scan` over control steps of a scan
over substeps of the substep vmapped over environments. Each env's grasp weld pose lives in its own
rule state and is written into its own copy of `eq_data` inside the vmap, so switching
the weld needs no recompile. An env whose state turns non-finite is frozen and flagged
("numerical"), so it cannot poison the batch.
"""

from __future__ import annotations

import contextlib
import sys
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

with contextlib.redirect_stdout(sys.stderr):  # mujoco-mjx prints its optional-backend probes on stdout,
    from mujoco import mjx  # which would break every command's --json output

from .control import (
    Command,
    glove_targets,
    hand_geom_margin,
    object_touches_target,
    period_waypoint,
    rules_step,
    tips_in_object_frame,
    wrist_joint_targets,
    wrist_rate_limited,
)
from .rules import GraspState, carried_pose, initial_grasp_state
from .scene import Scene
from .success import GoalCheck, check_goal


class ContactSnap(NamedTuple):
    """The contacts the grasp rule saw when the grasp fired (world frame), with the object's centre of
    mass and orientation then: what grasp-quality measures need. valid is False until a grasp."""

    pos: Any  # (S, 3)
    normal: Any  # (S, 3), from geom[0] to geom[1]
    geom: Any  # (S, 2)
    dist: Any  # (S,)
    com: Any  # (3,)
    rot: Any  # (3, 3)
    valid: Any  # bool


class EnvState(NamedTuple):
    data: Any  # mjx.Data
    grasp: GraspState
    numerical_failure: Any  # bool
    snap: ContactSnap


def _contact(d: Any) -> Any:
    """mjx.Data's contact slots. MJX keeps them in the backend's part, `Data._impl` (its public
    `Data.contact` is deprecated with a warning that names `_impl.contact` as the way to read them):
    the one place this package reaches in."""
    return d._impl.contact


def contact_slots(scene: Scene) -> int:
    """MJX contact slots the scene allocates (each env carries this many every step)."""
    return int(_contact(mjx.make_data(mjx.put_model(scene.model))).dist.shape[0])


def _snap_of(d: Any, object_body: int, valid: Any) -> ContactSnap:
    c = _contact(d)
    return ContactSnap(
        c.pos, c.frame[:, 0], c.geom, c.dist, d.xipos[object_body], d.ximat[object_body].reshape(3, 3), valid
    )


class StepLog(NamedTuple):
    """Per control step, per env (stacked by the scan)."""

    grasped: Any  # fired during this step
    released: Any
    touch: Any  # (5,) at the last substep
    held: Any
    obj_pos: Any
    obj_quat: Any
    hand_pos: Any
    hand_quat: Any


def swap_batch_time(tree: Any) -> Any:
    """(B, T, ...) leaves <-> (T, B, ...): batched commands into a scan over time, its stacked logs out."""
    return jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), tree)


def _contacts(d: Any) -> tuple[Any, Any]:
    c = _contact(d)
    return c.geom, c.dist


class SimConsts(NamedTuple):
    """What the pure functions read besides the env state: the MJX model and the home state. Passed
    as program arguments (not closed over), so they are not baked into the compiled program as
    constants and a caller can place them (e.g. replicated over a device mesh)."""

    model: Any  # mjx.Model
    home: Any  # mjx.Data at the home keyframe


class MjxSim:
    """Batched MJX twin of `CpuSim` for one scene.

    `reset_env`, `_substep` and `goal_env` are pure per-env functions of (`SimConsts`, state, inputs);
    `step_batch` and `rollout_batch` run B envs (the vmap inside their scans); a caller that builds its own
    program (eval's batched reproduction) composes them; `reset` / `rollout` / `goal` are the jitted forms
    over this instance's `consts`."""

    def __init__(self, scene: Scene, sharding: Any = None):
        """sharding: where the model and home state live (e.g. replicated over this process's device
        mesh when the env batch is split over several devices); default this process's first device."""
        self.scene = scene
        # The home state is computed once on the CPU (no forward pass to compile); a reset only
        # moves the object, and the first physics step recomputes everything from qpos.
        d = mujoco.MjData(scene.model)
        mujoco.mj_resetDataKeyframe(scene.model, d, scene.home_key)
        mujoco.mj_forward(scene.model, d)
        local = jax.local_devices()[0]  # this process's own device (jax.devices()[0] may be another host's)
        consts = SimConsts(mjx.put_model(scene.model, device=local), mjx.put_data(scene.model, d, device=local))
        self.consts = consts if sharding is None else jax.device_put(consts, sharding)
        self._reset_b = jax.jit(jax.vmap(self.reset_env, in_axes=(None, 0, 0)))
        self._rollout_b = jax.jit(self.rollout_batch)
        self.goal = jax.jit(jax.vmap(self.goal_env))

    def reset(self, obj_pos: Any, obj_quat: Any) -> EnvState:
        """(B, 3), (B, 4) object spawns -> B envs at the home state."""
        return self._reset_b(self.consts, obj_pos, obj_quat)

    def rollout(self, env: EnvState, commands: Command) -> tuple[EnvState, StepLog]:
        """B envs driven by (B, T, ...) commands -> the final envs and (B, T, ...) logs."""
        return self._rollout_b(self.consts, env, commands)

    # --- pure per-env functions (vmapped above) ---------------------------------

    def reset_env(self, c: SimConsts, obj_pos: Any, obj_quat: Any) -> EnvState:
        """One env at the home state with the object at (obj_pos, obj_quat)."""
        s = self.scene
        qpos = c.home.qpos.at[s.object_qpos[:3]].set(obj_pos).at[s.object_qpos[3:]].set(obj_quat)
        d = c.home.replace(qpos=qpos)
        return EnvState(
            d,
            initial_grasp_state(len(s.finger_actuators), jnp),
            jnp.asarray(False),
            _snap_of(d, s.object_body, jnp.asarray(False)),
        )

    def _substep(self, c: SimConsts, env: EnvState, command: Command, targets: Any) -> tuple[EnvState, Any]:
        s, d = self.scene, env.data
        geom, dist = _contacts(d)
        hand_pose = (d.xpos[s.hand_body], d.xquat[s.hand_body])
        obj_pose = (d.qpos[s.object_qpos[:3]], d.qpos[s.object_qpos[3:]])
        tips = tips_in_object_frame(s, d.geom_xpos, d.xpos, d.xmat, jnp) if s.config.touch_distance > 0 else None
        grasp, finger_targets, events = rules_step(
            s, env.grasp, command, targets, geom, dist, hand_pose, obj_pose, d.qpos[s.finger_qpos], jnp, tips
        )
        ctrl = d.ctrl.at[s.finger_actuators].set(finger_targets)
        if s.mocap_id >= 0:
            d = d.replace(
                mocap_pos=d.mocap_pos.at[s.mocap_id].set(command.wrist_pos),
                mocap_quat=d.mocap_quat.at[s.mocap_id].set(command.wrist_quat),
            )
        else:
            ctrl = ctrl.at[s.wrist_actuators].set(wrist_joint_targets(command, d.qpos[s.wrist_qpos[3:]], jnp))
        first = events.grasped & ~env.snap.valid
        snap = jax.tree.map(
            lambda new, old: jnp.where(first, new, old), _snap_of(d, s.object_body, jnp.asarray(True)), env.snap
        )
        weld_on = grasp.held & (s.config.carry != "kinematic")
        d = d.replace(ctrl=ctrl, eq_active=d.eq_active.at[s.grasp_weld].set(weld_on))
        m = c.model.replace(
            eq_data=c.model.eq_data.at[s.grasp_weld, 3:10].set(grasp.weld_relpose),
            geom_margin=hand_geom_margin(s, c.model.geom_margin, grasp, jnp),
        )
        # The cast keeps the carry's types where mjx.step widens (contact indices are int64 under
        # jax_enable_x64, int32 from put_data).
        d_next = jax.tree.map(lambda new, old: new.astype(old.dtype), mjx.step(m, d), d)
        if s.config.carry == "kinematic":  # as CpuSim.substep: the held object rides on the hand, at rest
            q = carried_pose(d_next.xpos[s.hand_body], d_next.xquat[s.hand_body], grasp.weld_relpose, jnp)
            d_next = d_next.replace(
                qpos=jnp.where(grasp.held, d_next.qpos.at[s.object_qpos].set(q.astype(d_next.qpos.dtype)), d_next.qpos),
                qvel=jnp.where(grasp.held, d_next.qvel.at[s.object_qvel].set(0.0), d_next.qvel),
            )
        return EnvState(d_next, grasp, env.numerical_failure, snap), events

    def step_batch(self, c: SimConsts, env: EnvState, command: Command) -> tuple[EnvState, StepLog]:
        """One control step (0.2 s of substeps with the rules) of B envs: `env` and `command` have a leading
        env axis. The substep scan runs over the vmapped `_substep` (a vmap inside the scan, not a scan
        inside a vmap), so jax traces the physics once, batched as it goes, instead of tracing the scan body
        and then batching that trace again (measured on CPU: the parity test's cube rollout traced in 12.5 -> 7.8 s,
        the closed-loop program in 16-17 -> 8 s, the same states to the bit; XLA compile times within run-to-run
        noise)."""
        s = self.scene
        targets = jax.vmap(lambda cm: glove_targets(s, cm, jnp))(command)
        substep = jax.vmap(self._substep, in_axes=(None, 0, 0, 0))
        limited = wrist_rate_limited(s)
        start = (env.data.mocap_pos[:, s.mocap_id], env.data.mocap_quat[:, s.mocap_id]) if limited else None
        waypoint = jax.vmap(lambda p, q, cm, k: period_waypoint(s, p, q, cm, k, jnp), in_axes=(0, 0, 0, None))

        def body(carry, k):
            env, grasped, released = carry
            cmd = waypoint(*start, command, k) if limited else command
            env, ev = substep(c, env, cmd, targets)
            return (env, grasped | ev.grasped, released | ev.released), ev.touch

        none = jnp.zeros_like(env.numerical_failure)
        (out, grasped, released), touch = jax.lax.scan(body, (env, none, none), jnp.arange(s.control_period_steps))
        return jax.vmap(self._end_of_step)(env, out, grasped, released, touch[-1])

    def _end_of_step(
        self, env: EnvState, out: EnvState, grasped: Any, released: Any, touch: Any
    ) -> tuple[EnvState, StepLog]:
        """One env after its control step's substeps: `env` as the step began, `out` after them."""
        # A non-finite env is failed from here on and keeps its state (physics and rules) from the
        # start of this control step; envs are independent under vmap, so it poisons no other. Checked
        # once per control step, not per substep (measured on CPU, B = 32: 0.32 vs 0.35 reproductions/s, no gain).
        finite = jnp.all(jnp.isfinite(out.data.qpos)) & jnp.all(jnp.isfinite(out.data.qvel))
        failed = env.numerical_failure | ~finite
        env = jax.tree.map(lambda new, old: jnp.where(failed, old, new), out, env)._replace(numerical_failure=failed)
        grasped, released = grasped & ~failed, released & ~failed
        s, d = self.scene, env.data
        log = StepLog(
            grasped,
            released,
            touch,
            env.grasp.held,
            d.qpos[s.object_qpos[:3]],
            d.qpos[s.object_qpos[3:]],
            d.xpos[s.hand_body],
            d.xquat[s.hand_body],
        )
        return env, log

    def rollout_batch(self, c: SimConsts, env: EnvState, commands: Command) -> tuple[EnvState, StepLog]:
        """B envs driven by commands with axes (B, T, ...) -> the final envs and (B, T, ...) logs."""
        env, logs = jax.lax.scan(lambda e, cmd: self.step_batch(c, e, cmd), env, swap_batch_time(commands))
        return env, swap_batch_time(logs)

    def goal_env(self, env: EnvState) -> GoalCheck:
        """The task predicate on one env."""
        s, d = self.scene, env.data
        geom, dist = _contacts(d)
        v = d.qvel[s.object_qvel]
        return check_goal(
            s.task,
            d.qpos[s.object_qpos[:3]],
            d.qpos[s.object_qpos[3:]],
            v[:3],
            v[3:],
            env.grasp.held,
            object_touches_target(s, geom, dist, jnp),
            jnp,
        )


def stack_commands(commands: list[Command]) -> Command:
    """A list of T per-step Commands -> one Command of (T, ...) arrays."""
    return Command(
        *(np.stack([np.asarray(getattr(c, f), dtype=np.float32) for c in commands]) for f in Command._fields)
    )
