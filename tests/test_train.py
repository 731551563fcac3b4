"""Training on real thesis demonstrations (cubeFit): windows, phase starts, models, and the
determinism guarantees: resume after kill -9, 4 virtual devices and 2 processes equal one device."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest

from record.import_thesis import import_thesis
from train.data import (
    CHANNELS,
    POSE,
    WINDOW,
    held_until_release,
    labelled_windows,
    load_sequences,
    manip_prefix,
    phase_data,
    split,
    windows,
)
from train.experiment import PRESETS, load_trained, override, run_experiment
from train.models import MODEL_KINDS, ModelConfig, build, event_logit, per_example_loss, predict

from .paths import thesis_demos

REPO = Path(__file__).resolve().parents[1]
N_OUT_EVENT = 21  # a net's raw output: the 20 values, then the event logit
TINY = ["model.hidden=16", "optim.max_epochs=3", "optim.batch_size=128"]


@pytest.fixture(scope="module")
def cube(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("train") / "cube"
    import_thesis(thesis_demos() / "cubeFit", out, "cube_slot", progress=False)
    return out


def _train_cmd(data: Path, wd: Path, *extra: str) -> list[str]:
    cmd = [sys.executable, "-m", "train", "--data", str(data), "--config", "small", "--workdir", str(wd), "--json"]
    for s in TINY:
        cmd += ["--set", s]
    return cmd + list(extra)


def _env(**kw: str) -> dict[str, str]:
    return dict(os.environ, JAX_PLATFORMS="cpu", PJRT_NPROC="8", **kw)


def _metrics(wd: Path, net: str) -> list[dict]:
    return [json.loads(line) for line in (wd / f"metrics_{net}.jsonl").read_text().splitlines()]


def test_split_is_the_thesis_180_20_and_reproducible():
    tr, va, te = split(200, 20, 18, seed=0)
    assert len(te) == 20 and len(tr) + len(va) == 180
    assert not set(tr) & set(te) and not set(va) & set(te)
    assert np.array_equal(te, split(200, 20, 18, seed=0)[2]) and not np.array_equal(te, split(200, 20, 18, seed=1)[2])


def test_windows_and_the_three_phase_starts(cube):
    seqs = load_sequences(cube)
    s = next(q for q in seqs if q.grasp_row > 12)
    x, y = windows([s], "reach")
    assert x.shape == (len(s.reach) - WINDOW, WINDOW, 20) and np.array_equal(x[0], s.reach[:WINDOW])
    assert np.array_equal(y[0], s.reach[WINDOW])
    a, b, c = (manip_prefix(s, k) for k in ("reach", "repeat", "shifted"))
    assert np.array_equal(a, s.reach[-9:])
    assert np.array_equal(b, np.repeat(s.manip[:1], 9, axis=0))
    # (c) removes the jump of reference: its last row has the first manip row's pose, fingers as reached
    np.testing.assert_allclose(c[-1, POSE], s.manip[0, POSE])
    np.testing.assert_array_equal(c[:, CHANNELS], s.reach[-9:, CHANNELS])
    xm, ym = windows([s], "manip", "shifted")
    assert len(xm) == len(s.manip) - 1 and np.array_equal(xm[0, -1], s.manip[0]) and np.array_equal(ym[0], s.manip[1])


def test_the_manip_net_can_learn_the_release_as_the_loop_meets_it(cube):
    """release_hold: a real demo's manip rows end at its last held row, repeated, each labelled
    "release now" with the held pose as the next pose; the let-go object's fall is no label."""
    seqs = [q for q in load_sequences(cube, manip_frame="object") if q.release_row > q.grasp_row >= 0]
    s = seqs[0]
    h = held_until_release(s, 4)
    assert len(h.rows) == s.release_row + 4 and np.array_equal(h.rows[: s.release_row], s.rows[: s.release_row])
    assert (h.rows[s.release_row :] == s.rows[s.release_row - 1]).all()
    x, y, ev = labelled_windows([h], "manip", "shifted")
    assert ev[-4:].tolist() == [1.0] * 4 and ev[:-4].sum() == 0
    np.testing.assert_array_equal(y[-1, POSE], x[-1, -1, POSE])  # stay where it is let go
    x0, _, ev0 = labelled_windows([s], "manip", "shifted")  # the demo's own rows: labels past the release
    assert len(x0) - len(x) == len(s.rows) - s.release_row - 4 and ev0.sum() == len(s.rows) - s.release_row
    assert held_until_release(s, 0) is s
    tr, va, te = split(len(seqs), 4, 4, 0)
    parts = dict(train=tr, valid=va, test=te)
    n_held = sum(len(labelled_windows([held_until_release(seqs[i], 4)], "manip", "shifted")[0]) for i in tr)
    assert len(phase_data(seqs, parts, "manip", "shifted", True, True, release_hold=4).x["train"]) == n_held


