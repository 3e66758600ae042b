"""Real 3-D motion capture through a pinhole camera (body.mocap) and the fake camera's `mocap:` motions."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from body import mocap
from body.bvh import BvhWriter
from body.model import abs_angle, forward_kinematics, load_body, wrap
from nodes.capture.motions import Motion
from nodes.capture.sources import SyntheticSource
from nodes.capture.synthetic import Realism

pytest.importorskip("pybullet_data")
BODY = load_body("full_body")


def rest_clip(frames: int = 2) -> mocap.Mocap:
    """DeepMimic's humanoid in its rest pose (every rotation identity): arms down, facing +X."""
    f = np.zeros((frames, mocap.FRAME_WIDTH))
    f[:, 0], f[:, 2] = 1 / 30, 0.9
    for i in mocap.QUATS.values():
        f[:, i] = 1.0
    return mocap.Mocap("rest", 30.0, mocap._deepmimic_fk(f))


@pytest.fixture(scope="module")
def walk() -> mocap.Mocap:
    return mocap.read_deepmimic(mocap.clip_path("walk"), 30.0, "walk")


def test_offsets_are_the_humanoid_urdf_at_deepmimic_scale():
    text = (Path(mocap.motions_dir()).parent.parent / "humanoid" / "humanoid.urdf").read_text()
    root = ET.fromstring(text[: text.index("</robot>") + len("</robot>")])  # the file has trailing junk
    origin = {j.get("name"): np.array([float(v) for v in j.find("origin").get("xyz").split()]) * mocap.URDF_SCALE
              for j in root.iter("joint")}
    for ours, urdf in (("chest", "chest"), ("neck", "neck"), ("hip", "right_hip"), ("knee", "right_knee"),
                       ("ankle", "right_ankle"), ("shoulder", "right_shoulder"), ("elbow", "right_elbow"),
                       ("wrist", "right_wrist")):
        assert np.allclose(mocap.OFFSETS[ours], origin[urdf], atol=1e-6), ours
    assert np.allclose(origin["left_shoulder"], np.array(mocap.OFFSETS["shoulder"]) * [1, 1, -1], atol=1e-6)


def test_parser_frames_fps_and_rigid_bones(walk):
    assert mocap.clip_names()[:3] == ["backflip", "cartwheel", "crawl"] and "walk" in mocap.clip_names()
    assert walk.fps == 30.0 and walk.frames == 39  # 38 key intervals of 1/30 s, both ends included
    assert walk.duration == pytest.approx(1.3)
    assert mocap.read_deepmimic(mocap.clip_path("walk"), 60.0).frames == 77  # slerped between keys
    lengths = walk.lengths()
    expect = {"thigh_left": 0.421546, "shin_left": 0.40987, "upper_arm_right": 0.274788,
              "forearm_right": 0.258947, "head": 0.2775}
    for m, v in lengths.items():
        if m != "torso":  # hips -> neck bends at the chest joint: the only non-rigid member
            assert np.ptp(v) < 1e-9, m
    for m, length in expect.items():
        assert lengths[m][0] == pytest.approx(length, abs=1e-5)
    assert 1.55 < walk.stature() < 1.75


def test_walk_feet_on_the_floor_and_hips_at_height(walk):
    ankles = np.stack([walk.members["shin_left"][:, 1, 1], walk.members["shin_right"][:, 1, 1]], 1)
    assert np.all(ankles.min(axis=1) < 0.1)  # a walk always has a foot down (the ankle ~6 cm up)
    assert np.all(ankles.min(axis=1) > 0.02)
    assert np.all(np.abs(walk.members["torso"][:, 0, 1] - 0.85) < 0.06)
    assert walk.members["torso"][-1, 0, 0] - walk.members["torso"][0, 0, 0] > 1.0  # walks forward, +X


def test_actor_left_is_on_the_image_right_when_facing():
    clip = rest_clip()
    p = mocap.project(clip, mocap.frame_camera(clip, 0.0))
    i = p.members.index
    for left, right in (("upper_arm_left", "upper_arm_right"), ("thigh_left", "thigh_right")):
        assert p.joint[0, i(left), 0] > p.joint[0, i(right), 0] + 20
    assert abs(p.abs_deg[0, i("torso")]) < 1 and abs(wrap(p.abs_deg[0, i("shin_left")] - 180)) < 5
    assert np.all(p.visible[0] > 0.9) and np.all(p.span > 0.97)


def test_projection_angles_lengths_visibility_and_framing(walk):
    cam = mocap.frame_camera(walk, 30.0)
    p = mocap.project(walk, cam)
    d = p.end - p.joint
    assert np.allclose(p.length, np.hypot(d[..., 0], d[..., 1]))
    want = np.vectorize(abs_angle)(d[..., 0], d[..., 1])
    assert np.allclose(np.vectorize(wrap)(p.abs_deg - want), 0, atol=1e-9)
    assert np.all((p.visible >= 0) & (p.visible <= 1)) and not p.degenerate.any()
    assert np.all((p.depth > 2.0) & (p.depth < 6.0))
    pts = np.concatenate([p.joint, p.end], 1)
    height = pts[..., 1].max(1) - pts[..., 1].min(1)
    assert 0.72 * 480 < np.median(height) < 0.88 * 480  # ~80 % of the frame, one camera for the clip
    inside = (pts[..., 0] >= 0) & (pts[..., 0] <= 640) & (pts[..., 1] >= 0) & (pts[..., 1] <= 480)
    assert inside.mean() > 0.97
    # the camera is at chest height and looks slightly down
    assert 1.1 < cam.centre[1] < 1.35 and 0 < math.degrees(math.asin(cam.R[2, 1] * -1)) < 15


