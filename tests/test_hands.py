"""The channel -> joint mapping against thesis-system.md §2.6 / §2.7, and the hand models' structure."""

import mujoco
import numpy as np
import pytest

from mjx_scenes.builder import build_model
from mjx_scenes.hands import FINGERS, HANDS, channel_map, get_hand, joint_targets


def _angles_deg(hand: str, channels) -> dict[str, float]:
    h = get_hand(hand)
    q = joint_targets(np.asarray(channels, dtype=float), channel_map(h))
    return {j.name: float(np.degrees(a)) for j, a in zip(h.joints, q)}


def test_skeletal_open_hand_matches_thesis_endpoints():
    a = _angles_deg("skeletal", np.zeros(13))
    # Unity Euler at value 0 -> hinge angle = -Euler (Z <- -y, X <- -x, Y <- -z).
    assert a["thumb_1_abd"] == pytest.approx(90.0)  # y -90
    assert a["thumb_1_rot"] == pytest.approx(-40.0)  # x 40
    assert a["thumb_1_flex"] == pytest.approx(60.0)  # z -60 (PalmArch)
    assert a["thumb_2_flex"] == pytest.approx(-10.0)  # z 10
    assert a["thumb_3_flex"] == pytest.approx(-15.0)  # z 15
    assert a["index_1_abd"] == pytest.approx(10.0)  # y -10
    assert a["ring_1_abd"] == pytest.approx(-20.0)  # y 20
    assert a["little_1_abd"] == pytest.approx(-25.0)  # y 25
    for f in ("index", "middle", "ring", "little"):
        for k in (1, 2, 3):
            assert a[f"{f}_{k}_flex"] == pytest.approx(0.0)


def test_skeletal_closed_hand_matches_thesis_endpoints():
    a = _angles_deg("skeletal", np.full(13, 1000.0))
    assert a["thumb_1_abd"] == pytest.approx(80.0)
    assert a["thumb_1_rot"] == pytest.approx(-95.0)
    assert a["thumb_1_flex"] == pytest.approx(100.0)
    assert a["thumb_2_flex"] == pytest.approx(70.0)
    assert a["thumb_3_flex"] == pytest.approx(50.0)
    assert a["index_1_abd"] == pytest.approx(0.0)
    assert a["ring_1_abd"] == pytest.approx(5.0)
    assert a["little_1_abd"] == pytest.approx(-5.0)
    for f in ("index", "middle", "ring", "little"):
        assert a[f"{f}_1_flex"] == pytest.approx(70.0)
        assert a[f"{f}_2_flex"] == pytest.approx(100.0)
        assert a[f"{f}_3_flex"] == pytest.approx(55.0)


def test_each_channel_drives_its_own_joints():
    base = _angles_deg("skeletal", np.zeros(13))
    expected = {  # channel -> joints it moves (§2.6)
        0: {"thumb_3_flex"},
        1: {"thumb_2_flex"},
        2: {"index_2_flex", "index_3_flex"},
        3: {"index_1_flex"},
        4: {"middle_2_flex", "middle_3_flex"},
        5: {"middle_1_flex"},
        6: {"ring_2_flex", "ring_3_flex"},
        7: {"ring_1_flex"},
        8: {"little_2_flex", "little_3_flex"},
        9: {"little_1_flex"},
        10: {"thumb_1_flex"},
        11: {"thumb_1_abd", "thumb_1_rot"},
        12: {"index_1_abd", "ring_1_abd", "little_1_abd"},
    }
    for ch, joints in expected.items():
        v = np.zeros(13)
        v[ch] = 500.0
        moved = {k for k, x in _angles_deg("skeletal", v).items() if abs(x - base[k]) > 1e-9}
        assert moved == joints, ch


def test_linear_midpoint_dip_coupling_and_clamping():
    v = np.zeros(13)
    v[2] = 500.0
    a = _angles_deg("skeletal", v)
    assert a["index_2_flex"] == pytest.approx(50.0)
    assert a["index_3_flex"] == pytest.approx(0.55 * a["index_2_flex"])
    h = get_hand("skeletal")
    cmap = channel_map(h)
    i = [j.name for j in h.joints].index("index_2_flex")
    over = np.zeros(13)
    over[2] = 2000.0
    under = np.zeros(13)
    under[2] = -700.0
    assert np.degrees(joint_targets(over, cmap)[i]) == pytest.approx(100.0)  # clamped to the range
    assert np.degrees(joint_targets(under, cmap)[i]) == pytest.approx(0.0)
    assert np.degrees(joint_targets(over, cmap, clamp=False)[i]) == pytest.approx(200.0)  # thesis: extrapolates
    # Batched input gives the row-wise result.
    batch = np.stack([np.zeros(13), np.full(13, 1000.0)])
    assert joint_targets(batch, cmap).shape == (2, len(h.joints))


def test_vizzy_reads_the_recorded_composites_t_i_m():
    """§2.7: a Vizzy recording holds T in column 0, I in column 1 and M in columns 2-12; the joints read
    them there, and a live glove's channels are recorded in that layout (recorded_channels)."""
    from mjx_scenes.hands import recorded_channels

    h = get_hand("vizzy")
    assert h.finger_present.tolist() == [True, True, True, True, False] and len(h.joints) == 12
    glove = np.zeros(13)
    glove[[0, 1, 10]] = [300.0, 600.0, 900.0]  # T = 600
    glove[[2, 3]] = [200.0, 400.0]  # I = 300
    glove[[4, 5, 6, 7]] = [1000.0, 1000.0, 800.0, 800.0]  # M = 900
    rec = recorded_channels(h, glove)
    np.testing.assert_allclose(rec, [600.0, 300.0] + [900.0] * 11)
    a = _angles_deg("vizzy", rec)
    assert a["thumb_2_flex"] == pytest.approx(0.6 * 60.0)
    assert a["index_2_flex"] == pytest.approx(0.3 * 90.0)
    assert a["middle_2_flex"] == pytest.approx(a["ring_2_flex"]) == pytest.approx(0.9 * 90.0)
    np.testing.assert_array_equal(recorded_channels(get_hand("skeletal"), glove), glove)  # the others: as is


