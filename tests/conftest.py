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


# --- tiers and parallel groups ------------------------------------------------------------------------
# `make test-fast` runs `-m "not slow"`; `make test` (CI) runs every test on 2 xdist workers with
# `--dist loadgroup`. Slow: a test that compiles MJX programs or trains nets, in this process or in a
# subprocess; so is every user of a trained fixture. The users of an expensive fixture are one xdist group,
# so it is built once per run (on one worker), not once per worker, and the MJX programs trained_cube's
# tests compile (eval.run's cache) are shared too. Marked here, in one place, so the modules read as they
# were. Grouped: the trained cubeFit nets, test_train's one-device run, the six imported thesis sets, the
# synthetic demos of test_recorder, the CLI-imported cubeNoHap.
SLOW_FIXTURES = ("trained_cube", "mjx_sim", "tiny_run")
GROUPED_FIXTURES = ("trained_cube", "tiny_run", "imported", "synth_cube", "nohap")
SLOW_TESTS = {  # module: tests that train or compile without those fixtures
    "test_main_job.py": (
        "test_demo_grasps_lifts_and_places_every_task_and_pictures_each_scene",
        "test_pipeline_runs_scenes_record_train_eval_end_to_end",
        "test_pipeline_with_candidates_picks_one_by_rollouts_from_training_starts",
    ),
    "test_train.py": (
        "test_resume_after_kill_9_equals_an_uninterrupted_run",
        "test_sweep_does_not_redo_a_finished_condition",
        "test_an_ensemble_trains_saves_and_reloads",
    ),
    "test_cli_errors.py": ("test_a_damaged_checkpoint_falls_back_to_the_intact_step",),
}


GROUPED_TESTS = {  # (module, test): group; tests that share a compiled program through a session cache
    ("test_parity.py", "test_cpu_mjx_parity[cube_slot]"): "mjx_cube_slot",
    ("test_parity.py", "test_non_finite_env_is_frozen_and_flagged_without_poisoning_the_batch"): "mjx_cube_slot",
}


def pytest_collection_modifyitems(config, items):
    named = [(m, n) for m, names in SLOW_TESTS.items() for n in names] + [
        (m, n.split("[")[0]) for m, n in GROUPED_TESTS
    ]
    for mod in {item.module for item in items}:
        gone = [n for m, n in named if m == mod.__name__.rsplit(".", 1)[-1] + ".py" and not hasattr(mod, n)]
        if gone:
            raise pytest.UsageError(f"tests/conftest.py names tests {mod.__name__} no longer has: {gone}")
    for item in items:
        name = getattr(item, "originalname", item.name)
        if any(f in item.fixturenames for f in SLOW_FIXTURES) or name in SLOW_TESTS.get(item.path.name, ()):
            item.add_marker(pytest.mark.slow)
        for f in GROUPED_FIXTURES:
            if f in item.fixturenames:
                item.add_marker(pytest.mark.xdist_group(f))
        if (item.path.name, item.name) in GROUPED_TESTS:
            item.add_marker(pytest.mark.xdist_group(GROUPED_TESTS[item.path.name, item.name]))
