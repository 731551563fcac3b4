"""The closed loop's pieces: the policy interface (a new family plugs into both evaluators), the
event labels the heads learn from, the grounded loop's close/release decisions, and the train/eval
agreement on the manip net's first window and on residual predictions."""

from __future__ import annotations

import argparse

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eval.policies import GroundedLoop, LoopCarry, Observation, ThesisLoop, switch_window
from eval.reproduce import (
    BatchedReproduction,
    cpu_reproduction,
    load_policy,
    policy_arrays,
    predict_next,
)
from eval.run import EvalConfig, eval_scene, start_windows
from mjx_scenes.control import Command
from mjx_scenes.cpu_sim import CpuSim
from record.iteration import CHANNELS, DELTA_P, QUAT
from train.data import (
    WINDOW,
    closing_row_of,
    labelled_windows,
    load_sequences,
    next_from_lead,
    phase_rows,
    release_row_of,
    to_absolute,
)
from train.experiment import PRESETS, load_trained, override


@pytest.fixture(scope="module")
def trained(trained_cube):
    return trained_cube


def test_event_labels_on_real_demos(trained):
    """The close label starts within the last rows before the grasp, the release after it, on the
    human's own demos (channels noisy, no touch flags)."""
    seqs = load_sequences(trained / "cube")
    grasped = [s for s in seqs if s.grasp_row > 0]
    closing = [(s.closing_row, s.grasp_row) for s in grasped if s.closing_row >= 0]
    release = [(s.release_row, s.grasp_row) for s in grasped if s.release_row >= 0]
    assert len(closing) > 0.8 * len(grasped) and len(release) > 0.5 * len(grasped), (len(closing), len(release))
    assert all(0 <= c <= g for c, g in closing)
    assert all(r > g for r, g in release)


def test_a_lead_label_is_the_pose_rows_ahead_and_the_loop_moves_a_share_of_the_way(trained):
    """model.lead: the label's pose is the demo's `lead` rows ahead (the channels the next row's),
    and the loop's next pose is 1/lead of the way to it, which at a steady speed is the demo's step."""
    seqs = load_sequences(trained / "cube")[:4]
    x1, y1, l1 = labelled_windows(seqs, "reach")
    x5, y5, l5 = labelled_windows(seqs, "reach", lead=5)
    assert np.array_equal(x1, x5) and np.array_equal(l1, l5) and np.array_equal(y1[:, CHANNELS], y5[:, CHANNELS])
    rows = seqs[0].reach
    assert np.array_equal(y5[0, 13:], rows[WINDOW + 4, 13:]) and np.array_equal(y5[-1, 13:], seqs[-1].reach[-1, 13:])
    last = np.r_[np.zeros(13), 0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0]
    far = last + np.r_[np.full(13, 7.0), 5 * np.array([0.01, -0.02, 0.0]), np.zeros(4)]
    nxt = next_from_lead(far, last, 5)
    assert np.allclose(nxt[DELTA_P], last[DELTA_P] + [0.01, -0.02, 0.0]) and np.array_equal(
        nxt[CHANNELS], far[CHANNELS]
    )
    assert np.array_equal(next_from_lead(far, last, 1), far)
    with pytest.raises(ValueError, match="lead"):
        labelled_windows(seqs, "reach", lead=0)


def test_event_rows_follow_the_thesis_rule_on_constructed_channels():
    ch = np.full((12, 13), 100.0)
    ch[5:, :4] = [[200, 200, 300, 300]] * 7  # thumb (0, 1) and index (2, 3) close over rows 5..6
    ch[6:, :4] = 500.0
    touch = np.zeros((12, 5), np.int8)
    touch[7] = [1, 1, 0, 0, 0]
    assert closing_row_of(ch, 7) == 5  # a quarter of the way from 100 to 500 is first passed at row 5
    ch[10:, [0, 1, 2, 3, 10]] = 0.0  # thumb + index open: the sum over (0, 1, 10) + (2, 3) drops by 2100
    assert release_row_of(ch, touch, 7) == 10
    assert closing_row_of(np.full((8, 13), 100.0), 5) == -1  # never closed
    assert release_row_of(ch, touch, -1) == -1


