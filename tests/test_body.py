"""Body model files, forward kinematics, the angle convention, BVH and CSV export."""

import math
from pathlib import Path

import numpy as np
import pytest

from body.bvh import BvhWriter, bvh_member_angles, read_bvh
from body.model import BodyError, abs_angle, direction, forward_kinematics, load_body, relative_from_absolute, wrap
from body.motion_csv import MotionCsvWriter, header, read_motion_csv
from body.rig import Rig, RigError, stature, t_pose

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


def test_t_pose_and_stature_of_the_builtin_bodies():
    rest = {n: s.abs_deg for n, s in forward_kinematics(BODY, t_pose(BODY)).items()}
    assert rest["torso"] == 0 and rest["head"] == 0
    assert rest["upper_arm_left"] == rest["forearm_left"] == -90  # the actor's left: the image's right
    assert rest["upper_arm_right"] == rest["forearm_right"] == 90
    assert {rest[m] for m in ("thigh_left", "shin_left", "thigh_right", "shin_right")} == {180}
    assert stature(BODY) == pytest.approx(120 + 52 + 96 + 92)  # head top to soles
    assert stature(load_body("upper_body")) == 510  # no legs: the model says


@pytest.mark.parametrize("naming", ["members", "mixamo"])
@pytest.mark.parametrize("body_name, height", [("full_body", 1.75), ("full_body", 1.6), ("upper_body", 1.8)])
def test_rig_is_in_metres_and_as_tall_as_the_actor(naming, body_name, height):
    body = load_body(body_name)
    rig = Rig.build(body, naming, height)
    pos, ends = rig.rest_positions()
    ys = np.concatenate([pos[:, 1], ends[~np.isnan(ends[:, 1]), 1]])
    shown = (stature(body) if "thigh_left" in body.members else 240) / stature(body)  # torso + head only
    assert ys.max() - ys.min() == pytest.approx(height * shown, rel=1e-9)
    feet = 0.0 if "thigh_left" in body.members else height * (510 - 240) / 510
    assert rig.hip_height == pytest.approx(-ys.min() + feet, rel=1e-9)
    assert rig.root_position((330.0, 262.0), (320.0, 272.0), rig.hip_height) == pytest.approx(
        (10 * height / stature(body), rig.hip_height + 10 * height / stature(body), 0.0))


def test_mixamo_rig_names_and_a_body_it_cannot_name(tmp_path):
    names = [j.name for j in Rig.build(BODY, "mixamo", 1.75).joints]
    assert names[:6] == ["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head"]
    assert {"LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "RightUpLeg", "RightLeg", "RightFoot",
            "RightToeBase"} <= set(names) and len(names) == 22
    odd = tmp_path / "tail.yaml"
    odd.write_text("name: cat\nposition: [0, 0]\nmembers:\n  torso: {length: 10}\n"
                   "  tail: {father: torso, length: 5}\n")
    with pytest.raises(RigError, match=r"body 'cat' also has tail \(use skeleton:=members\)"):
        Rig.build(load_body(odd), "mixamo", 1.75)


@pytest.mark.parametrize("naming", ["members", "mixamo"])
def test_metre_bvh_of_either_naming_reads_back_as_the_same_angles(tmp_path, naming):
    """Our reader knows Mixamo's names too: what the rig writes, joint positions give back."""
    path = tmp_path / "m.bvh"
    w = BvhWriter(path, BODY, 1 / 30, 480, Rig.build(BODY, naming, 1.75))
    poses = [{"torso": 12.0 * k, "head": -20.0, "upper_arm_left": -100 + 30 * k, "forearm_left": 50 - 25 * k,
              "thigh_right": 150.0, "shin_right": -40.0 * k} for k in range(4)]
    for k, rel in enumerate(poses):
        w.write((320 + 36 * k, 272), rel)
    w.close()
    bvh = read_bvh(path)
    assert bvh.joints[0].name == ("torso" if naming == "members" else "Hips")
    motion = bvh_member_angles(bvh, BODY)
    for k, ((angles, root), rel) in enumerate(zip(motion.frames, poses, strict=True)):
        for name, seg in forward_kinematics(BODY, rel).items():
            assert wrap(angles[name] - seg.abs_deg) == pytest.approx(0, abs=1e-4), (naming, name)
        assert root == pytest.approx((36.0 * k, 0.0), abs=1e-3)  # back in the model's pixels (6 decimals of a metre)
    assert bvh.motion[1, 0] == pytest.approx(36 * 1.75 / 360)  # the hips' X in metres
