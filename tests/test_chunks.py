"""Action chunking (model.chunk, ACT's chunks with temporal ensembling): the labels are the demo's
later rows, their residual units make a steady motion one value, the trainer's input noise moves
them as the window's last row moved, and the loop executes the mean of every chunk's prediction for
the step. Real thesis cube demos (a few of them, imported here)."""

from __future__ import annotations

import shutil

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from eval.policies import GroundedLoop, Observation, ensemble_plan, net_outputs
from eval.reproduce import PolicyArrays
from record.import_thesis import import_thesis
from record.iteration import CHANNELS, DELTA_P, N_FEATURES, POSE, QUAT
from train.data import (
    RESIDUAL,
    WINDOW,
    DemoSeq,
    chunk_divisor,
    chunk_to_absolute,
    label_shift_of_last_row,
    labelled_windows,
    load_sequences,
    phase_data,
    split,
)
from train.models import ModelConfig, build, per_example_loss, predict_chunk

from .paths import thesis_demos


@pytest.fixture(scope="module")
def cube(tmp_path_factory):
    """8 of the human's cubeFit demos, imported."""
    root = tmp_path_factory.mktemp("chunks")
    src, folder = thesis_demos() / "cubeFit", root / "src"
    folder.mkdir()
    for n in range(1, 9):
        for part in ("reach", "manip"):
            shutil.copy(src / f"{part}{n}.txt", folder)
    import_thesis(folder, root / "cube", "cube_slot", progress=False)
    return root / "cube"


@pytest.fixture(scope="module")
def seqs(cube):
    return load_sequences(cube)


def test_chunk_labels_are_the_poses_of_the_later_rows(seqs):
    x1, y1, l1 = labelled_windows(seqs, "manip")
    x4, y4, l4 = labelled_windows(seqs, "manip", chunk=4)
    assert np.array_equal(x1, x4) and np.array_equal(l1, l4) and np.array_equal(y1, y4[:, :N_FEATURES])
    assert y4.shape[1] == N_FEATURES + 3 * 7
    # the first manip window's label is the row after the grasp row, its chunk the 3 rows after that
    m = seqs[0].manip
    first = labelled_windows(seqs[:1], "manip", chunk=4)[1]
    np.testing.assert_allclose(first[0, :N_FEATURES], m[1])
    np.testing.assert_allclose(first[0, N_FEATURES:].reshape(3, 7), m[2:5, POSE])
    # the phase's last window repeats its last row where the demo ends sooner
    np.testing.assert_allclose(first[-1, N_FEATURES:].reshape(3, 7), np.tile(m[-1, POSE], (3, 1)))
    with pytest.raises(ValueError, match="chunk"):
        labelled_windows(seqs, "manip", lead=2, chunk=4)
    with pytest.raises(ValueError, match="chunk"):
        build(ModelConfig(hidden=8, chunk=3, gmm_modes=2))


def _data(seqs, chunk):
    tr, va, te = split(len(seqs), 2, 2, 0)
    return phase_data(
        seqs, dict(train=tr, valid=va, test=te), "manip", "shifted", event_head=True, residual=True, chunk=chunk
    )


def test_residual_chunk_units_round_trip_and_follow_the_noisy_last_row(seqs):
    """A chunk's residual labels, turned back into poses, are the later rows (scaled); the label
    shift the trainer applies for input noise on the last row equals relabelling the moved window."""
    pd = _data(seqs, 4)
    x, y = pd.x["train"], pd.y["train"]
    assert y.shape[1] == N_FEATURES + 1 + 3 * 7 and set(np.unique(y[:, N_FEATURES])) <= {0.0, 1.0}
    raw = labelled_windows([seqs[i] for i in split(len(seqs), 2, 2, 0)[0]], "manip", chunk=4)[1]
    later = (raw[:, N_FEATURES:].reshape(-1, 3, 7) - pd.scaler.lo[POSE]) / pd.scaler.span[POSE]
    np.testing.assert_allclose(
        chunk_to_absolute(y[:, N_FEATURES + 1 :].reshape(-1, 3, 7), x, pd.step_scale), later, atol=1e-4
    )
    shift = np.random.default_rng(0).normal(0, 0.02, (len(x), N_FEATURES)).astype(np.float32)
    moved = x.copy()
    moved[:, -1] += shift
    relabelled = y.copy()
    relabelled[:, :N_FEATURES] = np.where(
        RESIDUAL, (pd.scaler.scale(raw[:, :N_FEATURES]) - moved[:, -1]) / pd.step_scale, y[:, :N_FEATURES]
    )
    relabelled[:, N_FEATURES + 1 :] = ((later - moved[:, -1, None, POSE]) / chunk_divisor(4, pd.step_scale)).reshape(
        len(x), -1
    )
    np.testing.assert_allclose(y + label_shift_of_last_row(shift, pd.step_scale, 4, True), relabelled, atol=1e-4)