def test_switch_window_is_the_trainers_first_manip_window(trained):
    """At the grasp the loop builds the manip net's window by the trainer's own rule: the 9 rows
    before the grasp row, then the grasp row in the manip frame (no grasp row twice)."""
    for s in load_sequences(trained / "cube")[:20]:
        if s.grasp_row < WINDOW or len(s.manip) < 2:
            continue
        for strategy in ("reach", "repeat", "shifted"):
            rows, _ = phase_rows(s, "manip", strategy)
            win = switch_window(jnp.asarray(s.reach[-WINDOW:]), jnp.asarray(s.manip[0]), strategy, jnp)
            np.testing.assert_allclose(np.asarray(win), rows[:WINDOW], atol=1e-5)


def test_residual_prediction_agrees_between_trainer_and_evaluator(trained):
    net = load_trained(trained / "run", "reach")
    assert net.model_cfg.residual and net.step_scale is not None and net.model_cfg.event_head
    seq = load_sequences(trained / "cube")[0]
    win = seq.reach[:WINDOW].astype(np.float32)
    x = net.scaler.scale(win)[None]
    ours = np.asarray(predict_next(net, jnp.asarray(win)))
    theirs = net.scaler.unscale(np.asarray(net.predict_scaled(jnp.asarray(x)))[0])
    np.testing.assert_allclose(ours, theirs, rtol=1e-4, atol=1e-4)
    # a residual output of zero is "stay": the window's last row
    np.testing.assert_allclose(to_absolute(np.zeros((1, 20)), x, net.step_scale)[0, 13:], x[0, -1, 13:])


@dataclass(frozen=True)
class HoldStill:
    """A policy family the evaluator has never seen: the hand stays where it starts, open."""

    convention: str = "thesis"
    name: str = "hold_still"

    def init(self, params: Any, win0: Any) -> Any:
        return jnp.asarray(0)

    def act(self, params: Any, carry: Any, obs: Observation) -> tuple[Command, Any]:
        return Command(obs.hand_pos, obs.hand_quat, jnp.zeros(13, jnp.float32)), carry + 1


def test_a_new_policy_family_plugs_into_both_evaluators(trained):
    """No evaluator change: MJX (batched) and CPU MuJoCo run a policy function they are given."""
    cfg = EvalConfig(n=2, batch=2, horizon=6)
    scene = eval_scene("cube_slot", "skeletal", cfg)
    policy = load_policy(str(trained / "run"), str(trained / "cube"))
    from record.dataset import Dataset

    wins, _ = start_windows(str(trained / "cube"), Dataset(trained / "cube").names()[:2], "thesis")
    pos = np.array([[0.0, 0.0, 0.7635], [0.05, -0.05, 0.7635]], np.float32)
    quat = np.tile(np.array([1.0, 0, 0, 0], np.float32), (2, 1))
    repro = BatchedReproduction(scene, HoldStill(), cfg.horizon)
    env, logs, goal = repro.run(policy_arrays(policy), jnp.asarray(pos), jnp.asarray(quat), jnp.asarray(wins))
    assert not np.asarray(logs.grasped).any() and not np.asarray(goal.success).any()
    np.testing.assert_allclose(np.asarray(logs.obj_pos)[:, -1, :2], pos[:, :2], atol=2e-3)  # untouched
    hand = np.asarray(logs.hand_pos)
    np.testing.assert_allclose(hand[:, -1], hand[:, 0], atol=2e-3)  # the hand held still
    cpu_policy = type(policy)(**{**policy.__dict__, "loop": HoldStill()})
    r = cpu_reproduction(
        CpuSim(scene),
        cpu_policy,
        pos[0].astype(float),
        quat[0].astype(float),
        wins[0],
        cfg.horizon,
        jax.jit(HoldStill().act),
    )
    assert r["grasp_step"] == -1 and not r["goal"].success


def _carry(loop: ThesisLoop, arrays: Any, win: np.ndarray, phase: bool) -> LoopCarry:
    c = loop.init(arrays, jnp.asarray(win))
    return c._replace(
        fresh=jnp.asarray(False),
        phase=jnp.asarray(phase),
        grip=jnp.full(13, 600.0),
        last_hand=jnp.zeros(3),
        last_obj=jnp.zeros(3),
    )


def _obs(channels: float) -> Observation:
    z = jnp.zeros(3, jnp.float32)
    q = jnp.asarray([1.0, 0, 0, 0], jnp.float32)
    return Observation(
        z, q, z, q, jnp.asarray(False), jnp.asarray(True), jnp.zeros(5, bool), jnp.full(13, channels, jnp.float32)
    )


