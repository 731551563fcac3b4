"""Shared fixtures. MuJoCo's GL backend is chosen before anything imports mujoco."""

from __future__ import annotations

import functools
import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("PJRT_NPROC", "8")  # avoids the 2-core XLA CPU deadlock (docs/mjx-notes)

from mjx_scenes.gl import choose_gl_backend  # noqa: E402

GL_BACKEND = choose_gl_backend()

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_compilation_cache_dir", str(Path(__file__).resolve().parents[1] / ".jax_cache"))



@functools.lru_cache(maxsize=None)
def _mjx_sim(task: str, hand: str = "skeletal"):
    from mjx_scenes.mjx_sim import MjxSim
    from mjx_scenes.scene import make_scene

    return MjxSim(make_scene(task, hand))


@pytest.fixture(scope="session")
def mjx_sim():
    """mjx_sim(task, hand): one MjxSim per scene for the whole session, so each rollout compiles once."""
    return _mjx_sim


@pytest.fixture(scope="session")
def gl_backend() -> str:
    return GL_BACKEND


@pytest.fixture(scope="session")
def trained_cube(tmp_path_factory):
    """The thesis' cubeFit demos imported, and a tiny pair of nets (the default design) trained on
    them briefly: one training shared by the modules that need trained nets."""
    from record.import_thesis import import_thesis
    from train.experiment import PRESETS, override, run_experiment

    from .paths import thesis_demos

    root = tmp_path_factory.mktemp("trained_cube")
    import_thesis(thesis_demos() / "cubeFit", root / "cube", "cube_slot", progress=False)
    cfg = override(PRESETS["small"], ["model.hidden=16", "optim.max_epochs=3"])
    run_experiment(str(root / "cube"), cfg, str(root / "run"), progress=False)
    return root
