"""Force closure, the Ferrari-Canny epsilon and the thesis' Qhull files, on cases with known answers."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from eval.grasp_quality import (
    grasp_closure,
    hull_closure,
    lp_closure,
    primitive_wrenches,
    read_qhull_input,
    thesis_qhull_points,
    write_qhull_input,
)


def _disc(angles_deg):
    a = np.radians(np.asarray(angles_deg, float))
    p = np.stack([np.cos(a), np.sin(a)], 1)
    return p, -p  # on the unit disc, normals inward


@pytest.mark.parametrize(
    "theta,mu,closed",
    [
        (150, 0.30, True),
        (150, 0.24, False),
        (120, 0.60, True),
        (120, 0.55, False),
        (180, 0.05, True),
        (180, 0.0, False),
    ],
)
def test_two_frictional_contacts_close_only_above_the_analytic_bound(theta, mu, closed):
    # two contacts theta apart on a disc: closure iff the chord lies inside both cones,
    # i.e. mu > tan((180 - theta) / 2) (tan 15 deg = 0.268, tan 30 deg = 0.577)
    p, n = _disc([0, theta])
    w = primitive_wrenches(p, n, np.zeros(2), mu=mu)
    c = hull_closure(w)
    assert c.force_closure is closed and lp_closure(w) is closed, (c, mu, np.tan(np.radians((180 - theta) / 2)))
    assert (c.epsilon > 0) is closed


def test_two_antipodal_point_contacts_on_a_sphere_are_not_closure_in_3d():
    # point contacts cannot resist a torque about the axis joining them: the wrenches span 5 dimensions
    p = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    c = grasp_closure(p, -p, np.zeros(3), mu=0.8)
    assert not c.force_closure and c.rank == 5 and "rank 5" in c.reason


def test_three_contacts_on_a_sphere_equator_close_with_friction_not_without():
    p, _ = _disc([0, 120, 240])
    p = np.concatenate([p, np.zeros((3, 1))], 1)
    with_friction = grasp_closure(p, -p, np.zeros(3), mu=0.5)
    assert with_friction.force_closure and with_friction.epsilon > 0 and with_friction.volume > 0
    assert lp_closure(primitive_wrenches(p, -p, np.zeros(3), mu=0.5))
    assert not grasp_closure(p, -p, np.zeros(3), mu=0.0).force_closure


def _brute_force_epsilon(w):
    """Distance from the origin to the nearest facet, facets found by checking every triple (3-D)."""
    best = np.inf
    for i, j, k in itertools.combinations(range(len(w)), 3):
        nrm = np.cross(w[j] - w[i], w[k] - w[i])
        if np.linalg.norm(nrm) < 1e-12:
            continue
        nrm /= np.linalg.norm(nrm)
        side = (w - w[i]) @ nrm
        if np.all(side <= 1e-12) or np.all(side >= -1e-12):
            best = min(best, abs(w[i] @ nrm))
    return best


def test_planar_contacts_three_never_four_can_and_epsilon_matches_brute_force():
    # frictionless contacts on the square [-1, 1]^2, each pushing inward
    p = np.array([[-1.0, 0.5], [1.0, -0.5], [0.5, -1.0], [-0.5, 1.0]])
    n = np.array([[1.0, 0], [-1.0, 0], [0, 1.0], [0, -1.0]])
    four = primitive_wrenches(p, n, np.zeros(2), mu=0.0)
    c = hull_closure(four)
    assert c.force_closure and lp_closure(four)
    assert c.epsilon == pytest.approx(_brute_force_epsilon(four), rel=1e-9)
    three = hull_closure(primitive_wrenches(p[:3], n[:3], np.zeros(2), mu=0.0))
    assert not three.force_closure and "rank" in three.reason


def test_a_single_contact_and_collinear_contacts_are_never_closure_and_never_raise():
    one = grasp_closure(np.array([[0.0, 0, 1]]), np.array([[0.0, 0, -1]]), np.zeros(3), mu=1.0)
    assert not one.force_closure and one.epsilon == 0.0
    line = np.array([[-1.0, 0, 0], [0, 0, 0], [1.0, 0, 0]])
    col = grasp_closure(line, np.tile([0.0, 0, 1], (3, 1)), np.zeros(3), mu=0.0)
    assert not col.force_closure and col.rank < 6 and "rank" in col.reason
    assert not lp_closure(primitive_wrenches(line, np.tile([0.0, 0, 1], (3, 1)), np.zeros(3), mu=0.0))
    assert not grasp_closure(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3)).force_closure
    assert not hull_closure(np.full((10, 6), np.nan)).force_closure


def test_qhull_and_the_lp_agree_on_random_wrench_clouds():
    rng = np.random.default_rng(0)
    verdicts = []
    for _ in range(150):
        w = rng.normal(size=(30, 6)) + rng.uniform(-0.6, 0.6, size=6)
        h, lp = hull_closure(w).force_closure, lp_closure(w)
        assert h == lp
        verdicts.append(h)
    assert 20 < sum(verdicts) < 130  # both answers occur


def test_thesis_qhull_file_round_trip_and_its_published_flaws(tmp_path):
    normals = [np.array([0.0, 0, 50.0]), np.array([50.0, 0, 0])]  # length 50, the fingertip scale
    ds = [np.array([0.0, 0.01, -0.02]), np.array([-0.03, 0.0, 0.01])]
    pts = thesis_qhull_points(normals, ds)
    f = tmp_path / "fc0.txt"
    write_qhull_input(str(f), pts)
    back = read_qhull_input(str(f))
    assert back.shape == (11, 6) and np.allclose(back, pts, atol=1e-6) and np.all(back[0] == 0)
    lines = f.read_text().splitlines()
    assert lines[:3] == ["6", "11", " ".join(["0.000000"] * 6)]
    row, edge = back[1, :3], back[2, :3]
    half_angle = np.degrees(np.arccos(row @ edge / np.linalg.norm(row) / np.linalg.norm(edge)))
    assert half_angle == pytest.approx(np.degrees(np.arctan(0.5 / 50)), abs=1e-3)  # 0.573 deg: mu ~ 0.01
    cos_tf = np.abs(np.sum(back[1:, :3] * back[1:, 3:], 1)) / (
        np.linalg.norm(back[1:, :3], axis=1) * np.linalg.norm(back[1:, 3:], axis=1)
    )
    assert np.allclose(cos_tf, 1.0)  # torque parallel to force in every row
    hull_closure(back)  # the thesis' criterion re-run as published: an answer, never an exception
    bad = tmp_path / "bad.txt"
    bad.write_text("6\n3\n0 0 0 0 0 0\n1 2 3 4 5 6\n")
    with pytest.raises(ValueError, match="bad.txt: the count line says 3 points, the file holds 2"):
        read_qhull_input(str(bad))


def test_near_duplicate_contacts_do_not_break_qhull():
    # two contacts a tenth of a millimetre apart (MuJoCo reports such pairs on box faces)
    p, _ = _disc([0, 120, 240])
    p = np.concatenate([p, np.zeros((3, 1))], 1)
    p = np.concatenate([p, p[:1] + [0.0, 1e-4, 0.0]])
    n = -p / np.linalg.norm(p, axis=1, keepdims=True)
    w = primitive_wrenches(p, n, np.zeros(3), mu=0.5)
    c = hull_closure(w)
    assert c.force_closure and lp_closure(w) and c.epsilon > 0