def _with_event_bias(arrays: Any, net: str, bias: float) -> Any:
    params = jax.tree.map(lambda x: x, getattr(arrays, net))
    head = params["params"]["head"]
    head["bias"] = head["bias"].at[-1].set(bias)  # the event logit is the head's last output
    head["kernel"] = head["kernel"].at[:, -1].set(0.0)
    return arrays._replace(**{net: params})


def test_the_release_is_a_decision_of_the_manip_net(trained):
    """Held, the grounded loop keeps the grip whatever the net's channels say, until the release head
    fires (and the object is still); then the hand opens to the manip data's most open channels and
    the wrist holds. The thesis loop commands the predicted channels."""
    policy = load_policy(str(trained / "run"), str(trained / "cube"))
    loop = policy.loop
    assert isinstance(loop, GroundedLoop)
    arrays = policy_arrays(policy)
    seq = load_sequences(trained / "cube", manip_frame="object")[0]
    win = np.asarray(phase_rows(seq, "manip")[0][:WINDOW], np.float32)
    act = jax.jit(loop.act)
    keep, c1 = act(_with_event_bias(arrays, "manip", -50.0), _carry(loop, arrays, win, True), _obs(600.0))
    np.testing.assert_allclose(np.asarray(keep.channels), 600.0)  # the grip, held
    assert not bool(c1.release)
    let_go, c2 = act(_with_event_bias(arrays, "manip", 50.0), _carry(loop, arrays, win, True), _obs(600.0))
    assert bool(c2.release)
    np.testing.assert_allclose(np.asarray(let_go.channels), np.asarray(arrays.manip_lo)[CHANNELS], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(let_go.wrist_pos), 0.0, atol=1e-6)  # held where it was
    thesis = ThesisLoop(loop.reach_cfg, loop.manip_cfg, loop.convention, loop.phase_start, loop.manip_frame)
    cmd, _ = jax.jit(thesis.act)(arrays, _carry(thesis, arrays, win, True), _obs(600.0))
    it, _ = thesis.predict(arrays, thesis.observe(arrays, _carry(thesis, arrays, win, True), _obs(600.0)))
    np.testing.assert_allclose(np.asarray(cmd.channels), np.asarray(it)[CHANNELS], rtol=1e-5)


def test_reaching_closes_on_the_reach_nets_decision(trained):
    """Reaching, the fingers keep their preshape until the close head fires; then they close towards
    the grip, and a finger that touches stops."""
    policy = load_policy(str(trained / "run"), str(trained / "cube"))
    loop, arrays = policy.loop, policy_arrays(policy)
    win = np.asarray(load_sequences(trained / "cube")[0].reach[:WINDOW], np.float32)
    act = jax.jit(loop.act)
    obs = _obs(100.0)._replace(held=jnp.asarray(False))
    cmd, c = act(_with_event_bias(arrays, "reach", -50.0), _carry(loop, arrays, win, False), obs)
    np.testing.assert_allclose(np.asarray(cmd.channels), 100.0) and not bool(c.close)
    cmd, c = act(
        _with_event_bias(arrays, "reach", 50.0),
        _carry(loop, arrays, win, False),
        obs._replace(touch=jnp.asarray([True, False, False, False, False])),
    )
    ch, grip = np.asarray(cmd.channels), np.asarray(arrays.grip)
    assert bool(c.close)
    np.testing.assert_allclose(ch[[0, 1, 10]], 100.0)  # the thumb touches: it stops
    np.testing.assert_allclose(ch[[2, 3]], 100.0 + 0.5 * (grip[[2, 3]] - 100.0), rtol=1e-5)  # the index closes on


