"""The grasp / freeze / release rules (thesis-system.md §2.1.2-2.1.4) on hand-built cases, numpy and jax."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_scenes.control import rules_step
from mjx_scenes.frames import quat_conj, quat_mul, quat_rotate
from mjx_scenes.rules import (
    GraspRules,
    GraspState,
    fewest_grasp_channels,
    first_release_row,
    first_step,
    initial_grasp_state,
    letting_go_channels,
    pair_touch,
    sum_sensors,
    touch_weight,
    update_grasp,
)
from mjx_scenes.scene import make_scene

T, I, M, R, L = range(5)
JOINT_FINGERS = np.array([0, 0, 1, 1, 2, 3, 4])  # a toy hand: 2 thumb joints, 2 index, 1 each
POSE = (np.zeros(3), np.array([1.0, 0, 0, 0]))
FAR_TIPS = np.full((5, 3), 1.0)  # the fingertips 1.7 m from the object: only the contacts given can touch


def touch(*fingers):
    t = np.zeros(5, dtype=bool)
    t[list(fingers)] = True
    return t


def step(state, t, channels, targets=None, xp=np):
    targets = np.linspace(0.1, 0.7, 7) if targets is None else targets
    return update_grasp(state, t, channels, targets, JOINT_FINGERS, POSE, POSE, GraspRules(), xp)


def test_weights_thumb_five_others_one():
    assert touch_weight(touch(T)) == 5
    assert touch_weight(touch(I, M, R, L)) == 4
    assert touch_weight(touch(T, L)) == 6


@pytest.mark.parametrize(
    "fingers,grasps",
    [((T,), False), ((I, M, R, L), False), ((T, I), True), ((T, L), True), ((), False), ((T, I, M, R, L), True)],
)
def test_grasp_needs_thumb_and_one_more(fingers, grasps):
    s, _, ev = step(initial_grasp_state(7), touch(*fingers), np.full(13, 500.0))
    assert bool(ev.grasped) == grasps == bool(s.held)


def test_sum_sensors_uses_the_touching_fingers_channels():
    ch = np.arange(13, dtype=float) * 10  # channel k holds 10 k
    assert sum_sensors(ch, touch(T)) == 0 + 10 + 100  # thumb: sensors 0, 1 and PalmArch (10)
    assert sum_sensors(ch, touch(I)) == 20 + 30
    assert sum_sensors(ch, touch(T, L)) == 110 + 80 + 90


def test_freeze_release_and_no_regrasp():
    ch = np.full(13, 600.0)
    s = initial_grasp_state(7)
    s, ft, ev = step(s, touch(T, I), ch, targets=np.full(7, 0.3))
    assert ev.grasped and s.held and s.frozen.tolist() == [True, True, False, False, False]
    assert s.grip_ref == pytest.approx(3 * 600 + 2 * 600)  # thumb (0, 1, 10) + index (2, 3)
    # The glove keeps closing: frozen thumb and index keep 0.3, the others follow.
    s, ft, ev = step(s, touch(T, I), ch, targets=np.full(7, 0.9))
    assert ft.tolist() == [0.3, 0.3, 0.3, 0.3, 0.9, 0.9, 0.9]
    # Touch flickering off does not unfreeze a held finger (the object is fixed to the hand).
    s, ft, ev = step(s, touch(), ch, targets=np.full(7, 0.9))
    assert s.held and ft[:4].tolist() == [0.3] * 4
    # Opening the frozen fingers by exactly 1000 in total is not enough; by more than 1000 releases.
    opened = ch.copy()
    opened[[0, 1, 10, 2, 3]] -= 200.0  # sum drops by 1000
    s, ft, ev = step(s, touch(T, I), opened)
    assert s.held and not ev.released
    opened[0] -= 1.0
    s, ft, ev = step(s, touch(T, I), opened, targets=np.full(7, 0.05))
    assert ev.released and not s.held and s.released and not s.frozen.any()
    assert ft.tolist() == [0.05] * 7  # every finger follows the glove again
    # No re-grasp after the release, whatever touches.
    s, _, ev = step(s, touch(T, I, M), np.full(13, 1000.0))
    assert not ev.grasped and not s.held


def test_the_hand_touches_nothing_while_the_released_object_drops_clear():
    """control.clearing_release / hand_geom_margin: for SceneConfig.release_clear_s after the release (0.2 s =
    40 substeps of 5 ms, counted by the rules' since_release) the hand's geoms get a margin no contact reaches,
    and its tips feel nothing; before and after, the model's margins and touches. No other geom changes, and
    jax under jit gives the same margins."""
    from mjx_scenes.builder import SceneConfig
    from mjx_scenes.control import NO_FORCE_MARGIN, Command, clearing_release, glove_targets, hand_geom_margin

    scene = make_scene("can_box")
    assert scene.config.release_clear_s == SceneConfig().release_clear_s == 0.2
    hand, obj = scene.hand_geom_mask, scene.object_geom_mask
    assert hand.sum() >= 16 and not (hand & obj).any() and not (hand & scene.target_geom_mask).any()
    assert set(scene.tip_geoms[scene.tip_geoms >= 0]) <= set(np.flatnonzero(hand))
    tip, og = int(scene.tip_geoms[1]), int(np.flatnonzero(obj)[0])
    touching = (np.array([[tip, og]]), np.array([-0.004]))  # the index tip 4 mm inside the can
    nj = len(scene.finger_actuators)
    cmd = Command(np.zeros(3), np.array([1.0, 0, 0, 0]), np.full(13, 300.0))
    targets = glove_targets(scene, cmd)
    margin = scene.model.geom_margin
    jit_margin = jax.jit(lambda st: hand_geom_margin(scene, jnp.asarray(margin), st, jnp))
    s = initial_grasp_state(nj)._replace(released=np.bool_(True))  # released on the step before
    for k in range(1, 45):
        s, _, ev = rules_step(scene, s, cmd, targets, *touching, POSE, POSE, np.zeros(nj), np, FAR_TIPS)
        off = k <= 40
        assert int(s.since_release) == k and bool(clearing_release(scene, s)) == off
        m = hand_geom_margin(scene, margin, s)
        np.testing.assert_array_equal(m[~hand], margin[~hand])
        np.testing.assert_array_equal(m[hand], NO_FORCE_MARGIN if off else margin[hand])
        np.testing.assert_allclose(np.asarray(jit_margin(jax.tree.map(jnp.asarray, s))), m)
        assert bool(ev.touch[1]) == (k > 41)  # touches come from the state the step starts with
    held = initial_grasp_state(nj)._replace(held=np.bool_(True))  # held, not released: nothing changes
    np.testing.assert_array_equal(hand_geom_margin(scene, margin, held), margin)
    never = make_scene("can_box", config=SceneConfig(release_clear_s=0.0))
    s = initial_grasp_state(nj)._replace(released=np.bool_(True), since_release=np.int32(1))
    np.testing.assert_array_equal(hand_geom_margin(never, margin, s), margin)


def test_grip_reference_recomputed_when_another_finger_freezes():
    ch = np.full(13, 500.0)
    s, _, _ = step(initial_grasp_state(7), touch(T, I), ch)
    s0 = float(s.grip_ref)
    s, _, _ = step(s, touch(T, I, M), ch)
    assert s.frozen[M] and float(s.grip_ref) == pytest.approx(s0 + 1000.0)
    # Middle's own channels now count: opening it by 1001 releases.
    ch2 = ch.copy()
    ch2[[4, 5]] -= 500.5
    s, _, ev = step(s, touch(T, I, M), ch2)
    assert ev.released


def test_grip_reference_follows_the_grip_up_while_held():
    """A person who squeezes after the grasp and then opens: 1000 below the tightest grip releases, though the
    sum never falls 1000 below its value at the grasp row (Unity re-took S0 on the later contact changes)."""
    s, _, _ = step(initial_grasp_state(7), touch(T, I), np.full(13, 300.0))  # S0 = 5 x 300 = 1500
    squeezed = np.full(13, 500.0)  # 2500 over the frozen channels
    s, _, ev = step(s, touch(T, I), squeezed)
    assert float(s.grip_ref) == pytest.approx(2500.0) and not ev.released
    opened = np.full(13, 299.0)  # 1495: 1005 under the peak, 5 under the grip at the grasp
    s, _, ev = step(s, touch(T, I), opened)
    assert ev.released
    # the rule as read at the grasp row alone (GraspRules(grip_ref_tracks_peak=False)) keeps holding
    at_grasp = GraspRules(grip_ref_tracks_peak=False)
    s2, _, _ = update_grasp(
        initial_grasp_state(7), touch(T, I), np.full(13, 300.0), np.zeros(7), JOINT_FINGERS, POSE, POSE, at_grasp
    )
    for ch in (squeezed, opened):
        s2, _, ev2 = update_grasp(s2, touch(T, I), ch, np.zeros(7), JOINT_FINGERS, POSE, POSE, at_grasp)
    assert not ev2.released and float(s2.grip_ref) == pytest.approx(1500.0)


def test_first_release_row_is_the_rule_over_recorded_sums():
    sums = np.array([0.0, 900.0, 1500.0, 2600.0, 2000.0, 1590.0, 1400.0, 100.0])  # grasp at row 2
    assert first_release_row(sums, 2) == 5  # 1590 < 2600 - 1000, the peak at row 3
    assert first_release_row(sums, 2, GraspRules(grip_ref_tracks_peak=False)) == 7  # 100 < 1500 - 1000
    assert first_release_row(sums[:7], 2, GraspRules(grip_ref_tracks_peak=False)) == -1
    assert first_release_row(sums, 7) == -1  # the grasp on the last row: nothing after it to drop
    assert first_release_row(sums, 8) == -1 and first_release_row(sums, -1) == -1  # past the end; never grasped
    # the same rows through update_grasp, one step per row, release on the same row
    s, rows = initial_grasp_state(7), []
    for r, v in enumerate(sums[2:], start=2):
        s, _, ev = step(s, touch(T, I), np.full(13, v / 5.0))
        rows += [r] if ev.released else []
    assert rows == [5]


def test_first_step_of_the_grasp_and_release_flags():
    """The step an event first fired, -1 if never: one sequence (a CPU loop's list) or (B, T) logs."""
    assert first_step([False, False, True, True]) == 2 and isinstance(first_step([True]), int)
    assert first_step([False, False]) == -1 and first_step([]) == -1
    logs = np.array([[0, 1, 0, 1], [0, 0, 0, 0], [1, 0, 0, 0]], bool)
    np.testing.assert_array_equal(first_step(logs), [1, -1, 0])
    np.testing.assert_array_equal(first_step(np.zeros((3, 0), bool)), [-1, -1, -1])


def test_a_fresh_grasp_state_welds_at_the_identity_pose():
    s = initial_grasp_state(4)
    np.testing.assert_array_equal(s.weld_relpose, [0, 0, 0, 1, 0, 0, 0])
    assert not bool(s.held) and not bool(s.released) and s.frozen_targets.shape == (4,)


def test_weld_relpose_is_the_object_in_the_hand_frame():
    hand = (np.array([0.1, 0.2, 0.9]), np.array([np.cos(0.4), 0.0, 0.0, np.sin(0.4)]))
    obj = (np.array([0.15, 0.3, 0.8]), np.array([np.cos(0.1), np.sin(0.1), 0.0, 0.0]))
    s, _, ev = update_grasp(
        initial_grasp_state(7), touch(T, I), np.zeros(13), np.zeros(7), JOINT_FINGERS, hand, obj, GraspRules(), np
    )
    rel = np.asarray(s.weld_relpose)
    np.testing.assert_allclose(hand[0] + quat_rotate(hand[1], rel[:3]), obj[0], atol=1e-12)
    np.testing.assert_allclose(quat_mul(hand[1], rel[3:]), obj[1], atol=1e-12)
    np.testing.assert_allclose(quat_conj(quat_conj(rel[3:])), rel[3:])


def test_single_quaternions_in_numpy_take_python_floats_and_give_the_same_bits():
    """The CPU sim's one-quaternion calls skip numpy's per-call overhead (frames._one_f64); the results must
    be the broadcasting path's to the bit, or CPU recordings and replays would change with the speed-up."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        a, b = rng.normal(size=4) * rng.choice([1e-3, 1.0, 1e3]), rng.normal(size=4)
        q, v = a / np.linalg.norm(a), rng.normal(size=3) * rng.choice([1e-3, 1.0, 10.0])
        assert quat_mul(a, b).tobytes() == quat_mul(a[None], b[None])[0].tobytes()
        assert quat_rotate(q, v).tobytes() == quat_rotate(q[None], v[None])[0].tobytes()
    f32 = quat_mul(a.astype(np.float32), b.astype(np.float32))
    assert f32.dtype == np.float32  # other dtypes keep numpy's path and its dtype


def test_jax_rules_equal_numpy_rules_on_a_random_sequence():
    rng = np.random.default_rng(3)
    seq_touch = rng.random((60, 5)) < 0.35
    seq_ch = rng.uniform(-200, 1200, (60, 13))
    seq_tg = rng.uniform(0, 1, (60, 7))
    jstep = jax.jit(lambda s, t, c, g: update_grasp(s, t, c, g, JOINT_FINGERS, POSE, POSE, GraspRules(), jnp))
    sn, sj = initial_grasp_state(7), jax.tree.map(jnp.asarray, initial_grasp_state(7, jnp))
    events = 0
    for t, c, g in zip(seq_touch, seq_ch, seq_tg):
        sn, fn, en = update_grasp(sn, t, c, g, JOINT_FINGERS, POSE, POSE, GraspRules(), np)
        sj, fj, ej = jstep(sj, t, c, g)
        for a, b in zip(sn, sj):
            np.testing.assert_allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(fn, fj, rtol=1e-5, atol=1e-6)
        assert bool(en.grasped) == bool(ej.grasped) and bool(en.released) == bool(ej.released)
        events += bool(en.grasped) + bool(en.released)
    assert events >= 1  # the sequence exercises the rules


def test_rules_vmap_over_a_batch():
    batch = jax.tree.map(lambda x: jnp.stack([x, x]), initial_grasp_state(7, jnp))
    t = jnp.asarray(np.stack([touch(T), touch(T, M)]))
    s, _, ev = jax.vmap(
        lambda s, t: update_grasp(s, t, jnp.zeros(13), jnp.zeros(7), JOINT_FINGERS, POSE, POSE, GraspRules(), jnp)
    )(batch, t)
    assert np.asarray(ev.grasped).tolist() == [False, True]


def test_pair_touch_on_built_contacts():
    mask = np.zeros(10, dtype=bool)
    mask[[7, 8]] = True  # object geoms
    tips = np.array([1, 2, 3, -1, 5])
    geom = np.array([[1, 7], [8, 3], [2, 4], [5, 8]])
    dist = np.array([0.001, -0.002, -0.01, 0.004])  # tip 2 touches a non-object geom; tip 5 is too far
    assert pair_touch(geom, dist, tips, mask, 0.002).tolist() == [True, False, True, False, False]
    assert pair_touch(np.zeros((0, 2), int), np.zeros(0), tips, mask, 0.002).tolist() == [False] * 5


def test_numpy_fast_path_matches_full_rules():
    scene = make_scene("cube_slot")
    nj = len(scene.finger_actuators)
    state = initial_grasp_state(nj)
    from mjx_scenes.control import Command, glove_targets

    cmd = Command(np.zeros(3), np.array([1.0, 0, 0, 0]), np.full(13, 300.0))
    targets = glove_targets(scene, cmd)
    empty = (np.zeros((0, 2), dtype=np.int32), np.zeros(0))
    fast = rules_step(scene, state, cmd, targets, *empty, POSE, POSE, np.zeros(nj), np, FAR_TIPS)
    full = update_grasp(
        state, np.zeros(5, bool), cmd.channels, targets, scene.cmap.joint_fingers, POSE, POSE, scene.rules, np
    )
    for a, b in zip(fast[0], full[0]):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(fast[1], full[1])
    assert isinstance(state, GraspState)


def test_a_light_grip_is_let_go_only_by_channels_below_the_data_range():
    """A thumb + index pinch with its five summed channels at 198 (S0 = 990) cannot drop 1000 below S0 with
    channels in 0..1000: opening to 0 leaves it held. letting_go_channels (the grounded loop's release
    command) goes below 0 where needed and the rule fires, for any grasp set, numpy and jax; a firm grip
    (S0 = 4000) is let go by its open channels as before, which it leaves unchanged."""
    assert fewest_grasp_channels() == 5 and fewest_grasp_channels(GraspRules(grasp_threshold=7.0)) == 7
    grip = np.full(13, 198.0)
    s0 = initial_grasp_state(7)
    held, _, ev = step(s0, touch(T, I), grip)
    assert bool(ev.grasped) and float(held.grip_ref) == pytest.approx(990.0)
    opened, _, ev = step(held, touch(), np.zeros(13))
    assert bool(opened.held) and not bool(ev.released)  # fully open, still held: 0 > 990 - 1000
    for xp in (np, jnp):
        let_go = letting_go_channels(grip, np.zeros(13), xp=xp)
        out, _, ev = step(held, touch(), np.asarray(let_go))
        assert bool(ev.released) and not bool(out.held)
    for fingers in [(T, I), (T, M, R), (T, I, M, R, L)]:  # any frozen set: the drop passes the rule
        g = np.full(13, 500.0)
        h, _, _ = step(s0, touch(*fingers), g)
        _, _, ev = step(h, touch(), letting_go_channels(g, np.full(13, 400.0)))
        assert bool(ev.released), fingers
    firm, open_ch = np.full(13, 800.0), np.full(13, 50.0)
    np.testing.assert_array_equal(letting_go_channels(firm, open_ch), open_ch)


def test_part_distances_agree_in_numpy_and_jax_on_every_task_object():
    """The touch within SceneConfig.touch_distance reads mjx_scenes.part_distance in both simulators: the same
    signed distances under jit, negative at each part's centre, and the box's exact on its faces."""
    from mjx_scenes.part_distance import object_distance
    from mjx_scenes.tasks import TASK_NAMES, get_task

    rng = np.random.default_rng(0)
    for name in TASK_NAMES:
        parts = get_task(name).object_parts
        pts = np.concatenate([np.asarray(p.pos) + rng.normal(0, 0.04, (64, 3)) for p in parts])
        want = object_distance(pts, parts)
        got = jax.jit(lambda x, parts=parts: object_distance(x, parts, jnp))(jnp.asarray(pts, jnp.float32))
        np.testing.assert_allclose(np.asarray(got), want, atol=1e-6)
        for p in parts:
            assert object_distance(np.asarray(p.pos), (p,)) < 0, (name, p.name)
    knife = get_task("knife_base")
    handle = next(p for p in knife.object_parts if p.name == "handle")
    top = np.asarray(handle.pos) + quat_rotate(np.asarray(handle.quat), np.array([0.0, 0.0, handle.size[2] + 0.004]))
    assert object_distance(top, (handle,)) == pytest.approx(0.004, abs=1e-9)


def test_touch_distance_senses_tips_near_a_box_object_without_a_contact():
    """knife_base's parts are boxes, for which MJX reports no distance to a separated sphere (so no contact
    margin could reach them): a tip whose surface is 4 mm above the handle touches within 5 mm, not within 3 mm,
    in numpy and under jit; the tips carry no margin (nothing pushes from afar); and a rules step without the
    tips' positions is refused rather than silently touching less."""
    from mjx_scenes.builder import SceneConfig
    from mjx_scenes.control import Command, fingertip_touch, glove_targets

    no_contacts = (np.zeros((0, 2), dtype=np.int32), np.zeros(0))
    base = make_scene("knife_base")
    handle = next(p for p in base.task.object_parts if p.name == "handle")
    up = quat_rotate(np.asarray(handle.quat), np.array([0.0, 0.0, 1.0]))
    r = base.hand.tip_radius
    tips = np.tile(np.asarray(handle.pos) + up * (handle.size[2] + r + 0.004), (5, 1))
    tips[2:] += up * 0.05  # middle, ring, little 5 cm higher: never touching
    for td, want in ((0.0, [0, 0, 0, 0, 0]), (0.003, [0, 0, 0, 0, 0]), (0.005, [1, 1, 0, 0, 0])):
        scene = make_scene("knife_base", config=SceneConfig(touch_distance=td))
        assert not scene.model.geom_margin[scene.tip_geoms].any()
        got = fingertip_touch(scene, *no_contacts, np, tips)
        np.testing.assert_array_equal(got, np.array(want, bool))
        jitted = jax.jit(lambda t, s=scene: fingertip_touch(s, jnp.zeros((1, 2), jnp.int32), jnp.ones(1), jnp, t))
        np.testing.assert_array_equal(np.asarray(jitted(jnp.asarray(tips, jnp.float32))), got)
    nj = len(scene.finger_actuators)
    cmd = Command(np.zeros(3), np.array([1.0, 0, 0, 0]), np.full(13, 300.0))
    with pytest.raises(ValueError, match="tips_in_object_frame"):
        rules_step(
            scene, initial_grasp_state(nj), cmd, glove_targets(scene, cmd), *no_contacts, POSE, POSE, np.zeros(nj)
        )