def test_far_negatives_teach_the_event_head_where_and_leave_the_pose_unlabelled(cube):
    """event_negatives: each window labelled with the event gains copies moved 1.5-6 cm as a whole,
    labelled "no event" with no pose label; the loss of such a copy is the event's cross-entropy alone."""
    from train.data import DELTA_P, far_negatives

    seqs = load_sequences(cube, manip_frame="object")[:12]
    x, y, ev = labelled_windows(seqs, "reach", "shifted")
    xn, yn, evn = far_negatives(x, y, ev, 3, (0.015, 0.06), np.random.default_rng(0))
    k = int(ev.sum())
    assert k > 0 and len(xn) == len(x) + 3 * k and evn[len(x) :].sum() == 0 and np.isnan(yn[len(x) :]).all()
    src = np.repeat(np.flatnonzero(ev > 0.5), 3)
    shift = xn[len(x) :, :, DELTA_P] - x[src][:, :, DELTA_P]
    assert np.allclose(shift, shift[:, :1])  # the whole window moves together
    r = np.linalg.norm(shift[:, 0], axis=1)
    assert r.min() >= 0.015 - 1e-9 and r.max() <= 0.06 + 1e-9
    np.testing.assert_array_equal(np.delete(xn[len(x) :], DELTA_P, axis=2), np.delete(x[src], DELTA_P, axis=2))
    cfg = ModelConfig(hidden=8, event_head=True)
    raw = jnp.asarray(np.random.default_rng(1).normal(size=(2, N_OUT_EVENT)), jnp.float32)
    lab = jnp.asarray([[np.nan] * 20 + [0.0], [0.5] * 20 + [1.0]], jnp.float32)
    loss = np.asarray(per_example_loss(cfg, raw, lab))
    z = float(raw[0, 20])
    assert np.isfinite(loss).all() and loss[0] == pytest.approx(cfg.event_weight * np.log1p(np.exp(z)), rel=1e-5)
    tr, va, te = split(len(seqs), 2, 2, 0)
    pd = phase_data(seqs, dict(train=tr, valid=va, test=te), "reach", "shifted", True, True, negatives=3, seed=4)
    assert np.isfinite(pd.step_scale).all() and not np.isnan(pd.y["valid"]).any()
    again = phase_data(seqs, dict(train=tr, valid=va, test=te), "reach", "shifted", True, True, negatives=3, seed=4)
    np.testing.assert_array_equal(pd.x["train"], again.x["train"])  # reproducible from the seed


def test_the_windows_before_an_event_can_weigh_more_and_the_trainer_uses_the_weights(cube, tmp_path):
    """approach_weight: the last rows before each demo's release, and the release's first window,
    weigh more in the training loss; the other windows and the validation loss weigh 1."""
    from train.data import approach_weights
    from train.loop import OptimConfig, Trainer

    ev = np.array([0, 0, 0, 0, 1, 1, 0, 0, 1], float)  # two demos' windows one after another
    assert approach_weights(ev, 2, 4.0).tolist() == [1, 1, 4, 4, 4, 1, 4, 4, 4]
    seqs = [q for q in load_sequences(cube, manip_frame="object") if q.release_row > q.grasp_row >= 0][:10]
    tr, va, te = split(len(seqs), 2, 2, 0)
    parts = dict(train=tr, valid=va, test=te)
    pd = phase_data(seqs, parts, "manip", "shifted", True, True, approach=(3, 4.0))
    n_events = sum(int(labelled_windows([seqs[i]], "manip")[2].max()) for i in tr)
    assert (pd.train_weight == 4.0).sum() == 4 * n_events and len(pd.train_weight) == len(pd.x["train"])
    assert phase_data(seqs, parts, "manip", "shifted", True, True).train_weight is None
    t = Trainer(
        "manip",
        ModelConfig(hidden=8, event_head=True, residual=True),
        OptimConfig(batch_size=1024),
        pd,
        0,
        tmp_path,
        progress=False,
    )
    order = np.arange(len(pd.x["train"]))
    _, _, w = next(t._batches(pd.x["train"], pd.y["train"], order, pd.train_weight))
    np.testing.assert_array_equal(np.asarray(w)[: len(order)], pd.train_weight[:1024])