@pytest.fixture(scope="module")
def chunked(seqs):
    """A chunked net (5 rows) trained briefly on the real demos: (cfg, params, data, first and last loss)."""
    pd = _data(seqs, 5)
    cfg = ModelConfig(hidden=16, event_head=True, residual=True, chunk=5)
    model = build(cfg)
    x, y = jnp.asarray(pd.x["train"]), jnp.asarray(pd.y["train"])
    params = model.init(jax.random.PRNGKey(0), x[:1])

    def loss(p):
        return per_example_loss(cfg, model.apply(p, x), y).mean()

    tx = optax.adam(1e-2)

    @jax.jit
    def step(p, s):
        updates, s = tx.update(jax.grad(loss)(p), s, p)
        return optax.apply_updates(p, updates), s

    state, first = tx.init(params), float(loss(params))
    for _ in range(60):
        params, state = step(params, state)
    return cfg, params, pd, first, float(loss(params))


def test_a_chunked_net_learns_its_labels_and_gives_the_loop_its_chunk(chunked):
    """The chunk's loss term trains the later poses (the loss falls), and the loop's `net_outputs`
    returns the chunk as unscaled poses whose first row is the next iteration's pose."""
    cfg, params, pd, first, last = chunked
    assert last < 0.5 * first
    raw = build(cfg).apply(params, jnp.asarray(pd.x["train"][:3]))
    assert predict_chunk(cfg, raw).shape == (3, 4, 7)
    lo, span = jnp.asarray(pd.scaler.lo), jnp.asarray(pd.scaler.span)
    win = jnp.asarray(pd.scaler.unscale(pd.x["train"][0]))
    it, z, chunk = net_outputs(cfg, params, lo, span, jnp.asarray(pd.step_scale), win)
    assert chunk.shape == (5, 7) and np.allclose(chunk[0], it[POSE]) and np.isfinite(float(z))
    # a window labelled one step only (eval.dagger's): NaN chunk labels count for nothing
    y = jnp.asarray(pd.y["train"][:8])
    one_step = y.at[:, N_FEATURES + 1 :].set(jnp.nan)
    raw = build(cfg).apply(params, jnp.asarray(pd.x["train"][:8]))
    unchunked = ModelConfig(hidden=16, event_head=True, residual=True)
    np.testing.assert_allclose(
        per_example_loss(cfg, raw, one_step),
        per_example_loss(unchunked, raw[:, : N_FEATURES + 1], y[:, : N_FEATURES + 1]),
        rtol=1e-6,
    )
    assert np.all(np.asarray(per_example_loss(cfg, raw, y)) > np.asarray(per_example_loss(cfg, raw, one_step)))


def test_the_loop_executes_the_newest_prediction_unless_asked_to_ensemble(chunked):
    """Two steps from one window: by default the loop's pose is the newest window's next pose both
    times; with temporal_ensemble the second is the mean of the first chunk's second row and the
    second chunk's first row, and the sums start again at the grasp (a new frame)."""
    cfg, params, pd, _, _ = chunked
    lo, span, step = jnp.asarray(pd.scaler.lo), jnp.asarray(pd.scaler.span), jnp.asarray(pd.step_scale)
    q = jnp.asarray([1.0, 0, 0, 0])
    arrays = PolicyArrays(params, params, lo, span, lo, span, q, q, jnp.zeros(3), q, step, step, jnp.zeros(13))
    win = jnp.asarray(pd.scaler.unscale(pd.x["train"][0]))
    _, _, chunk = net_outputs(cfg, params, lo, span, step, win)
    for ensemble in (False, True):
        loop = GroundedLoop(cfg, cfg, "thesis", "shifted", "object", ensemble)
        c = loop.init(arrays, win)
        assert c.plan.shape == (5, 7) and loop.n_plan == 5
        it1, _, c = loop.planned(arrays, c)
        it2, _, c = loop.planned(arrays, c)
        np.testing.assert_allclose(it1[POSE][:3], chunk[0, :3], atol=1e-5)  # the rotation: renormalised when ensembled
        want = (chunk[1] + chunk[0]) / 2 if ensemble else chunk[0]
        np.testing.assert_allclose(it2[POSE][:3], want[:3], atol=1e-5)
        assert np.allclose(c.plan_weight, [2, 2, 2, 2, 1] if ensemble else 0)
    grasp = Observation(
        jnp.zeros(3), q, jnp.zeros(3), q, jnp.asarray(True), jnp.asarray(True), jnp.zeros(5, bool), jnp.full(13, 500.0)
    )
    switched = loop.observe(arrays, c._replace(fresh=jnp.asarray(False)), grasp)
    assert bool(switched.phase) and np.allclose(switched.plan_weight, 0) and np.allclose(switched.plan, 0)


