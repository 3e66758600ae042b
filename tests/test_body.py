"""Body model files, forward kinematics, the angle convention, BVH and CSV export."""

import math
from pathlib import Path

import pytest

from body.bvh import BvhWriter, bvh_member_angles, read_bvh
from body.model import BodyError, abs_angle, direction, forward_kinematics, load_body, relative_from_absolute, wrap
from body.motion_csv import MotionCsvWriter, header, read_motion_csv

BODY = load_body("full_body")


def test_builtin_bodies():
    assert len(BODY.members) == 10 and BODY.root == "torso"
    assert BODY.marker_counts() == {"green": 1, "red": 2, "blue": 2, "yellow": 2, "pink": 2}
    upper = load_body("upper_body")
    assert set(upper.members) == {"torso", "head", "upper_arm_left", "forearm_left", "upper_arm_right", "forearm_right"}


def test_angle_convention():
    assert abs_angle(0, -1) == 0  # up
    assert abs_angle(-1, 0) == 90  # image left = counter-clockwise
    assert abs_angle(1, 0) == -90
    assert abs_angle(0, 1) == 180  # down: the range is (-180, 180]
    for a in (-179.0, -90.0, 0.0, 45.0, 180.0):
        assert math.isclose(abs_angle(*direction(a)), a, abs_tol=1e-9)
    assert wrap(-180) == 180 and wrap(190) == -170


def test_forward_kinematics_chain():
    fk = forward_kinematics(BODY, {"torso": 0, "upper_arm_left": -90, "forearm_left": 90})
    torso = fk["torso"]
    assert torso.joint == BODY.position and torso.end == (320.0, 152.0)
    arm = fk["upper_arm_left"]
    assert arm.joint == pytest.approx((350.0, 162.0))  # fixation 110 up the torso, offset 30 to the right
    assert arm.end == pytest.approx((422.0, 162.0))  # -90: pointing to the image's right
    assert fk["forearm_left"].abs_deg == 0 and fk["forearm_left"].joint == pytest.approx(arm.end)
    rel = relative_from_absolute(BODY, {n: s.abs_deg for n, s in fk.items()})
    assert rel["forearm_left"] == pytest.approx(90)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("members:\n  torso: {length: 1}\n  a: {father: b, length: 1}\n  b: {father: a, length: 1}\n", "cycle"),
        ("members:\n  torso: {length: 1}\n  a: {father: nobody, length: 1}\n", "unknown father 'nobody'"),
        ("members:\n  torso: {length: 1, colour: purple}\n", "members.torso.colour"),
        ("members:\n  torso: {length: 1}\n  a: {father: torso, length: 1, fixation: 5}\n", "beyond its father"),
    ],
)
def test_invalid_bodies_are_clear_errors(tmp_path, text, expected):
    f = tmp_path / "b.yaml"
    f.write_text("name: x\nposition: [0, 0]\n" + text)
    with pytest.raises(BodyError, match=expected):
        load_body(f)


def test_bvh_round_trip_gives_the_angles_back(tmp_path: Path):
    path = tmp_path / "m.bvh"
    w = BvhWriter(path, BODY, 1 / 30, 480)
    poses = []
    for k in range(5):
        rel = {"torso": 5.0 * k, "upper_arm_left": -100 + 10 * k, "forearm_left": 30 - 5 * k, "thigh_right": 170.0}
        w.write((320 + k, 272 - k), rel)
        poses.append(rel)
        w.flush()  # valid after every flush: the header's frame count follows
        assert read_bvh(path).motion.shape[0] == k + 1
    w.close()
    bvh = read_bvh(path)
    assert bvh.frame_time == pytest.approx(1 / 30)
    assert [j.channels[-3:] for j in bvh.joints] == [["Zrotation", "Xrotation", "Yrotation"]] * 10
    motion = bvh_member_angles(bvh, BODY)
    for (angles, _root), rel in zip(motion.frames, poses, strict=True):
        fk = forward_kinematics(BODY, rel)
        for name, seg in fk.items():
            assert wrap(angles[name] - seg.abs_deg) == pytest.approx(0, abs=1e-6), name


def test_motion_csv_columns(tmp_path: Path):
    path = tmp_path / "motion.csv"
    w = MotionCsvWriter(path, BODY, flush_every=1)
    w.write(0, 0.0, (1.0, 2.0), {"torso": 3.0}, {"torso": 3.0}, {"torso": 1.0})
    rows = read_motion_csv(path)
    assert list(rows[0])[:4] == ["frame", "time_s", "root_x", "root_y"]
    assert list(rows[0]) == header(BODY)
    assert rows[0]["abs_torso"] == "3.0000" and rows[0]["abs_head"] == "" and rows[0]["conf_head"] == "0.000"
    w.close()