def test_scaler_is_fitted_on_the_training_demos_only(cube):
    seqs = load_sequences(cube)
    tr, va, te = split(len(seqs), 20, 18, 0)
    pd = phase_data(seqs, dict(train=tr, valid=va, test=te), "reach", "shifted")
    assert pd.x["train"].min() >= -1e-6 and pd.x["train"].max() <= 1 + 1e-6
    raw = np.concatenate([seqs[i].reach for i in tr])
    np.testing.assert_allclose(pd.scaler.lo, raw.min(0), rtol=1e-6)


def test_a_trainer_fine_tunes_from_given_parameters_or_refuses_ones_that_do_not_fit(cube, tmp_path):
    """eval.dagger --fine-tune: a round's manip net starts from the previous round's parameters (its
    loss is that net's, not a fresh initialisation's); parameters of another architecture are refused."""
    from train.loop import OptimConfig, Trainer

    seqs = load_sequences(cube)
    tr, va, te = split(len(seqs), 20, 18, 0)
    pd = phase_data(seqs, dict(train=tr, valid=va, test=te), "reach", "shifted")
    cfg, opt = ModelConfig(hidden=8), OptimConfig(max_epochs=2, batch_size=256)
    first = Trainer("reach", cfg, opt, pd, 0, tmp_path / "a", progress=False)
    params, _ = first.fit()
    again = Trainer("reach", cfg, opt, pd, 5, tmp_path / "b", progress=False, init_params=params)
    start = again.init_state()["params"]
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(start), jax.tree.leaves(params)))
    fresh = Trainer("reach", cfg, opt, pd, 5, tmp_path / "c", progress=False).init_state()["params"]
    tuned = again.valid_loss(start)
    assert tuned == pytest.approx(first.valid_loss(params)) and tuned < first.valid_loss(fresh)
    with pytest.raises(ValueError, match="do not fit"):
        Trainer(
            "reach", ModelConfig(hidden=16), opt, pd, 0, tmp_path / "d", progress=False, init_params=params
        ).init_state()


@pytest.mark.parametrize("kind", MODEL_KINDS)
def test_every_model_maps_a_window_to_the_next_iteration_inside_scan(kind):
    cfg = ModelConfig(kind=kind, hidden=8, layers=2 if kind == "bc_rnn" else 1, gmm_modes=5 if kind == "bc_rnn" else 0)
    model = build(cfg)
    x = jax.random.uniform(jax.random.PRNGKey(0), (3, WINDOW, 20))
    params = model.init(jax.random.PRNGKey(1), x)

    def step(win, _):
        nxt = predict(cfg, model.apply(params, win))
        return jnp.concatenate([win[:, 1:], nxt[:, None]], axis=1), nxt

    _, outs = jax.jit(lambda w: jax.lax.scan(step, w, None, length=4))(x)
    assert outs.shape == (4, 3, 20) and bool(jnp.all(jnp.isfinite(outs)))
    loss = per_example_loss(cfg, model.apply(params, x), x[:, -1])
    assert loss.shape == (3,) and bool(jnp.all(jnp.isfinite(loss)))