def test_vizzy_files_drive_the_index_from_column_1(tmp_path):
    """On the thesis' Vizzy hammer files, column 1 (I) differs from columns 2-12 (M): the index must
    follow column 1, not M (the old map drove it with M: 96 of 99 replays never grasped)."""
    from record.iteration import CHANNELS
    from record.thesis_format import read_thesis_file

    from .paths import thesis_demos

    rows = np.concatenate(
        [read_thesis_file(p).rows for p in sorted((thesis_demos() / "Vizzy" / "hammer").glob("reach*.txt"))[:20]]
    )
    ch = rows[:, CHANNELS]
    assert np.mean(np.all(ch[:, 2:13] == ch[:, [2]], axis=1)) > 0.99  # M fills columns 2-12
    differ = np.abs(ch[:, 1] - ch[:, 2]) > 50
    assert differ.sum() > 10
    h = get_hand("vizzy")
    q = np.degrees(joint_targets(ch[differ], channel_map(h)))
    idx = [j.name for j in h.joints].index("index_2_flex")
    np.testing.assert_allclose(q[:, idx], 90.0 * np.clip(ch[differ, 1], 0, 1000) / 1000.0, atol=1e-6)


def test_icub_structure():
    from mjx_scenes.hands import ICUB_FIT, icub_rig

    h = get_hand("icub")
    assert h.finger_present.all()
    assert sum(1 for b in h.bones if b.finger == 0) == 4  # 4 thumb segments
    assert len(h.joints) == 19
    # ring and little are driven independently (the recordings did not couple them, §2.7): on the rig, the
    # little's channel closes it to §2.7's 90 deg; the table's fitted closure offset takes 5 % of that range off
    v = np.zeros(13)
    v[9] = 1000.0
    rig = dict(zip([j.name for j in icub_rig().joints], np.degrees(joint_targets(v, channel_map(icub_rig())))))
    assert rig["little_1_flex"] == pytest.approx(90.0) and rig["ring_1_flex"] == pytest.approx(0.0)
    a = _angles_deg("icub", v)
    b = ICUB_FIT["closure_offsets"][4]
    assert a["little_1_flex"] == pytest.approx(90.0 * (1 + b)) and a["ring_1_flex"] == pytest.approx(0.0)


def test_skeletal_phalanx_lengths_follow_the_rig():
    m = build_model("cube_slot", "skeletal")
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    lengths = {
        "thumb": (0.0387, 0.04062),
        "index": (0.04288, 0.03394),
        "middle": (0.04641, 0.03649),
        "ring": (0.04430, 0.03477),
        "little": (0.03571, 0.02985),
    }
    for f, (l1, l2) in lengths.items():
        p1, p2, p3 = (d.body(f"{f}_{k}").xpos for k in (1, 2, 3))
        assert np.linalg.norm(p2 - p1) == pytest.approx(l1, abs=1e-6)
        assert np.linalg.norm(p3 - p2) == pytest.approx(l2, abs=1e-6)


def test_unknown_hand_name_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown hand 'shadow'.*skeletal, icub, vizzy"):
        get_hand("shadow")


@pytest.mark.parametrize("hand", list(HANDS))
def test_every_hand_has_a_thumb_and_named_tips(hand):
    m = build_model("cube_slot", hand)
    h = get_hand(hand)
    for f, present in zip(FINGERS, h.finger_present):
        found = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{f}_tip") >= 0
        assert found == present
    assert h.finger_present[0]


def test_closure_scales_scale_each_fingers_closing_range_and_nothing_else():
    """hands.with_closure_scales (benchmarks/finger_closure_scan.py's candidates): the middle finger at 0.5
    closes half as far over the same channels, the thumb at 1.2 a fifth further; open hands, the other
    fingers and the geometry are the table's."""
    from mjx_scenes.hands import with_closure_scales

    h = get_hand("icub")
    s = with_closure_scales(h, (1.2, 1.0, 0.5, 1.0, 1.0))
    full, zero = np.full(13, 1000.0), np.zeros(13)
    a0, a1 = (np.degrees(joint_targets(full, channel_map(x))) for x in (h, s))
    fingers = {j.name: j.name.split("_")[0] for j in h.joints}
    for j, x, y in zip(h.joints, a0, a1):
        k = {"thumb": 1.2, "middle": 0.5}.get(fingers[j.name], 1.0)
        open_deg = np.degrees(joint_targets(zero, channel_map(h)))[[jj.name for jj in h.joints].index(j.name)]
        assert y == pytest.approx(open_deg + k * (x - open_deg), abs=1e-9), j.name
    np.testing.assert_array_equal(joint_targets(zero, channel_map(h)), joint_targets(zero, channel_map(s)))
    assert [b.pos for b in s.bones] == [b.pos for b in h.bones] and s.tips == h.tips
    with pytest.raises(ValueError, match="4 scales for 5 fingers"):
        with_closure_scales(h, (1, 1, 1, 1))