def test_a_latched_decision_made_while_moving_holds_the_wrist_and_fires_once_still(trained):
    """latch_close: the close head fires while the hand still moves (5 cm in the last step). Unlatched
    the decision is lost when the head falls again; latched, the wrist holds where it was decided and
    the closing starts on the first step the hand is still, whatever the head says by then."""
    import dataclasses

    policy = load_policy(str(trained / "run"), str(trained / "cube"))
    plain, arrays = policy.loop, policy_arrays(policy)
    latched = dataclasses.replace(plain, latch_close=True)
    win = np.asarray(load_sequences(trained / "cube")[0].reach[:WINDOW], np.float32)
    moving = _obs(100.0)._replace(held=jnp.asarray(False), hand_pos=jnp.asarray([0.05, 0.0, 0.0], jnp.float32))
    on, off = _with_event_bias(arrays, "reach", 50.0), _with_event_bias(arrays, "reach", -50.0)
    for loop in (plain, latched):
        act = jax.jit(loop.act)
        cmd, c = act(on, _carry(loop, arrays, win, False), moving)
        assert not bool(c.close)  # moving: no event yet
        assert bool(c.armed[0]) == (loop is latched)
        if loop is latched:
            np.testing.assert_allclose(np.asarray(cmd.wrist_pos), [0.05, 0.0, 0.0], atol=1e-6)  # holds there
        still = moving._replace(hand_pos=jnp.asarray(c.last_hand))
        cmd, c = act(off, c, still)  # the head has fallen; the hand came to rest
        assert bool(c.close) == (loop is latched)
        ch = np.asarray(cmd.channels)
        assert (ch[[2, 3]] > 100.0 + 1.0).all() == (loop is latched)  # latched: the index closes
    # the evaluator's flags reach the loop (eval ... --latch-release), and the thesis' loop refuses them
    from eval.__main__ import _eval_flags, eval_config
    from eval.policies import make_policy

    ap = argparse.ArgumentParser()
    _eval_flags(ap)
    cfg = eval_config(ap.parse_args(["--latch-release"]))
    assert cfg.latch_release and not cfg.latch_close
    loop = load_policy(str(trained / "run"), str(trained / "cube"), latch=(cfg.latch_close, cfg.latch_release)).loop
    assert loop.latch_release and not loop.latch_close
    with pytest.raises(ValueError, match="grounded"):
        make_policy("thesis", plain.reach_cfg, plain.manip_cfg, "thesis", "shifted", latch=(False, True))


@pytest.mark.timeout(900)
def test_per_net_model_fields_and_the_rows_a_net_sees():
    """net_overrides sets a model field for one net only; model.history hides the older rows (the
    window keeps its 10 rows: the oldest seen one stands in for the hidden ones)."""
    from train.experiment import net_model
    from train.models import visible

    cfg = override(PRESETS["small"], ["net_overrides=manip:history=3,lead=2"])
    m, r = net_model(cfg, "manip"), net_model(cfg, "reach")
    assert (m.history, m.lead, r.history, r.lead) == (3, 2, 10, 1) and m.event_head and m.residual
    with pytest.raises(ValueError, match="net_overrides"):
        net_model(override(PRESETS["small"], ["net_overrides=hand:history=3"]), "manip")
    with pytest.raises(ValueError, match="unknown config key"):
        net_model(override(PRESETS["small"], ["net_overrides=manip:histroy=3"]), "manip")
    x = jnp.arange(2 * WINDOW * 20, dtype=jnp.float32).reshape(2, WINDOW, 20)
    v = np.asarray(visible(x, "all", 3))
    assert np.array_equal(v[:, -3:], np.asarray(x[:, -3:])) and (v[:, :-3] == v[:, -3:-2]).all()
    assert np.array_equal(np.asarray(visible(x, "all", WINDOW)), np.asarray(x))
    assert (np.asarray(visible(x, "pose", 1))[:, :, CHANNELS] == 0).all()
    with pytest.raises(ValueError, match="history"):
        visible(x, "all", 0)


def test_dagger_labels_a_demos_own_states_with_its_next_rows(trained):
    """eval.dagger's expert: on the demo's own manip windows the label is the demo's next row (the
    trainer's own label), a state off the path gets the row after the nearest one, searched forward,
    and a window whose quaternion has the other sign gets the label on its side."""
    from eval.dagger import label_rollout, nearest_ahead
    from train.data import manip_prefix

    s = next(q for q in load_sequences(trained / "cube", manip_frame="object") if q.grasp_row > 0 and len(q.manip) > 8)
    rows = np.concatenate([manip_prefix(s, "shifted"), s.manip])
    wins = [rows[i - WINDOW : i] for i in range(WINDOW, WINDOW + 5)]
    x, y, lab = label_rollout(wins, s, ahead=12)
    assert np.allclose(y, s.manip[1:6]) and x.shape == (5, WINDOW, 20) and lab.shape == (5,)
    path = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [0.1, 0, 0]])
    assert nearest_ahead(path, np.array([2.2, 0, 0]), 0, 12) == 2
    assert (
        nearest_ahead(path, np.array([0.1, 0, 0]), 2, 12) == 4 and nearest_ahead(path, np.array([0.1, 0, 0]), 1, 1) == 1
    )
    flipped = wins[0].copy()
    flipped[-1, QUAT] *= -1
    _, yf, _ = label_rollout([flipped], s, ahead=12)
    assert np.allclose(yf[0, QUAT], -s.manip[1, QUAT]) and np.allclose(yf[0, : QUAT.start], s.manip[1, : QUAT.start])


