"""Spawn randomisation: bounds, yaw, reproducibility, numpy == jax."""

import jax
import numpy as np
import pytest

from mjx_scenes.frames import quat_angle, quat_conj, quat_mul
from mjx_scenes.spawn import sample_spawn, sample_spawn_np, spawn_pose
from mjx_scenes.tasks import TASK_NAMES, get_task


@pytest.mark.parametrize("yaw", [0.0, 10.0, 20.0])
@pytest.mark.parametrize("task_name", ["hammer_shelf", "mug_base"])
def test_bounds_and_yaw(task_name, yaw):
    t = get_task(task_name)
    pos, quat = sample_spawn_np(np.random.default_rng(0), t, 2000, yaw)
    d = pos - np.asarray(t.object_pos)
    assert np.abs(d[:, :2]).max() <= 0.10 + 1e-12
    assert np.abs(d[:, :2]).max() > 0.098  # the range is used, not only its centre
    np.testing.assert_allclose(d[:, 2], 0.0)
    assert np.abs(d[:, 0].std() - 0.10 / np.sqrt(3)) < 0.005  # uniform: sd = a / sqrt(3)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-12)
    rel = quat_mul(quat, quat_conj(np.broadcast_to(np.asarray(t.object_quat), quat.shape)))
    yaw_deg = np.degrees(quat_angle(rel))
    assert yaw_deg.max() <= yaw + 1e-9
    assert yaw == 0.0 or yaw_deg.max() > 0.95 * yaw
    np.testing.assert_allclose(rel[:, 1:3], 0.0, atol=1e-12)  # about world z only


def test_reproducible_and_numpy_equals_jax():
    t = get_task("cube_slot")
    a = sample_spawn(jax.random.key(7), t, 64, 20.0)
    b = sample_spawn(jax.random.key(7), t, 64, 20.0)
    np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
    u = np.random.default_rng(1).uniform(-1, 1, (32, 3))
    import jax.numpy as jnp

    pn, qn = spawn_pose(t, u, 15.0)
    pj, qj = spawn_pose(t, jnp.asarray(u), 15.0, xp=jnp)
    np.testing.assert_allclose(pn, pj, atol=1e-6)
    np.testing.assert_allclose(qn, qj, atol=1e-6)
    assert not np.allclose(np.asarray(sample_spawn(jax.random.key(8), t, 64)[0]), np.asarray(a[0]))


def test_spawn_is_vmappable():
    t = get_task("knife_base")
    keys = jax.random.split(jax.random.key(0), 4)
    pos, quat = jax.vmap(lambda k: sample_spawn(k, t, 3, 10.0))(keys)
    assert pos.shape == (4, 3, 3) and quat.shape == (4, 3, 4)


def test_every_task_has_the_thesis_range():
    for name in TASK_NAMES:
        assert get_task(name).spawn_xy_range == pytest.approx(0.10)
