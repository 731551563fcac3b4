"""Closed-loop reproductions with nets trained on real thesis data (cubeFit), MJX on CPU, small batches."""

from __future__ import annotations

import argparse

import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from eval.metrics import wilson
from eval.reproduce import load_policy, policy_arrays
from eval.run import _REPROS, EvalConfig, evaluate, prepare, run_batches

from .paths import REPO

# batch 2n: every run here pads its 3 envs to the one compiled size of 6, which the packed sweep (two
# conditions in one chunk) uses as well, so this module compiles one MJX program where it compiled two
CFG = EvalConfig(n=3, batch=6, horizon=20, seed=0)


@pytest.fixture(scope="module")
def trained(trained_cube):
    return trained_cube


def test_wilson_interval_known_values():
    lo, hi = wilson(10, 20)
    assert lo == pytest.approx(0.2993, abs=1e-3) and hi == pytest.approx(0.7007, abs=1e-3)
    assert wilson(0, 20)[0] == 0.0 and wilson(0, 20)[1] == pytest.approx(0.1611, abs=1e-3)
    assert wilson(0, 0) == (0.0, 1.0)


def test_batched_reproductions_write_records_and_agree_with_cpu_mujoco(trained, tmp_path):
    s = evaluate(
        str(trained / "run"), str(trained / "cube"), CFG, out=str(tmp_path / "res"), progress=False, cpu_reference=3
    )
    assert s["n"] == 3 and sum(s["outcomes"].values()) == 3
    assert s["wilson95"][0] <= s["success_rate"] <= s["wilson95"][1]
    table = pq.read_table(tmp_path / "res" / "records.parquet").to_pylist()
    assert [r["env"] for r in table] == [0, 1, 2] and all(r["start_demo"].startswith("demo_") for r in table)
    assert json.loads((tmp_path / "res" / "summary.json").read_text())["n"] == 3
    # the same spawns, policy and seeds in CPU MuJoCo: outcomes agree env by env (float32 vs float64
    # physics may split one borderline env of three)
    assert s["cpu_reference"]["n"] == 3 and s["cpu_reference"]["agreement"] >= 2 / 3, s["cpu_reference"]


def test_the_cpu_backend_writes_the_same_records_as_mjx(trained, tmp_path):
    """`--backend cpu` (CPU MuJoCo, the same policy function) gives records of the same schema and,
    on the same spawns, the outcomes and grasp steps the MJX chunk gives (within one borderline env)."""
    run, data = str(trained / "run"), str(trained / "cube")
    mjx = evaluate(run, data, CFG, out=str(tmp_path / "mjx"), progress=False)
    cpu = evaluate(run, data, replace(CFG, backend="cpu"), out=str(tmp_path / "cpu"), progress=False, trajectories=2)
    assert cpu["backend"] == "cpu_mujoco" and mjx["backend"] == "cpu"
    a = pq.read_table(tmp_path / "mjx" / "records.parquet").to_pylist()
    b = pq.read_table(tmp_path / "cpu" / "records.parquet").to_pylist()
    assert [sorted(r) for r in a] == [sorted(r) for r in b]
    assert [r["start_demo"] for r in a] == [r["start_demo"] for r in b]
    same = sum(x["outcome"] == y["outcome"] and abs(x["grasp_step"] - y["grasp_step"]) <= 1 for x, y in zip(a, b))
    assert same >= 2, (a, b)
    traj = np.load(tmp_path / "cpu" / "trajectories.npz")
    assert traj["qpos"].shape[:2] == (2, CFG.horizon) and np.isfinite(traj["qpos"]).all()
    with pytest.raises(ValueError, match="unknown backend"):
        evaluate(run, data, replace(CFG, backend="warp"), progress=False)