def test_dagger_planner_labels_lead_over_the_release_pose_then_down_and_let_go_there(trained):
    """eval.dagger's place planner, measured on the real cubeFit demos: its goal is where they let go;
    a state far off sideways and low (just picked up) steps straight up, one higher than the demos'
    carry steps level towards the point over the release pose, at the demos' pace; a state over it
    steps straight down; release is labelled only at the release pose."""
    from eval.dagger import place_goal, planner_label
    from train.data import manip_prefix

    seqs = [q for q in load_sequences(trained / "cube", manip_frame="object") if q.grasp_row > 0]
    g = place_goal(seqs)
    rel = [q for q in seqs if q.release_row > q.grasp_row]
    final = np.stack([q.manip[min(q.release_row - q.grasp_row, len(q.manip) - 1), DELTA_P] for q in rel])
    assert np.allclose(g.release_dp, np.median(final, 0)) and abs(np.linalg.norm(g.release_q) - 1) < 1e-9
    assert 0.0 < g.approach <= g.carry < 0.5 and 0.0 < g.step < 0.1 and 0.0 < g.turn < 1.0 and g.carry_side > 0
    s = rel[0]
    win = np.concatenate([manip_prefix(s, "shifted"), s.manip])[:WINDOW].copy()
    far = g.release_dp + np.array([0.3, 0.0, 0.0])  # level with the release pose, 30 cm aside
    win[-1, DELTA_P] = far
    y, lab = planner_label(win, g, near=0.01)
    step = y[DELTA_P] - far
    assert lab == 0.0 and np.allclose(step / g.step, g.up)  # picked up far off: straight up first
    over = g.release_dp + 3 * g.step * g.up
    win[-1, DELTA_P] = over
    y, lab = planner_label(win, g, near=0.01)
    assert lab == 0.0 and np.allclose((y[DELTA_P] - over) / g.step, -g.up)  # straight down
    win[-1, DELTA_P] = g.release_dp + min(0.004, 0.5 * g.step) * g.up  # within near and a step
    y, lab = planner_label(win, g, near=0.01)
    assert lab == 1.0 and np.allclose(y[DELTA_P], g.release_dp)
    assert abs(np.linalg.norm(y[QUAT]) - 1) < 1e-9 and np.allclose(y[CHANNELS], win[-1, CHANNELS])
    high = g.release_dp + (g.carry + 0.05) * g.up + np.array([0.3, 0.0, 0.0])  # higher than the demos' carry
    win[-1, DELTA_P] = high
    y, _ = planner_label(win, g, near=0.01, lead=2)
    step = y[DELTA_P] - high
    assert np.linalg.norm(step) == pytest.approx(2 * g.step) and abs(np.dot(step, g.up)) < 1e-9 and step[0] < 0
    win[-1, QUAT] = -g.release_q
    y, _ = planner_label(win, g, near=0.01)
    assert np.allclose(y[QUAT], -g.release_q)  # on the window's side of the double cover


def test_keyposes_stored_before_the_imported_flag_are_not_servoed_on_their_imported_set(trained, tmp_path):
    """A human set's run trained before Keypose.imported existed stored its keyposes without the flag;
    evaluated on the imported dataset it was trained on, it must not be servoed by default (it was, and a
    session's "default" rows on the thesis' sets then ran the servo)."""
    import json
    import shutil

    run = tmp_path / "run"
    shutil.copytree(trained / "run", run, ignore=shutil.ignore_patterns("tensorboard"))
    for net in ("reach", "manip"):
        f = run / f"model_{net}.json"
        meta = json.loads(f.read_text())
        assert meta["keypose"].pop("imported") is True
        f.write_text(json.dumps(meta))
    assert np.asarray(policy_arrays(load_policy(str(run), str(trained / "cube"))).key_on).tolist() == [0.0, 0.0]
    asked = load_policy(str(run), str(trained / "cube"), keypose_imported=True)
    assert np.asarray(policy_arrays(asked).key_on).tolist() == [1.0, 1.0]