def test_an_ensemble_is_its_members_mean_and_each_member_trains_as_if_alone():
    """model.members: one vmapped program of K nets, each with its own parameters (apart from the
    start), the same window in; prediction, event logit and loss are the members' mean, so a member's
    gradient is its own loss's (over K)."""
    one = ModelConfig(hidden=8, event_head=True, residual=True)
    ens = replace(one, members=3)
    x = jax.random.uniform(jax.random.PRNGKey(0), (4, WINDOW, 20))
    y = jnp.concatenate([x[:, -1], jnp.ones((4, 1))], axis=1)
    params = build(ens).init(jax.random.PRNGKey(1), x)
    raw = build(ens).apply(params, x)
    member = [jax.tree.map(lambda a, k=k: a[k], params) for k in range(3)]
    alone = [build(one).apply(m, x) for m in member]
    assert raw.shape == (4, 3, 21) and all(np.allclose(raw[:, k], alone[k], atol=1e-6) for k in range(3))
    assert not np.allclose(alone[0], alone[1])  # initialised apart
    assert np.allclose(predict(ens, raw), np.mean([predict(one, a) for a in alone], axis=0), atol=1e-6)
    assert np.allclose(event_logit(ens, raw), np.mean([event_logit(one, a) for a in alone], axis=0), atol=1e-6)
    g = jax.grad(lambda p: per_example_loss(ens, build(ens).apply(p, x), y).mean())(params)
    g0 = jax.grad(lambda p: per_example_loss(one, build(one).apply(p, x), y).mean())(member[0])
    assert all(np.allclose(a[0], b / 3, atol=1e-6) for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(g0)))
    with pytest.raises(ValueError, match="members 0"):
        build(replace(one, members=0))


def test_an_ensemble_trains_saves_and_reloads(cube, tmp_path):
    s = run_experiment(
        str(cube), override(PRESETS["small"], TINY + ["model.members=2"]), str(tmp_path / "wd"), progress=False
    )
    assert all(np.isfinite(r["best_valid_loss"]) for r in s["nets"].values())
    t = load_trained(tmp_path / "wd", "manip")
    assert t.model_cfg.members == 2 and jax.tree.leaves(t.params)[0].shape[0] == 2
    assert t.predict_scaled(jnp.zeros((2, WINDOW, 20))).shape == (2, 20)


def test_an_unknown_phase_start_is_refused_by_the_trainer_and_the_loop(tmp_path):
    """One rule, one check (train.data.check_phase_start): the trainer's prefix, the closed loop's
    switch window (eval.policies) and an experiment all refuse a strategy that is not one of the three."""
    from dataclasses import replace

    from eval.policies import switch_window
    from train.data import PHASE_STARTS, prefix_from_reach

    pre, first = np.zeros((WINDOW - 1, 20)), np.ones(20)
    for strategy in PHASE_STARTS:
        assert prefix_from_reach(pre, first, strategy).shape == pre.shape
    with pytest.raises(ValueError, match="unknown phase-start strategy 'shift'.*reach, repeat, shifted"):
        prefix_from_reach(pre, first, "shift")
    with pytest.raises(ValueError, match="unknown phase-start strategy"):
        switch_window(jnp.zeros((WINDOW, 20)), jnp.ones(20), "shift", jnp)
    with pytest.raises(ValueError, match="unknown phase-start strategy"):
        run_experiment(
            str(tmp_path / "no_data"),
            replace(PRESETS["small"], phase_start="shift"),
            str(tmp_path / "wd"),
            progress=False,
        )
    assert not (tmp_path / "wd").exists()  # refused before anything is written


def test_overrides_and_their_errors():
    cfg = override(PRESETS["thesis"], ["model.hidden=32", "optim.lr=0.01", "phase_split=false"])
    assert cfg.model.hidden == 32 and cfg.optim.lr == 0.01 and cfg.phase_split is False
    with pytest.raises(ValueError, match="unknown config key 'hiden'"):
        override(cfg, ["model.hiden=3"])


@pytest.fixture(scope="module")
def tiny_run(cube, tmp_path_factory) -> tuple[Path, dict]:
    """The TINY config trained once, on one device in this process: the next test checks the run, and
    the 4-device and 2-process runs must give its loss curves."""
    wd = tmp_path_factory.mktemp("tiny") / "wd"
    return wd, run_experiment(str(cube), override(PRESETS["small"], TINY), str(wd), progress=False)