def test_the_summary_counts_success_per_start_demo():
    from eval.run import summarize

    recs = [
        dict(start_demo=d, outcome=o)
        for d, o in [
            ("a", "success"),
            ("b", "misplaced"),
            ("a", "success"),
            ("b", "misplaced"),
            ("c", "success"),
            ("c", "dropped"),
        ]
    ]
    s = summarize(recs)
    assert (s["n"], s["successes"], s["outcomes"]) == (6, 3, {"success": 3, "misplaced": 2, "dropped": 1})
    assert s["by_start"] == {"a": [2, 2], "b": [0, 2], "c": [1, 2]} and s["starts_succeeding"] == 2


def test_a_run_is_labelled_by_its_last_folders_never_the_root():
    from eval.sweep import default_label

    assert default_label("/tmp/seed1") == "tmp_seed1"  # was "/_tmp_seed1", refused by its own check
    assert default_label("/srv/a/b/run") == "a_b_run" and default_label("/run") == "run"


def test_the_cli_defaults_are_the_eval_configs():
    """`python -m eval reproduce` with no options runs EvalConfig() (its defaults are the owner; the
    CLI's --wrist-max-turn is EvalConfig.wrist_max_turn_deg, deg/s)."""
    import argparse

    from eval.__main__ import _eval_flags, eval_config

    p = argparse.ArgumentParser()
    _eval_flags(p)
    assert eval_config(p.parse_args([])) == EvalConfig()
    assert eval_config(p.parse_args(["--wrist-max-turn", "90"])).wrist_max_turn_deg == 90.0


def test_process0_says_shares_process_0s_flag_through_the_coordinator_store(monkeypatch):
    """Multi-host: process 0 writes its flag to the coordinator's key-value store, every process reads
    it back (here two processes simulated in one, with a dict for the store)."""
    import jax

    from eval import run
    from train import distributed

    assert run.process0_says("x", True) is True  # one process: its own flag
    store: dict[str, str] = {}

    class Store:
        def key_value_set(self, k, v):
            store[k] = v

        def blocking_key_value_get(self, k, timeout_ms):
            return store[k]

    monkeypatch.setattr(jax, "process_count", lambda: 2)
    monkeypatch.setattr(distributed, "key_value_store", lambda: Store())
    monkeypatch.setattr(jax, "process_index", lambda: 0)
    assert run.process0_says("done/a", True) is True
    monkeypatch.setattr(jax, "process_index", lambda: 1)
    assert run.process0_says("done/a", False) is True  # process 1 follows process 0
    assert store == {"eval/process0_says/done/a": "1"}


def test_without_jax_distributed_the_store_is_a_clear_error():
    from train import distributed

    with pytest.raises(RuntimeError, match="jax.distributed"):
        distributed.key_value_store()


def test_wrist_limits_reach_the_scene_and_get_their_own_program(trained):
    """The evaluator's wrist limits are physics: a run with other limits must not reuse a program
    compiled for these (nothing is compiled here)."""
    from eval.run import eval_scene, reproduction_for

    limited = eval_scene("cube_slot", "skeletal", CFG)
    assert limited.config.wrist_max_speed == 1.0 and limited.config.wrist_max_turn_deg == 360.0
    snapped = eval_scene(
        "cube_slot", "skeletal", replace(CFG, wrist_max_speed=float("inf"), wrist_max_turn_deg=float("inf"))
    )
    assert np.isinf(snapped.config.wrist_max_speed)
    assert snapped.model is limited.model  # controller settings: the MjModel is not rebuilt
    policy = load_policy(str(trained / "run"), str(trained / "cube"))
    assert reproduction_for(limited, policy, 7) is not reproduction_for(snapped, policy, 7)
    assert reproduction_for(limited, policy, 7) is reproduction_for(eval_scene("cube_slot", "skeletal", CFG), policy, 7)
    with pytest.raises(ValueError, match="wrist limits"):
        eval_scene("cube_slot", "skeletal", replace(CFG, wrist_max_speed=0.0))
    for k in [k for k in _REPROS if k[-1] == 7]:
        del _REPROS[k]  # keep the other tests' "the one program of this horizon" lookups unambiguous