def test_temporal_ensembling_executes_the_mean_of_every_prediction_for_the_step():
    c = 3
    plan, weight = jnp.zeros((c, 7)), jnp.zeros(c)
    q = jnp.array([1.0, 0, 0, 0])
    a = jnp.stack([jnp.concatenate([jnp.array([k, 0, 0.0]), q]) for k in (1, 2, 3)])  # chunk at t: rows t+1..t+3
    pose, plan, weight = ensemble_plan(plan, weight, a, jnp.ones(c))
    assert float(pose[0]) == 1.0 and np.allclose(pose[3:], q)
    b = a.at[:, 0].add(10.0).at[:, 3:].set(-q)  # the next chunk: 10 further, its quaternion of the other sign
    pose, plan, weight = ensemble_plan(plan, weight, b, jnp.ones(c))
    assert np.isclose(float(pose[0]), (2 + 11) / 2) and np.allclose(pose[3:], q)  # -q is q: aligned, not cancelled
    assert np.allclose(weight, [2, 2, 1])
    # a shorter net's padded rows do not count
    pose, plan, weight = ensemble_plan(plan, weight, b, jnp.array([1.0, 0, 0]))
    assert np.isclose(float(pose[0]), (3 + 12 + 11) / 3) and np.allclose(weight, [3, 1, 0])


def test_a_steady_motion_gives_every_row_of_the_chunk_the_one_step_label():
    """chunk_divisor's claim: at a constant speed the residual label of each later row (k + 1 steps
    ahead, divided by k + 1) equals the next row's, so the chunk is learnt at one step's scale."""
    n = 40
    rows = np.zeros((n, N_FEATURES))
    rows[:, DELTA_P.start] = 0.01 * np.arange(n)  # 1 cm a row along x, the rest still
    rows[:, QUAT.start] = 1.0
    rows[:, CHANNELS] = np.linspace(0, 500, n)[:, None]
    seqs = [DemoSeq(f"d{i}", rows + i * 1e-3, 20) for i in range(3)]
    pd = phase_data(
        seqs,
        dict(train=np.array([0]), valid=np.array([1]), test=np.array([2])),
        "manip",
        "shifted",
        residual=True,
        chunk=4,
    )
    y = pd.y["train"]  # the 19 windows of one demo's 20 manip rows
    later = y[:, N_FEATURES:].reshape(len(y), 3, 7)
    steady = slice(0, len(y) - 3)  # where the chunk's rows are all inside the phase (it then repeats its last row)
    assert len(y) == 19 and np.ptp(y[steady, 13]) < 1e-4 * abs(y[0, 13])
    np.testing.assert_allclose(later[steady, :, 0], np.repeat(y[steady, 13:14], 3, axis=1), rtol=1e-4)
    assert later[-1, -1, 0] < 0.5 * y[-1, 13]  # past the end the pose stops: a shorter step per row


def test_dagger_windows_join_a_chunked_run_with_their_chunk_unlabelled(cube, seqs, tmp_path):
    """eval.dagger's one-step labels on a chunked manip net: the rollout windows join the training
    set with NaN chunk columns (masked in the loss), the run's own windows keep theirs."""
    import dataclasses
    import json

    from eval.dagger import augmented_manip_data
    from train.experiment import PRESETS, override

    cfg = override(PRESETS["small"], ["model.chunk=4", "n_test=2", "n_valid=2"])
    (tmp_path / "config.json").write_text(json.dumps(dict(dataclasses.asdict(cfg), data=str(cube))))
    x = np.stack([seqs[0].manip[:WINDOW]] * 3)
    y = np.stack([seqs[0].manip[WINDOW]] * 3)
    _, mcfg, pd = augmented_manip_data(tmp_path, str(cube), [(x, y, np.zeros(3, np.float32))])
    assert mcfg.chunk == 4
    ys = pd.y["train"]
    assert ys.shape[1] == N_FEATURES + 1 + 3 * 7 and pd.y["valid"].shape[1] == ys.shape[1]
    assert np.isnan(ys[-3:, N_FEATURES + 1 :]).all() and not np.isnan(ys[:-3]).any()
    assert np.isfinite(ys[-3:, : N_FEATURES + 1]).all()
