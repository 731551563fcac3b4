"""Object spawn randomisation: uniform ± range in world x and y, optional yaw (the thesis' Randomizer).

`spawn_pose` is the pure part (uniform samples in [-1, 1] -> pose); the two samplers
draw those samples from a jax key (the evaluator vmaps over envs) or a numpy
Generator (the CPU recorder). The hand's start pose is not randomised (§1.6).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .frames import quat_mul, yaw_quat
from .tasks import TaskSpec


def spawn_pose(
    task: TaskSpec, u: Any, yaw_range_deg: float | None = None, pos_range: float | None = None, xp: Any = np
) -> tuple[Any, Any]:
    """Object (pos, quat) for uniform samples u (..., 3) in [-1, 1]: x, y, yaw."""
    r = task.spawn_xy_range if pos_range is None else pos_range
    yaw_range = task.spawn_yaw_deg if yaw_range_deg is None else yaw_range_deg
    u = xp.asarray(u)
    base = xp.asarray(task.object_pos)
    offset = xp.stack([u[..., 0] * r, u[..., 1] * r, xp.zeros_like(u[..., 0])], axis=-1)
    q = quat_mul(yaw_quat(u[..., 2] * np.deg2rad(yaw_range), xp), xp.asarray(task.object_quat), xp)
    return base + offset, q


def sample_spawn(
    key: Any, task: TaskSpec, n: int, yaw_range_deg: float | None = None, pos_range: float | None = None
) -> tuple[Any, Any]:
    """n spawns from a jax PRNG key (reproducible from the seed)."""
    import jax
    import jax.numpy as jnp

    u = jax.random.uniform(key, (n, 3), minval=-1.0, maxval=1.0)
    return spawn_pose(task, u, yaw_range_deg, pos_range, xp=jnp)


def sample_spawn_np(
    rng: np.random.Generator, task: TaskSpec, n: int, yaw_range_deg: float | None = None, pos_range: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """n spawns from a numpy Generator."""
    return spawn_pose(task, rng.uniform(-1.0, 1.0, size=(n, 3)), yaw_range_deg, pos_range, xp=np)


def grid_samples(n: int) -> np.ndarray:
    """n samples in [-1, 1]^3 on a fixed lattice (x, y on a near-square grid, yaw cycled over an
    odd count of evenly spaced values, 0 among them): a spawn set with no sampling noise."""
    k = max(1, int(np.ceil(np.sqrt(n))))
    axis = np.linspace(-1.0, 1.0, k) if k > 1 else np.zeros(1)
    xy = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)[:n]
    n_yaw = min(n, 5)
    yaw = np.linspace(-1.0, 1.0, n_yaw) if n_yaw > 1 else np.zeros(1)
    return np.concatenate([xy, yaw[np.arange(n) % len(yaw)][:, None]], axis=1)