def test_experiment_trains_both_nets_and_reloads_them(tiny_run):
    wd, s = tiny_run
    assert set(s["nets"]) == {"reach", "manip"} and s["split"]["test"] == 20
    for net, r in s["nets"].items():
        assert r["epochs"] == 3 and np.isfinite(r["best_valid_loss"]) and r["one_step_test"]["position_rmse_mm"] > 0
        hist = _metrics(wd, net)
        # it learns: the clean validation windows (the training windows are noisy by design)
        assert min(h["valid_loss"] for h in hist[1:]) < hist[0]["valid_loss"], hist
        t = load_trained(wd, net)
        assert t.predict_scaled(jnp.zeros((2, WINDOW, 20))).shape == (2, 20)
    assert (wd / "tensorboard" / "reach").exists()


def test_resume_after_kill_9_equals_an_uninterrupted_run(cube, tmp_path):
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    subprocess.run(_train_cmd(cube, ref, "--set", "optim.max_epochs=6"), env=_env(), check=True, capture_output=True)
    p = subprocess.Popen(
        _train_cmd(cube, cut, "--set", "optim.max_epochs=6"),
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline, log = time.monotonic() + 300, cut / "metrics_reach.jsonl"
    while time.monotonic() < deadline and (not log.exists() or len(log.read_text().splitlines()) < 2):
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert not (cut / "summary.json").exists()
    subprocess.run(
        _train_cmd(cube, cut, "--set", "optim.max_epochs=6", "--resume"), env=_env(), check=True, capture_output=True
    )
    for net in ("reach", "manip"):
        a, b = load_trained(ref, net).params, load_trained(cut, net).params
        for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
            np.testing.assert_array_equal(np.asarray(u), np.asarray(v))
        last = [ocp.CheckpointManager(w / "checkpoints" / net / "last").latest_step() for w in (ref, cut)]
        assert last[0] == last[1] == 6
        assert [r["valid_loss"] for r in _metrics(ref, net)] == [r["valid_loss"] for r in _metrics(cut, net)]


def test_four_virtual_devices_give_the_single_device_loss_curve(cube, tiny_run, tmp_path):
    one, four = tiny_run[0], tmp_path / "four"
    r = subprocess.run(
        _train_cmd(cube, four),
        env=_env(XLA_FLAGS="--xla_force_host_platform_device_count=4"),
        check=True,
        capture_output=True,
        text=True,
    )
    assert json.loads(r.stdout)["devices"] == 4
    for net in ("reach", "manip"):
        a, b = _metrics(one, net), _metrics(four, net)
        np.testing.assert_allclose([m["train_loss"] for m in a], [m["train_loss"] for m in b], rtol=1e-5)
        np.testing.assert_allclose([m["valid_loss"] for m in a], [m["valid_loss"] for m in b], rtol=1e-5)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_processes_train_one_model_together(cube, tiny_run, tmp_path):
    one, two = tiny_run[0], tmp_path / "two"
    port = _free_port()
    procs = [
        subprocess.Popen(
            _train_cmd(cube, two, "--coordinator", f"localhost:{port}", "--num-processes", "2", "--process-id", str(i)),
            env=_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs)
    s = json.loads(outs[0][outs[0].index("{\n") :])  # gloo logs its connections on stdout first
    assert s["processes"] == 2 and s["devices"] == 2
    for net in ("reach", "manip"):
        a, b = _metrics(one, net), _metrics(two, net)
        np.testing.assert_allclose([m["valid_loss"] for m in a], [m["valid_loss"] for m in b], rtol=1e-5)


def test_sweep_does_not_redo_a_finished_condition(cube, tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "train",
        "sweep",
        "--data",
        str(cube),
        "--configs",
        "small,mlp1",
        "--seeds",
        "0",
        "--workdir",
        str(tmp_path),
        "--json",
    ]
    for s in TINY:
        cmd += ["--set", s]
    r1 = json.loads(subprocess.run(cmd, env=_env(), check=True, capture_output=True, text=True).stdout)
    assert len(r1["runs"]) == 2
    done = tmp_path / "cube" / "small" / "seed0" / "summary.json"
    t = done.stat().st_mtime_ns
    r2 = json.loads(subprocess.run(cmd, env=_env(), check=True, capture_output=True, text=True).stdout)
    assert done.stat().st_mtime_ns == t and r2["runs"][0]["nets"] == r1["runs"][0]["nets"]