def test_the_keypose_servo_blends_the_wrist_to_the_demos_event_pose_and_arrival_decides(trained):
    """Training stores each net's keypose (the human's hand at the grasp in the cube's frame, at the
    release in the target's); the grounded loop leaves the net's wrist pose alone beyond keypose_far
    of it, blends in between and goes to it within keypose_near; a hand arrived there and still
    decides the event though the head says no, unless keypose_arrive is 0."""
    import dataclasses
    import json

    from mjx_scenes.frames import quat_angle, quat_conj, quat_mul

    meta = json.loads((trained / "run" / "model_reach.json").read_text())
    key = meta["keypose"]
    assert key["demos"] >= 100 and 0 < key["spread_mm"] < 60, key  # the human's grasps: spread, but one place
    assert 0.05 < np.linalg.norm(key["pos"]) < 0.3  # the wrist stands off the cube's centre
    assert json.loads((trained / "run" / "model_manip.json").read_text())["keypose"]["demos"] == key["demos"]
    # the thesis' Unity VE flagged these grasps: no servo unless asked for (--keypose-imported)
    assert key["imported"] and np.asarray(
        policy_arrays(load_policy(str(trained / "run"), str(trained / "cube"))).key_on
    ).tolist() == [0, 0]
    policy = load_policy(str(trained / "run"), str(trained / "cube"), keypose_imported=True)
    loop, arrays = policy.loop, policy_arrays(policy)
    far, near = loop.keypose_far, loop.keypose_near
    assert (far, near) == (0.20, 0.03) and np.asarray(arrays.key_on).tolist() == [1.0, 1.0]
    win = np.asarray(load_sequences(trained / "cube")[0].reach[:WINDOW], np.float32)
    obs = _obs(100.0)._replace(held=jnp.asarray(False), hand_pos=jnp.asarray([0.3, 0.3, 0.3], jnp.float32))
    no = _with_event_bias(arrays, "reach", -50.0)
    carry = _carry(loop, arrays, win, False)._replace(last_hand=obs.hand_pos)
    bare = jax.jit(dataclasses.replace(loop, keypose_far=0.0).act)
    p0 = np.asarray(bare(no, carry, obs)[0].wrist_pos)
    turn = np.asarray([np.cos(0.2), 0.0, 0.0, np.sin(0.2)], np.float32)  # 23 deg about z from identity
    act = jax.jit(loop.act)
    u = np.asarray([0.6, 0.0, 0.8], np.float32)
    for d, share in ((far + 0.05, 0.0), ((far + near) / 2, 0.5), (near - 0.01, 1.0)):
        kp = p0 + d * u  # the object at the origin, unrotated: its frame is the world's
        a = no._replace(reach_key=jnp.asarray(np.concatenate([kp, turn])))
        cmd, c = act(a, carry, obs)
        np.testing.assert_allclose(np.asarray(cmd.wrist_pos), p0 + share * d * u, atol=2e-4)
        if share == 1.0:
            assert float(quat_angle(quat_mul(quat_conj(np.asarray(cmd.wrist_quat, float)), turn))) < 1e-3
        assert not bool(c.close)  # the hand is far from it: no arrival
    off = no._replace(key_on=jnp.asarray([0.0, 0.0]), reach_key=jnp.asarray(np.concatenate([p0 + 0.02 * u, turn])))
    np.testing.assert_allclose(np.asarray(act(off, carry, obs)[0].wrist_pos), p0, atol=1e-6)  # no keypose: no servo
    # the loop's keypose in the world is the stored one put back in each demo's object frame: over the
    # training demos' grasp rows, turned 40 deg about z with their world, it misses their hand by the
    # stored spread (an inverted rotation or product order would not)
    from mjx_scenes.frames import quat_rotate, yaw_quat
    from record.dataset import Dataset

    ds, turn40 = Dataset(trained / "cube"), yaw_quat(np.radians(40.0))
    names = set(json.loads((trained / "run" / "summary.json").read_text())["train_demos"])
    keypose = jax.jit(loop.keypose)
    miss = []
    for e, d in zip(ds.manifest.demos, ds):
        if e["name"] not in names or d.grasp_row < 0:
            continue
        g = d.grasp_row
        at = obs._replace(
            obj_pos=jnp.asarray(quat_rotate(turn40, d.object_pos[g]), jnp.float32),
            obj_quat=jnp.asarray(quat_mul(turn40, d.object_quat[g]), jnp.float32),
        )
        kp_world = np.asarray(keypose(arrays, carry, at)[0])
        miss.append(np.linalg.norm(kp_world - quat_rotate(turn40, d.hand_pos[g])))
    assert len(miss) == key["demos"]
    np.testing.assert_allclose(1000 * np.sqrt(np.mean(np.square(miss))), key["spread_mm"], atol=0.05)
    # arrived: the hand 3 mm from the keypose and still; the head says no
    kp = np.asarray([0.1, -0.15, 0.09], np.float32)
    a = no._replace(reach_key=jnp.asarray(np.concatenate([kp, turn])))
    there = obs._replace(hand_pos=jnp.asarray(kp + [0.003, 0, 0]))
    c0 = carry._replace(last_hand=there.hand_pos)
    assert bool(act(a, c0, there)[1].close)
    assert not bool(jax.jit(dataclasses.replace(loop, keypose_arrive=0.0).act)(a, c0, there)[1].close)
    assert not bool(act(a, c0._replace(last_hand=there.hand_pos - 0.01), there)[1].close)  # still moving
    # with a keypose the head decides only within keypose_far of it: 10 cm beyond, its "yes" is ignored
    yes = _with_event_bias(arrays, "reach", 50.0)
    for off_by, decides in ((far + 0.1, False), (0.05, True)):
        here = obs._replace(hand_pos=jnp.asarray(kp + [off_by, 0, 0]))
        a_yes = yes._replace(reach_key=jnp.asarray(np.concatenate([kp, turn])))
        assert bool(act(a_yes, carry._replace(last_hand=here.hand_pos), here)[1].close) == decides
    # held: arrival at the release keypose (the target's frame) lets go
    m_no = _with_event_bias(arrays, "manip", -50.0)
    tp, tq = np.asarray(arrays.target_pos), np.asarray(arrays.target_quat)

    rk = np.asarray(arrays.manip_key)
    world = tp + quat_rotate(tq, rk[:3])
    assert loop.manip_frame == "object"  # the default design: the release keypose is the held cube's
    held = _obs(600.0)._replace(
        obj_pos=jnp.asarray(world, jnp.float32), hand_pos=jnp.asarray(world + 0.05, jnp.float32)
    )
    cm = _carry(loop, arrays, win, True)._replace(last_hand=held.hand_pos, last_obj=held.obj_pos)
    assert bool(act(m_no, cm, held)[1].release)
    away = held._replace(obj_pos=held.obj_pos + 0.02)
    assert not bool(act(m_no, cm._replace(last_obj=away.obj_pos), away)[1].release)


