"""Each task's success predicate: true for a placed object, false for near misses; pure and in CPU MuJoCo."""

import mujoco
import numpy as np
import pytest

from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.frames import axis_angle_quat, quat_mul, quat_rotate
from mjx_scenes.scene import make_scene
from mjx_scenes.success import check_goal, goal_origin
from mjx_scenes.tasks import TABLE_TOP_Z, TASK_NAMES, get_task

ZERO = np.zeros(3)


def goal_pose(task_name: str):
    t = get_task(task_name)
    quat = quat_mul(np.asarray(t.grasp.place_rotation), np.asarray(t.object_quat))
    return t, goal_origin(t, quat), quat


@pytest.mark.parametrize("task_name", TASK_NAMES)
def test_placed_object_succeeds_and_near_misses_fail(task_name):
    t, pos, quat = goal_pose(task_name)
    ok = check_goal(t, pos, quat, ZERO, ZERO, False, True)
    assert ok.success and ok.position_error < 1e-9
    tol = np.asarray(t.goal.pos_tol)
    for axis in range(3):
        off = np.zeros(3)
        off[axis] = tol[axis] + 0.005  # just outside the box
        assert not check_goal(t, pos + off, quat, ZERO, ZERO, False, True).success, axis
        off[axis] = tol[axis] - 0.002  # just inside
        assert check_goal(t, pos + off, quat, ZERO, ZERO, False, True).success, axis
    assert not check_goal(t, pos, quat, np.array([0.2, 0, 0]), ZERO, False, True).success  # still moving
    assert not check_goal(t, pos, quat, ZERO, ZERO, True, True).success  # still held
    assert not check_goal(t, pos, quat, ZERO, ZERO, False, False).success  # not touching the target
    g = t.goal
    axis_world = quat_rotate(quat, np.asarray(g.axis))
    tilt_axis = np.cross(axis_world, [0.0, 0.0, 1.0])  # turn the checked axis towards / away from vertical
    tilt_axis = np.array([1.0, 0.0, 0.0]) if np.linalg.norm(tilt_axis) < 1e-6 else tilt_axis / np.linalg.norm(tilt_axis)
    bad_tilt = (g.max_tilt_deg + 10.0) if g.min_tilt_deg == 0.0 else (g.min_tilt_deg - 20.0)
    tilted = quat_mul(axis_angle_quat(tilt_axis, np.deg2rad(bad_tilt)), quat)
    assert not check_goal(t, pos, tilted, ZERO, ZERO, False, True).orientation_ok


def test_the_can_must_lie_on_its_side():
    t, pos, _ = goal_pose("can_box")
    upright = np.asarray(t.object_quat)
    assert not check_goal(t, pos, upright, ZERO, ZERO, False, True).success


def test_fell_off_the_table():
    t, pos, quat = goal_pose("cube_slot")
    fallen = np.array([pos[0], pos[1], TABLE_TOP_Z - 0.3])
    res = check_goal(t, fallen, quat, ZERO, ZERO, False, False)
    assert res.fell_off and not res.success
    outside = np.array([5.0, 0.0, TABLE_TOP_Z + 0.02])
    assert check_goal(t, outside, quat, ZERO, ZERO, False, False).fell_off


def test_batched_goal_check():
    t, pos, quat = goal_pose("mug_base")
    P = np.stack([pos, pos + [0.2, 0, 0]])
    Q = np.stack([quat, quat])
    res = check_goal(t, P, Q, np.zeros((2, 3)), np.zeros((2, 3)), np.array([False, False]), np.array([True, True]))
    assert res.success.tolist() == [True, False]


@pytest.mark.parametrize("task_name", TASK_NAMES)
def test_object_settled_on_its_goal_in_mujoco_succeeds(task_name):
    """Drop the object onto its goal in the simulator: the contacts and rest state make it a success."""
    t, pos, quat = goal_pose(task_name)
    sim = CpuSim(make_scene(task_name))
    sim.reset(pos + [0, 0, 0.005], quat)
    for _ in range(300):  # 1.5 s
        mujoco.mj_step(sim.model, sim.data)
    res = sim.goal()
    assert res.success, res
    # The same object left at its spawn on the table is not a success.
    sim.reset()
    for _ in range(100):
        mujoco.mj_step(sim.model, sim.data)
    assert not sim.goal().success


@pytest.mark.parametrize("turn_deg", [90.0, 180.0])
def test_a_cube_lies_in_its_slot_on_any_face(turn_deg):
    """The cube turned over about a face normal, dropped into its slot in MuJoCo: on any face it is
    in the slot (a cube that tumbled in succeeds). Measured before: reproductions in position to 3 mm
    were "misplaced" at 90 deg, because only the cube's own z axis was checked. On an edge (45 deg)
    it is not."""
    t, _, quat = goal_pose("cube_slot")
    assert len(t.goal.face_axes) == 3 and not get_task("hammer_shelf").goal.face_axes
    # about a face normal of the fitted (45 deg turned) cube: it lies on another face
    turned = quat_mul(quat, axis_angle_quat(np.asarray(t.goal.face_axes[0]), np.deg2rad(turn_deg)))
    sim = CpuSim(make_scene("cube_slot"))
    sim.reset(goal_origin(t, turned) + [0, 0, 0.005], turned)
    for _ in range(300):
        mujoco.mj_step(sim.model, sim.data)
    res = sim.goal()
    assert res.success and res.tilt_deg < 2.0 and res.position_error < 0.005, res
    edge = quat_mul(quat, axis_angle_quat(np.asarray(t.goal.face_axes[0]), np.deg2rad(45.0)))
    on_edge = check_goal(t, goal_origin(t, edge), edge, ZERO, ZERO, False, True)
    assert not on_edge.orientation_ok and on_edge.tilt_deg == pytest.approx(45.0, abs=0.01)