def test_solver_settings_reach_the_scene_are_checked_and_guard_a_resumed_sweep(tmp_path):
    """Nothing is compiled here: the settings' path into the model, their errors, and a sweep folder
    finished with other physics refused (one from before these settings existed read as defaults)."""
    from eval.run import eval_scene
    from eval.sweep import Condition, RunSpec, _check_same

    fast = eval_scene("cube_slot", "skeletal", replace(CFG, timestep=0.01, solver_iterations=4, ls_iterations=6))
    m = fast.model.opt
    assert (m.timestep, m.iterations, m.ls_iterations, fast.control_period_steps) == (0.01, 4, 6, 20)
    assert eval_scene("cube_slot", "skeletal", CFG).control_period_steps == 40
    for bad in (dict(timestep=0.007), dict(timestep=0.0), dict(timestep=0.3), dict(solver_iterations=0)):
        with pytest.raises(ValueError, match="timestep|iterations"):
            eval_scene("cube_slot", "skeletal", replace(CFG, **bad))
    c = Condition(RunSpec("cube", str(tmp_path), "data"), 0.0, 0)
    old = dict(
        workdir=str(tmp_path),
        hand="skeletal",
        config=dict(n=3, horizon=20, yaw_deg=0.0, pos_range=None, seed=0, spawn="uniform"),
    )
    # it ran before the keypose servo, which was then off: as `--keypose off` asks
    from eval.__main__ import _eval_flags, eval_config

    ap = argparse.ArgumentParser()
    _eval_flags(ap)
    off = eval_config(ap.parse_args(["--keypose", "off"]))
    # and before the kinematic carry, on the soft weld, and before the released object dropped clear of the hand
    before_servo = replace(
        CFG,
        **{k: getattr(off, k) for k in ("keypose_far", "keypose_near", "keypose_arrive")},
        carry="weld",
        release_clear_s=0.0,
    )
    _check_same(tmp_path / "summary.json", old, before_servo, c, None)  # its defaults are this config's
    with pytest.raises(ValueError, match="keypose_far"):
        _check_same(tmp_path / "summary.json", old, replace(CFG, carry="weld"), c, None)
    with pytest.raises(ValueError, match="carry"):
        _check_same(tmp_path / "summary.json", old, replace(before_servo, carry="kinematic"), c, None)
    with pytest.raises(ValueError, match="release_clear_s"):  # a summary that predates the window ran without it
        _check_same(tmp_path / "summary.json", old, replace(before_servo, release_clear_s=0.2), c, None)
    # a summary that names its carry is compared on it (a --carry weld resume must not read kinematic results)
    kin = dict(old, config=dict(old["config"], carry="kinematic", keypose_far=0.0))
    _check_same(tmp_path / "summary.json", kin, replace(before_servo, carry="kinematic"), c, None)
    with pytest.raises(ValueError, match="carry"):
        _check_same(tmp_path / "summary.json", kin, before_servo, c, None)
    # the thesis' loop never servos: its old summaries resume whatever the servo's settings
    thesis = dict(old, policy="thesis", config=dict(old["config"], policy="thesis"))
    _check_same(
        tmp_path / "summary.json", thesis, replace(CFG, policy="thesis", carry="weld", release_clear_s=0.0), c, None
    )
    with pytest.raises(ValueError, match="timestep"):
        _check_same(tmp_path / "summary.json", old, replace(before_servo, timestep=0.01), c, None)


def test_a_non_finite_env_is_isolated_and_flagged(trained):
    """A chunk with one non-finite spawn: that env is flagged and frozen, the others run on. Through the
    evaluator's own chunk runner, so the program compiled for CFG is reused, not compiled again."""
    p = prepare(str(trained / "run"), str(trained / "cube"), CFG)
    pos = p.pos.copy()
    pos[1, 0] = np.nan  # a planted bad env
    r = run_batches(p.repro, policy_arrays(p.policy), pos, p.quat, p.wins, CFG.batch, keep_qpos=CFG.n, progress=False)
    assert r["numerical"].tolist() == [False, True, False]
    assert np.all(np.isfinite(r["qpos"][[0, 2]]))