def test_member_pointing_at_the_lens_has_no_visible_length():
    clip = rest_clip()
    cam = mocap.frame_camera(clip, 0.0)
    seg = clip.members["forearm_left"]
    to_lens = cam.centre - seg[:, 0]
    seg[:, 1] = seg[:, 0] + to_lens / np.linalg.norm(to_lens, axis=1, keepdims=True) * 0.258947
    p = mocap.project(clip, cam)
    k = p.members.index("forearm_left")
    assert np.all(p.visible[:, k] < 0.02) and np.all(p.degenerate[:, k]) and np.all(np.isfinite(p.abs_deg[:, k]))
    assert not p.degenerate[:, p.members.index("forearm_right")].any()


@pytest.mark.parametrize("yaw", [30.0, 60.0, -40.0])
def test_yaw_narrows_the_shoulders_by_its_cosine(yaw):
    clip = rest_clip()
    span = mocap.project(clip, mocap.frame_camera(clip, yaw)).span
    assert span[0] == pytest.approx(math.cos(math.radians(yaw)), abs=0.04)
    # positive yaw turns the actor to its own left: its right shoulder comes nearer the lens
    p = mocap.project(clip, mocap.frame_camera(clip, yaw))
    nearer = p.depth[0, p.members.index("upper_arm_right")] < p.depth[0, p.members.index("upper_arm_left")]
    assert nearer == (yaw > 0)


def test_getup_has_deep_knee_bends():
    clip = mocap.read_deepmimic(mocap.clip_path("getup_faceup"), 30.0)
    bend = np.maximum(mocap.relative_bend(clip, "shin_left"), mocap.relative_bend(clip, "shin_right"))
    assert bend.max() > 120 and (bend > 90).sum() > 10
    motion = Motion("mocap:getup_faceup@30", BODY)
    rel = [abs(wrap(p.abs_deg[s] - p.abs_deg[t])) for p in map(motion.pose, np.arange(clip.frames) / 30)
           for s, t in (("shin_left", "thigh_left"), ("shin_right", "thigh_right"))]
    assert max(rel) > 90  # folded in the image too


def test_motion_poses_carry_the_projection():
    m = Motion("mocap:walk@30", BODY, 30.0)
    assert m.duration == pytest.approx(1.3) and m.mocap is not None and m.mocap.yaw == 30.0
    for t in (0.0, 0.5, 1.2, 99.0):  # past the end: the last frame
        p = m.pose(t)
        assert p.segments is not None and set(p.segments) == set(BODY.members)
        assert all(p.abs_deg[n] == s.abs_deg for n, s in p.segments.items())
        assert p.root == p.segments["torso"].joint
        assert set(p.visible) == set(p.depth) == set(p.width_factor) == set(BODY.members)
        assert all(0.4 < w < 2.5 for w in p.width_factor.values())
    assert m.pose(0.0).width_factor["torso"] < m.pose(0.0).width_factor["head"] * 1.05  # turned 30 deg
    with pytest.raises(ValueError, match="walk"):
        Motion("mocap:moonwalk", BODY)
    with pytest.raises(ValueError, match="mocap:NAME"):
        Motion("moonwalk", BODY)


def test_synthetic_source_plays_a_clip_once_with_visibility():
    src = SyntheticSource(BODY, "mocap:walk@30", 30.0, 320, 240, Realism(), 0)
    assert src.length == 39
    frames = [src.read() for _ in range(3)]
    for f in frames:
        assert f is not None and f.image.shape == (240, 320, 3) and f.truth is not None
        assert set(f.truth.visible) == set(BODY.members) and all(0 <= v <= 1 for v in f.truth.visible.values())
        (jx, jy), (ex, ey) = f.truth.joints["shin_left"]
        assert abs(wrap(abs_angle(ex - jx, ey - jy) - f.truth.abs_deg["shin_left"])) < 1e-6
        assert 0 <= jx <= 320 and 0 <= jy <= 240  # scaled from 640x480 to this frame


def test_a_bvh_file_goes_through_the_same_camera(tmp_path):
    path = tmp_path / "planar.bvh"
    w = BvhWriter(path, BODY, 1 / 30, 480)
    rel = {"upper_arm_left": -120.0, "forearm_left": -30.0, "thigh_right": 160.0}
    for _ in range(10):
        w.write(BODY.position, rel)
    w.close()
    m = Motion(f"{path}@0", BODY, 30.0)
    want = {n: s.abs_deg for n, s in forward_kinematics(BODY, rel).items()}
    got = m.pose(0.0).abs_deg
    for n in ("upper_arm_left", "forearm_left", "thigh_right", "torso"):
        assert abs(wrap(got[n] - want[n])) < 6, n  # a planar motion facing the lens: only perspective differs
    assert m.duration == pytest.approx(10 / 30)
