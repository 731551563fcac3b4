"""Every task x hand scene: builds, names, keyframe, collision filtering, MJX-loadable, the grasp weld."""

import itertools

import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_scenes.builder import SceneConfig, build_model, to_xml
from mjx_scenes.control import wrist_rate_limited
from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.hands import HAND_NAMES
from mjx_scenes.mjx_sim import contact_slots
from mjx_scenes.scene import make_scene
from mjx_scenes.tasks import TASK_NAMES, get_task

ALL = list(itertools.product(TASK_NAMES, HAND_NAMES))
SUPPORTED = {
    mujoco.mjtGeom.mjGEOM_PLANE,
    mujoco.mjtGeom.mjGEOM_BOX,
    mujoco.mjtGeom.mjGEOM_CAPSULE,
    mujoco.mjtGeom.mjGEOM_SPHERE,
    mujoco.mjtGeom.mjGEOM_MESH,
}


def _collides(m, a, b):
    return bool((m.geom_contype[a] & m.geom_conaffinity[b]) or (m.geom_contype[b] & m.geom_conaffinity[a]))


@pytest.mark.parametrize("task,hand", ALL)
def test_scene_builds_with_names_keyframe_and_filtered_collisions(task, hand):
    s = make_scene(task, hand)
    m = s.model
    t = get_task(task)
    for body in (t.object_name, t.target_name, "hand"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body) >= 0
    for site in ("wrist", "palm", "object", "target", "goal", "thumb_tip", "index_tip"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
    assert m.key("home") is not None and m.ncam == 2
    obj = s.object_geom_mask
    hand_geoms = np.isin(
        m.geom_bodyid,
        [
            b
            for b in range(m.nbody)
            if b != 0 and not obj[m.geom_bodyid == b].any() and b not in (m.geom_bodyid[s.target_geom_mask])
        ],
    ) & (m.geom_contype > 0)
    env = (m.geom_bodyid == 0) | s.target_geom_mask
    for a in range(m.ngeom):
        assert int(m.geom_type[a]) in {int(g) for g in SUPPORTED}
        for b in range(a + 1, m.ngeom):
            pair = _collides(m, a, b)
            if obj[a] != obj[b] and (obj[a] or obj[b]):
                other = b if obj[a] else a
                assert pair == (m.geom_contype[other] > 0), (m.geom(a).name, m.geom(b).name)
            else:
                assert not pair, (m.geom(a).name, m.geom(b).name)  # hand-hand, hand-env, env-env never
    assert hand_geoms.any() and env.any()
    # Settles without blowing up: the object rests where it was spawned.
    sim = CpuSim(s)
    for _ in range(200):
        mujoco.mj_step(sim.model, sim.data)
    assert np.all(np.isfinite(sim.data.qpos))
    np.testing.assert_allclose(sim.object_pose()[0], t.object_pos, atol=0.01)


@pytest.mark.parametrize("task,hand", ALL)
def test_scene_loads_in_mjx(task, hand):
    s = make_scene(task, hand)
    mx = mjx.put_model(s.model)
    d = mjx.make_data(mx)
    assert d._impl.contact.dist.shape[0] == contact_slots(s) > 0
    assert contact_slots(s) < 150  # only object pairs allocate slots


def test_unknown_names_and_modes_are_clear_errors():
    with pytest.raises(ValueError, match="unknown task 'hammer'.*hammer_shelf"):
        make_scene("hammer")
    with pytest.raises(ValueError, match="unknown hand"):
        make_scene("cube_slot", "robotiq")
    with pytest.raises(ValueError, match="unknown wrist mode"):
        SceneConfig(wrist="teleport")


def test_a_new_wrist_limit_reuses_the_compiled_model():
    """The wrist limits are controller settings: a scene with other limits has its own config (and so
    its own compiled MJX program, eval.run.reproduction_for) but the very same MjModel; a model
    setting (the timestep) builds a new one."""
    base = make_scene("cube_slot", "skeletal")
    limited = make_scene("cube_slot", "skeletal", SceneConfig(wrist_max_speed=0.5, wrist_max_turn_deg=57.0))
    assert limited.model is base.model
    assert limited is not base and limited.config != base.config
    assert wrist_rate_limited(limited) and not wrist_rate_limited(base)
    assert build_model("cube_slot", "skeletal", SceneConfig(wrist_max_speed=0.25)) is base.model
    # the touch distance is sensed by distance (control.fingertip_touch), so it is no model setting either
    assert build_model("cube_slot", "skeletal", SceneConfig(touch_distance=0.0)) is base.model
    finer = make_scene("cube_slot", "skeletal", SceneConfig(timestep=0.004))
    assert finer.model is not base.model and finer.model.opt.timestep == 0.004


@pytest.mark.parametrize("hand", HAND_NAMES)
def test_hand_qpos_places_the_hand(hand):
    """Scene.hand_qpos: where a reset or a replay writes the hand's world pose (mocap mode's free
    joint, position then quaternion); joints mode has none."""
    from mjx_scenes.frames import yaw_quat

    s = make_scene("cube_slot", hand)
    m, d = s.model, mujoco.MjData(s.model)
    pos, quat = np.array([0.1, -0.2, 0.9]), yaw_quat(0.3)
    d.qpos[s.hand_qpos] = np.concatenate([pos, quat])
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(d.xpos[s.hand_body], pos, atol=1e-12)
    np.testing.assert_allclose(d.xquat[s.hand_body], quat, atol=1e-12)
    assert s.hand_qvel.shape == (6,)
    joints = make_scene("cube_slot", hand, SceneConfig(wrist="joints"))
    assert joints.hand_qpos.size == 0 and joints.wrist_qpos.size == 6


def test_mjcf_export_round_trips():
    xml = to_xml("bottle_base", "vizzy")
    m = mujoco.MjModel.from_xml_string(xml)
    assert m.nbody == build_model("bottle_base", "vizzy").nbody


def test_joints_wrist_mode_builds_and_tracks():
    s = make_scene("cube_slot", "skeletal", SceneConfig(wrist="joints"))
    assert len(s.wrist_actuators) == 6 and s.mocap_id == -1
    sim = CpuSim(s)
    from mjx_scenes.control import Command
    from mjx_scenes.frames import HAND_REST_QUAT

    target = np.add(s.task.object_pos, [0.05, -0.2, 0.15])
    for _ in range(5):
        sim.control_step(Command(target, np.array(HAND_REST_QUAT), np.zeros(13)))
    assert np.linalg.norm(sim.hand_pose()[0] - target) < 0.005


def test_grasp_weld_holds_the_object_and_release_drops_it():
    """Weld switched on at a hand-built grasp keeps the object fixed in the hand; off again, it falls."""
    s = make_scene("cube_slot")
    sim = CpuSim(s)
    from mjx_scenes.control import Command
    from mjx_scenes.frames import HAND_REST_QUAT
    from mjx_scenes.rules import weld_relpose

    pos, quat = sim.object_pose()
    hand = np.array(pos) + [0.0, -0.22, 0.12]  # clear of the (fitted, 5.5 cm) cube
    cmd = Command(hand, np.array(HAND_REST_QUAT), np.zeros(13))
    for _ in range(3):
        sim.control_step(cmd)
    hp, hq = sim.hand_pose()
    rel = weld_relpose(hp, hq, *sim.object_pose())
    sim.state = sim.state._replace(held=np.bool_(True), weld_relpose=rel)  # as the rules do at a grasp
    for z in np.linspace(0.0, 0.2, 11):
        sim.control_step(cmd._replace(wrist_pos=hand + [0, 0, z]))
    hp, hq = sim.hand_pose()
    np.testing.assert_allclose(weld_relpose(hp, hq, *sim.object_pose()), rel, atol=5e-3)  # 2 mm, 0.3 deg
    assert sim.object_pose()[0][2] > pos[2] + 0.18
    sim.state = sim.state._replace(held=np.bool_(False))
    for _ in range(5):
        sim.control_step(cmd._replace(wrist_pos=hand + [0, 0, 0.2]))
    assert sim.object_pose()[0][2] < pos[2] + 0.01


def test_wrist_waypoint_follows_the_command_at_bounded_speed_on_the_short_arc():
    from mjx_scenes.control import Command, wrist_waypoint
    from mjx_scenes.frames import yaw_quat

    p0, q0 = np.zeros(3), yaw_quat(0.0)
    cmd = Command(np.array([0.16, 0.0, -0.12]), -yaw_quat(np.deg2rad(90.0)), np.zeros(13))  # 0.2 m; -q: same turn
    mid = wrist_waypoint(p0, q0, cmd, 0.1, 1.0, 45.0)  # deg/s
    np.testing.assert_allclose(mid.wrist_pos, [0.08, 0.0, -0.06])  # 0.1 m after 0.1 s at 1 m/s
    np.testing.assert_allclose(mid.wrist_quat, yaw_quat(np.deg2rad(4.5)), atol=1e-12)  # 45 deg/s x 0.1 s
    end = wrist_waypoint(p0, q0, cmd, 0.3, 1.0, 360.0)  # 0.3 m and 108 deg: both reached
    np.testing.assert_array_equal(end.wrist_pos, cmd.wrist_pos)  # reached, and held there
    np.testing.assert_array_equal(end.wrist_quat, cmd.wrist_quat)  # the command itself, once reached
    snap = wrist_waypoint(p0, q0, cmd, 0.005, float("inf"), float("inf"))
    np.testing.assert_allclose(snap.wrist_pos, cmd.wrist_pos)


def test_a_gliding_wrist_crosses_the_period_at_the_rows_pace_in_cpu_mujoco():
    """SceneConfig.wrist_glide (human-demo replays): the target is a fraction (k + 1) / n of the way along the
    line and the short arc at substep k, the command itself at the last; in CPU MuJoCo the hand then ends
    the period where a snapping one does, having moved at the rows' pace, not at metres per second."""
    from mjx_scenes.control import Command, period_waypoint
    from mjx_scenes.cpu_sim import CpuSim, home_command
    from mjx_scenes.frames import yaw_quat

    glide = make_scene("cube_slot", "skeletal", SceneConfig(wrist_glide=True))
    assert glide.model is make_scene("cube_slot").model and wrist_rate_limited(glide)
    n = glide.control_period_steps
    p0, q0 = np.zeros(3), yaw_quat(0.0)
    cmd = Command(np.array([0.16, 0.0, -0.12]), -yaw_quat(np.deg2rad(90.0)), np.zeros(13))
    half = period_waypoint(glide, p0, q0, cmd, n // 2 - 1)
    np.testing.assert_allclose(half.wrist_pos, [0.08, 0.0, -0.06])
    np.testing.assert_allclose(half.wrist_quat, yaw_quat(np.deg2rad(45.0)), atol=1e-12)
    end = period_waypoint(glide, p0, q0, cmd, n - 1)
    np.testing.assert_allclose(end.wrist_pos, cmd.wrist_pos)
    with pytest.raises(ValueError, match="infinite speed limits"):
        SceneConfig(wrist_glide=True, wrist_max_speed=1.0)
    first = {}
    for name, scene in (("glide", glide), ("snap", make_scene("cube_slot"))):
        sim = CpuSim(scene)
        home = home_command(scene)
        sim.control_step(home)
        start = sim.hand_pose()[0]
        moved = home._replace(wrist_pos=home.wrist_pos + np.array([0.0, 0.06, 0.0]))  # 6 cm in one row
        sim.control_step(moved, n_substeps=2)  # the period's first 10 ms
        first[name] = float(np.linalg.norm(sim.hand_pose()[0] - start))
        for _ in range(3):
            sim.control_step(moved)
        np.testing.assert_allclose(sim.hand_pose()[0], moved.wrist_pos, atol=2e-3)
    # gliding, 2 substeps' worth of the row is 2/40 of 6 cm (3 mm); snapping, the weld pulls it centimetres
    assert first["glide"] < 0.004 < 0.01 < first["snap"], first


@pytest.mark.parametrize("max_speed", [1.0, float("inf")])
def test_hand_moves_at_the_commands_speed_not_the_welds(max_speed):
    """A 0.2 m step of the command in one 0.2 s period: limited to 1 m/s, the hand is still moving at
    about 1 m/s at the period's end; snapped to (the recorder's default), it got there within a few
    substeps and is at rest."""
    from mjx_scenes.control import Command
    from mjx_scenes.frames import HAND_REST_QUAT

    s = make_scene("cube_slot", "skeletal", SceneConfig(wrist_max_speed=max_speed))
    sim = CpuSim(s)
    start = np.add(s.task.object_pos, [0.0, -0.25, 0.15])
    cmd = Command(start, np.array(HAND_REST_QUAT), np.zeros(13))
    for _ in range(3):
        sim.control_step(cmd)
    sim.control_step(cmd._replace(wrist_pos=start + [0.0, 0.0, 0.2]))
    speed = np.linalg.norm(sim.data.qvel[s.hand_qvel[:3]])  # the free joint's linear velocity (world)
    lag = start[2] + 0.2 - sim.hand_pose()[0][2]
    if np.isfinite(max_speed):  # the weld trails a moving target by about 2 solref time constants x speed (2 cm)
        assert 0.8 < speed < 1.3 and 0.0 < lag < 0.03, (speed, lag)
    else:
        assert speed < 0.1 and abs(lag) < 0.005, (speed, lag)


def test_the_cli_carry_choices_are_the_scene_builders():
    """eval's --carry names the modes without importing mujoco; they must stay builder.CARRY_MODES."""
    from eval.flags import CARRY_MODES as CLI
    from mjx_scenes.builder import CARRY_MODES, SceneConfig

    assert CLI == CARRY_MODES and SceneConfig.carry in CARRY_MODES
    with pytest.raises(ValueError, match="unknown carry mode"):
        SceneConfig(carry="glue")