def test_outcome_sensitivity_is_exact_at_zero_shift_and_moves_every_spawn(trained):
    """A zero shift reruns the very spawns: every outcome the same (the program is deterministic); a
    5 cm shift is a different spawn set, reported in full."""
    from eval.sensitivity import format_sensitivity, outcome_sensitivity

    s = outcome_sensitivity(str(trained / "run"), str(trained / "cube"), CFG, [0.0, 0.05], progress=False)
    zero, far = s["rows"]
    assert (
        zero["agreement"] == 1.0
        and zero["grasp_step_agreement"] == 1.0
        and zero["outcomes"] == s["nominal"]["outcomes"]
    )
    assert sum(far["outcomes"].values()) == CFG.n and 0.0 <= far["agreement"] <= 1.0
    assert zero["moved_m"] == [0.0, 0.0] and far["moved_m"] == pytest.approx([0.05, 0.05], abs=1e-6)
    assert "same outcome" in format_sensitivity(s)


def _sweep_cmd(run, out, yaws: str, n: int = CFG.n) -> list[str]:
    return [
        sys.executable,
        "-m",
        "eval",
        "sweep",
        "--run",
        f"cube={run}",
        "--yaw",
        yaws,
        "--n",
        str(n),
        "--batch",
        str(CFG.batch),
        "--horizon",
        str(CFG.horizon),
        "--out",
        str(out),
        "--json",
    ]


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        return sock.getsockname()[1]


def _sweep_env() -> dict:
    """A sweep subprocess's environment: CPU, this repository, and the session's compilation cache, so a
    one-process run reuses the program this module compiled."""
    return dict(
        os.environ, JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=str(REPO / ".jax_cache"), PYTHONPATH=str(REPO)
    )


def _two_processes(run, outs, yaws: str, logs) -> list[subprocess.Popen]:
    """The sweep over 2 jax.distributed processes on this host, each with its own folder (as hosts
    without a shared file system) and log file (a process blocked on a full pipe would stall the other)."""
    env = _sweep_env()
    port = _free_port()
    return [
        subprocess.Popen(
            _sweep_cmd(run, outs[i], yaws)
            + ["--coordinator", f"localhost:{port}", "--num-processes", "2", "--process-id", str(i)],
            env=env,
            stdout=logs[i].open("w"),
            stderr=subprocess.STDOUT,
            cwd=REPO,
        )
        for i in range(2)
    ]


def test_a_sweep_packs_conditions_into_one_chunk_and_gets_their_separate_results(trained, tmp_path):
    """n below the batch: the sweep runs two yaw conditions of one run in one chunk of 2n envs; each
    condition's records are those it gets alone (same spawns, start demos and outcomes)."""
    from eval.sweep import conditions, parse_run, run_sweep

    conds = conditions([parse_run(f"cube={trained / 'run'}")], [0.0, 10.0], [0])
    assert CFG.batch == 2 * CFG.n
    s = run_sweep(conds, CFG, str(tmp_path / "sweep"), progress=False)
    assert s["ran_now"] == 2 and [r["packed_with"] for r in s["rows"]] == [2, 2]
    keys = ("spawn_x", "spawn_y", "spawn_yaw_deg", "start_demo", "outcome", "grasp_step", "release_step")
    for c in conds:
        alone = evaluate(str(trained / "run"), str(trained / "cube"), replace(CFG, yaw_deg=c.yaw_deg), progress=False)[
            "records"
        ]
        packed = pq.read_table(tmp_path / "sweep" / c.key / "records.parquet").to_pylist()
        assert [tuple(r[k] for k in keys) for r in packed] == [tuple(r[k] for k in keys) for r in alone], c.key
        assert np.allclose([r["position_error"] for r in packed], [r["position_error"] for r in alone], atol=1e-4)
    assert (
        len(
            {
                r["spawn_yaw_deg"]
                for r in pq.read_table(tmp_path / "sweep" / conds[1].key / "records.parquet").to_pylist()
            }
        )
        == CFG.n
    )  # yaw 10 spawns really are rotated, each its own way