def test_keypose_flags_reach_the_loop_and_bad_ones_are_refused(trained, capsys):
    """--keypose FAR,NEAR,ARRIVE or off reaches EvalConfig and the loop; bad values are an argparse
    error naming the problem, and the thesis' loop (no servo) refuses settings."""
    from eval.__main__ import _eval_flags, eval_config
    from eval.policies import make_policy
    from eval.run import keypose_of

    ap = argparse.ArgumentParser()
    _eval_flags(ap)
    cfg = eval_config(ap.parse_args(["--keypose", "off"]))
    assert (cfg.keypose_far, cfg.keypose_near, cfg.keypose_arrive) == (0.0, 0.0, 0.0) and not cfg.keypose_imported
    assert eval_config(ap.parse_args(["--keypose-imported"])).keypose_imported
    cfg = eval_config(ap.parse_args(["--keypose", "0.2,0.05,0.01"]))
    loop = load_policy(str(trained / "run"), str(trained / "cube"), keypose=keypose_of(cfg)).loop
    assert (loop.keypose_far, loop.keypose_near, loop.keypose_arrive) == (0.2, 0.05, 0.01)
    assert keypose_of(eval_config(ap.parse_args([]))) is None  # the loop's defaults
    only = eval_config(ap.parse_args(["--keypose", "only"]))
    assert only.keypose_far >= 1000 and only.keypose_near >= 999  # w = 1 anywhere in a workspace
    for bad, says in (("0.03,0.1,0", "near"), ("0.1,0.03", "FAR,NEAR,ARRIVE"), ("0.1,nan,0", "finite")):
        with pytest.raises(SystemExit):
            ap.parse_args(["--keypose", bad])
        assert says in capsys.readouterr().err
    with pytest.raises(ValueError, match="grounded"):
        make_policy("thesis", loop.reach_cfg, loop.manip_cfg, "thesis", "shifted", keypose=(0.0, 0.0, 0.0))
