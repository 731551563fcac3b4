"""CPU MuJoCo and MJX give the same grasp / release / success outcomes for the same commands.

One jitted rollout per task (shared with the other MJX tests through conftest.mjx_sim),
batch 3, the scripted grasp-and-place commands of three seeded spawns with ±10° yaw.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.mjx_sim import stack_commands
from mjx_scenes.spawn import sample_spawn_np
from mjx_scenes.tasks import TASK_NAMES
from record.scripted import plan_grasp_and_place

BATCH = 3


def _first(flags: np.ndarray) -> int:
    return int(np.argmax(flags)) if flags.any() else -1


def _batch(scene, seed=0):
    pos, quat = sample_spawn_np(np.random.default_rng(seed), scene.task, BATCH, 10.0)
    plans = [plan_grasp_and_place(scene, p, q).commands for p, q in zip(pos, quat)]
    T = max(len(c) for c in plans)
    padded = [c + [c[-1]] * (T - len(c)) for c in plans]
    cmds = jax.tree.map(lambda *x: np.stack(x), *[stack_commands(c) for c in padded])
    return pos, quat, padded, cmds


@pytest.mark.timeout(600)
@pytest.mark.parametrize("task", TASK_NAMES)
def test_cpu_mjx_parity(task, mjx_sim):
    sim = mjx_sim(task)
    scene = sim.scene
    pos, quat, padded, cmds = _batch(scene)
    env = sim.reset(jnp.asarray(pos, jnp.float32), jnp.asarray(quat, jnp.float32))
    env, log = sim.rollout(env, cmds)
    goal = sim.goal(env)
    cpu = CpuSim(scene)
    n_success = 0
    for b in range(BATCH):
        cpu.reset(pos[b], quat[b])
        grasped, released = [], []
        for c in padded[b]:
            rep = cpu.control_step(c)
            grasped.append(rep.grasped)
            released.append(rep.released)
        g = cpu.goal()
        mjx_grasp, cpu_grasp = _first(np.asarray(log.grasped[b])), _first(np.array(grasped))
        mjx_rel, cpu_rel = _first(np.asarray(log.released[b])), _first(np.array(released))
        assert cpu_grasp >= 0, "the scripted commands must grasp for the comparison to mean anything"
        assert abs(mjx_grasp - cpu_grasp) <= 1, (b, mjx_grasp, cpu_grasp)
        assert abs(mjx_rel - cpu_rel) <= 1, (b, mjx_rel, cpu_rel)
        assert bool(goal.success[b]) == bool(g.success), (b, goal, g)
        np.testing.assert_allclose(
            np.asarray(env.data.qpos[b, scene.object_qpos[:3]]), cpu.object_pose()[0], atol=0.015
        )
        assert not bool(env.numerical_failure[b])
        n_success += bool(g.success)
    assert n_success >= 1


@pytest.mark.timeout(600)
def test_non_finite_env_is_frozen_and_flagged_without_poisoning_the_batch(mjx_sim):
    sim = mjx_sim("cube_slot")
    pos, quat, _, cmds = _batch(sim.scene)
    env = sim.reset(jnp.asarray(pos, jnp.float32), jnp.asarray(quat, jnp.float32))
    qvel = env.data.qvel.at[1].set(jnp.nan)
    env = env._replace(data=env.data.replace(qvel=qvel))
    out, log = sim.rollout(env, cmds)
    failed = np.asarray(out.numerical_failure)
    assert failed.tolist() == [False, True, False]
    assert np.all(np.isfinite(np.asarray(out.data.qpos[np.array([0, 2])])))
    assert np.asarray(log.grasped[np.array([0, 2])]).any(axis=1).all()  # the healthy envs carried on