def test_two_processes_share_one_sweep_and_resume_it_after_a_kill(trained, tmp_path):
    """jax.distributed over 2 processes, each with its own folder: process 0's folder already holds the
    yaw-0 condition, so both skip it on process 0's word and run the rest together, the env batch
    sharded over both; only process 0 writes. Killed (SIGKILL) after its first new condition, the rerun
    (here on one process, as a sweep resumed on fewer hosts: the skip on process 0's word is the launch
    above, and one process reuses this module's compiled program where a second 2-process launch compiled
    the sharded one twice again) reads the finished ones back and runs only the rest; the per-env results
    equal this process's 1-device run."""
    run, outs = trained / "run", [tmp_path / "host0", tmp_path / "host1"]
    evaluate(str(run), str(trained / "cube"), CFG, out=str(outs[0] / "cube__yaw0__seed0"), progress=False)
    logs = [tmp_path / f"p{i}.log" for i in range(2)]
    procs = _two_processes(run, outs, "0,10,20,30", logs)
    try:
        first = outs[0] / "cube__yaw10__seed0" / "summary.json"
        deadline = time.time() + 600
        while not first.exists() and all(p.poll() is None for p in procs) and time.time() < deadline:
            time.sleep(0.02)
    finally:
        for p in procs:
            p.kill()
            p.wait()
    assert first.exists(), [f.read_text()[-2000:] for f in logs]
    done_before = {c.name for c in outs[0].iterdir() if (c / "summary.json").exists()}
    assert 2 <= len(done_before) < 4 and not (outs[0] / "sweep.json").exists()
    stamp = first.stat().st_mtime_ns
    killed = [f.read_text() for f in logs]
    assert '"conditions"' not in killed[1] and not any(outs[1].rglob("*.parquet"))  # process 0 alone writes
    env = _sweep_env()
    resumed = subprocess.run(
        _sweep_cmd(run, outs[0], "0,10,20,30"), env=env, capture_output=True, text=True, cwd=REPO, timeout=900
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    s = json.loads(resumed.stdout)
    assert s["conditions"] == 4 and s["ran_now"] == 4 - len(done_before)
    assert {row["key"] for row in s["rows"] if not row["ran_now"]} == done_before
    assert first.stat().st_mtime_ns == stamp and (outs[0] / "sweep.png").stat().st_size > 0
    # the conditions the 2-process launch finished keep its 2 devices; the rest ran on this one
    assert {(r["key"], r["devices"]) for r in s["rows"] if r["key"] != "cube__yaw0__seed0"} == {
        (f"cube__yaw{y}__seed0", 2 if f"cube__yaw{y}__seed0" in done_before else 1) for y in (10, 20, 30)
    }
    report = subprocess.run(
        _sweep_cmd(run, outs[0], "0,10,20,30,45") + ["--finished-only"],
        env=env,
        capture_output=True,
        text=True,
        cwd=REPO,
        check=True,
    )
    s = json.loads(report.stdout)  # a sweep cut short, reported as it stands: nothing run, the rest listed
    assert s["ran_now"] == 0 and len(s["rows"]) == 4 and s["missing"] == ["cube__yaw45__seed0"]
    assert not (outs[0] / "cube__yaw45__seed0").exists()
    other = subprocess.run(
        _sweep_cmd(run, outs[0], "0", n=CFG.n + 1), env=env, capture_output=True, text=True, cwd=REPO
    )
    assert other.returncode == 1 and "finished with other settings" in other.stderr  # never mixed into old results
    one = evaluate(str(run), str(trained / "cube"), replace(CFG, yaw_deg=10.0), progress=False)["records"]
    two = pq.read_table(outs[0] / "cube__yaw10__seed0" / "records.parquet").to_pylist()
    assert [(r["outcome"], r["grasp_step"]) for r in one] == [(r["outcome"], r["grasp_step"]) for r in two]


def test_rollout_selection_ranks_candidates_from_the_validation_starts_only(trained, tmp_path):
    """eval select: candidates initialised apart on one split, each reproduced from the validation
    starts (never the test starts that report the result), ranked by success and then final error;
    a candidate trained on another split is refused (its test starts would be another's training demos)."""
    from eval.select import select_by_rollout
    from train.experiment import PRESETS, override, run_experiment

    data = str(trained / "cube")
    other = tmp_path / "seed1"
    run_experiment(
        data,
        override(PRESETS["small"], ["model.hidden=16", "optim.max_epochs=1", "seed=1", "split_seed=0"]),
        str(other),
        progress=False,
    )
    a, b = (json.loads((Path(w) / "summary.json").read_text()) for w in (trained / "run", other))
    assert a["valid_demos"] == b["valid_demos"] and a["test_demos"] == b["test_demos"]
    assert not set(a["valid_demos"]) & set(a["test_demos"])
    cfg = replace(CFG, backend="cpu", n=4, batch=4, starts="valid")
    with pytest.raises(ValueError, match="test starts report the result"):
        select_by_rollout([str(trained / "run"), str(other)], data, replace(cfg, starts="test"), progress=False)
    s = select_by_rollout([str(trained / "run"), str(other)], data, cfg, out=str(tmp_path / "sel"), progress=False)
    assert s["chosen"] == s["ranking"][0]["workdir"] and {r["workdir"] for r in s["ranking"]} == {
        str(trained / "run"),
        str(other),
    }
    keys = [(-r["successes"], r["mean_position_error"]) for r in s["ranking"]]
    assert keys == sorted(keys)
    for i, wd in enumerate((trained / "run", other)):
        recs = pq.read_table(tmp_path / "sel" / f"candidate_{i}" / "records.parquet").to_pylist()
        assert {r["start_demo"] for r in recs} <= set(a["valid_demos"]), (
            "a candidate was judged on non-validation starts"
        )
        row = next(r for r in s["ranking"] if r["workdir"] == str(wd))
        assert row["successes"] == sum(r["outcome"] == "success" for r in recs)
        assert row["mean_position_error"] == pytest.approx(np.mean([r["position_error"] for r in recs]), abs=1e-4)
    assert json.loads((tmp_path / "sel" / "selection.json").read_text())["chosen"] == s["chosen"]

    apart = tmp_path / "split1"
    run_experiment(
        data,
        override(PRESETS["small"], ["model.hidden=8", "optim.max_epochs=1", "split_seed=1"]),
        str(apart),
        progress=False,
    )
    with pytest.raises(ValueError, match="split differs"):
        select_by_rollout([str(trained / "run"), str(apart)], data, cfg, progress=False)


def test_rollout_selection_chooses_the_servo_setting_from_the_training_starts(trained, tmp_path):
    """eval select --servo off,imported: one run judged under each loop setting from its training starts
    (the thesis' human cubes: the servo is off for imported demos unless asked), the better setting
    chosen and reported as the flags to reproduce it with."""
    from eval.select import select_by_rollout

    cfg = replace(CFG, backend="cpu", n=4, batch=4, starts="train")
    s = select_by_rollout(
        [str(trained / "run")],
        str(trained / "cube"),
        cfg,
        out=str(tmp_path / "sel"),
        progress=False,
        servo=("off", "imported"),
    )
    rows = {r["servo"]: r for r in s["ranking"]}
    assert set(rows) == {"off", "imported"} and all(r["workdir"] == str(trained / "run") for r in rows.values())
    assert rows["off"]["keypose_used"] == [False, False] and rows["imported"]["keypose_used"] == [True, True]
    assert s["chosen_servo"] == s["ranking"][0]["servo"]
    assert s["chosen_flags"] == {"off": "--keypose off", "imported": "--keypose-imported"}[s["chosen_servo"]]
    keys = [(-r["successes"], r["mean_position_error"]) for r in s["ranking"]]
    assert keys == sorted(keys)
    with pytest.raises(ValueError, match="unknown servo"):
        select_by_rollout([str(trained / "run")], str(trained / "cube"), cfg, progress=False, servo=("on",))
    assert s["chosen_flags"] == next(r["flags"] for r in s["ranking"] if r["servo"] == s["chosen_servo"])
    # a setting that gives a config already listed is judged once
    twice = select_by_rollout(
        [str(trained / "run")],
        str(trained / "cube"),
        replace(cfg, keypose_imported=True),
        progress=False,
        servo=("default", "imported"),
    )
    assert len(twice["ranking"]) == 1 and twice["same_as"] == {"imported": "default"}
    with pytest.raises(ValueError, match="grounded loop"):
        select_by_rollout(
            [str(trained / "run")], str(trained / "cube"), replace(cfg, policy="thesis"), progress=False, servo=("off",)
        )
    # every setting's reported flags, given to eval reproduce (alone, whatever select was given), configure
    # what the selection evaluated: from the defaults and from a changed servo (imported:FAR keeps its near)
    import argparse
    import shlex

    from eval.__main__ import _eval_flags, eval_config
    from eval.select import servo_config, servo_flags

    ap = argparse.ArgumentParser()
    _eval_flags(ap)
    for base in ([], ["--keypose", "0.25,0.05,0.01", "--keypose-imported"]):
        b = eval_config(ap.parse_args(base))
        for name in ("default", "off", "imported", "imported:0.3", "imported:0.1234567", "only"):
            c = servo_config(b, name)
            assert eval_config(ap.parse_args(shlex.split(servo_flags(c)))) == c, (base, name)
    c = servo_config(eval_config(ap.parse_args(base)), "imported:0.3")
    assert (c.keypose_far, c.keypose_near, c.keypose_arrive, c.keypose_imported) == (0.3, 0.05, 0.01, True)
    assert servo_config(cfg, "only").keypose_imported
    for bad in ("off:0.3", "imported:x", "imported:0", "imported:", "imported:0.01"):
        with pytest.raises(ValueError, match="servo setting"):
            servo_config(cfg, bad)


def test_diagnose_traces_envs_beside_demos_and_curves_over_the_resolved_horizon(trained, tmp_path):
    """`eval diagnose` with the automatic horizon (0): the traces and the teacher-forced / free-running
    curves run over the horizon prepare() resolves from the data, not over 0 steps."""
    from eval.diagnose import diagnose, format_diagnose

    cfg = replace(CFG, horizon=0, backend="cpu")
    res = diagnose(str(trained / "run"), str(trained / "cube"), cfg, envs=1, out=str(tmp_path / "dg"), progress=False)
    assert res["horizon"] > 0
    env = res["envs"][0]
    assert 0 < len(env["steps"]) <= res["horizon"] and env["outcome"] in (
        "success",
        "never_grasped",
        "never_released",
        "dropped",
        "misplaced",
        "fell_off",
        "numerical",
    )
    assert env["nearest_demo"]["name"].startswith("demo_") and len(env["nearest_demo"]["distance"]) > 10
    for net in ("reach", "manip"):
        c = res["prediction"][net]
        assert c["demos"] > 0 and len(c["teacher_forced_position_mm"]) == min(res["horizon"], 40)
        assert c["teacher_forced_position_mm"][0] is not None and c["free_running_position_mm"][0] > 0
    assert (tmp_path / "dg" / "diagnose.png").stat().st_size > 10_000
    assert "horizon 0" not in format_diagnose(res)


def test_the_sweep_plot_draws_conditions_that_all_succeed(tmp_path):
    """128/128: the Wilson upper bound is 1 - 1e-16 in floats, and a negative error bar made matplotlib
    refuse the plot after a sweep's conditions had all run (the 200-demo CPU table)."""
    from eval.sweep import plot_sweep

    for yaws in ([0.0], [0.0, 15.0]):
        rows = [
            dict(label=lab, yaw_deg=y, successes=k, n=128)
            for lab, k in (("all", 128), ("none", 0), ("some", 83))
            for y in yaws
        ]
        path = plot_sweep(rows, tmp_path / f"sweep_{len(yaws)}.png")
        assert path.stat().st_size > 1000
