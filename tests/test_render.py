"""Rendering: real OpenGL through EGL (llvmpipe here), the seed's RTG meshes, overlay, preview, playback."""

import json
import subprocess
import sys
import urllib.request

import cv2
import numpy as np
import pytest

from body.model import forward_kinematics, load_body, wrap
from messages import BodyPose, Header, MarkerBox, MarkerSet, MemberPose
from nodes.render.meshes import MeshError, load_obj, load_rtg
from nodes.render.preview import Preview
from nodes.render.renderer import CharacterRenderer, draw_overlay
from tests.conftest import ROOT
from tests.pixels import along, clear_of, drawn, on_member, pose_message

BODY = load_body("full_body")
CHARACTERS = ["gingy", "cylinders", "seed_gingy"]
ARM = ["upper_arm_left", "forearm_left"]
REACH = BODY.members["upper_arm_left"].length + BODY.members["forearm_left"].length


def pose_segments(rel):
    return {n: (s.joint, s.abs_deg) for n, s in forward_kinematics(BODY, rel).items()}


def foreground(img, background_bgr):
    return np.abs(img.astype(int) - np.array(background_bgr)).sum(axis=2) > 30


def test_seed_rtg_meshes_load(seed_dir):
    sizes = {}
    for path in sorted((seed_dir / "rtg" / "gingy").glob("*.rtg")):
        mesh = load_rtg(path)
        assert mesh.triangles > 0 and np.isfinite(mesh.positions).all()
        assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1, atol=1e-3)
        vertices, indices = mesh.indexed()  # what the renderer draws: the same corners, shared ones once
        assert np.array_equal(vertices[indices], mesh.interleaved()) and len(vertices) < len(indices)
        sizes[path.stem] = mesh.triangles
    assert set(sizes) == {"arm", "forearm", "head", "leg", "shin_left", "shin_right", "torso"}
    head = load_rtg(seed_dir / "rtg" / "gingy" / "head.rtg")
    colours = {tuple(np.round(c, 2)) for c in head.colours}
    assert len(colours) == 4  # dough, white eyes, cyan brows, red mouth: the file's four materials


def test_bad_mesh_files(tmp_path):
    (tmp_path / "x.rtg").write_text("not an rtg")
    with pytest.raises(MeshError, match="not an Alias RTG file"):
        load_rtg(tmp_path / "x.rtg")
    (tmp_path / "x.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert load_obj(tmp_path / "x.obj").triangles == 1


def background_bgr(r: CharacterRenderer) -> tuple[int, ...]:
    return tuple(round(c * 255) for c in r.character.background[::-1])


@pytest.mark.parametrize("character", CHARACTERS)
def test_character_follows_the_pose(character):
    r = CharacterRenderer(BODY, character, 640, 480)
    bg = tuple(round(c * 255) for c in r.character.background[::-1])
    down = foreground(r.render(pose_segments({"upper_arm_left": -170, "forearm_left": 0})), bg)
    up = foreground(r.render(pose_segments({"upper_arm_left": -20, "forearm_left": 0})), bg)
    # the actor's left arm is on the image's right: raised, it fills the region above that shoulder
    above_shoulder = (slice(25, 90), slice(385, 420))
    assert up[above_shoulder].mean() > 0.05 and down[above_shoulder].mean() < 0.01
    torso = (slice(170, 250), slice(300, 340))
    assert up[torso].mean() > 0.9
    r.release()


@pytest.mark.parametrize("character", CHARACTERS)
def test_drawn_arm_lies_along_its_solved_angle_not_a_mirrored_one(character):
    """The render node's own path: a /body/pose message -> segments_from_pose -> the drawn arm."""
    r = CharacterRenderer(BODY, character, 640, 480)
    bg = background_bgr(r)
    try:
        for angle in (-45.0, -90.0, -135.0, 30.0):
            pose = pose_message(BODY, forward_kinematics(BODY, {"upper_arm_left": angle, "forearm_left": 0.0}))
            segments = r.segments_from_pose(pose, (640, 480))
            image = r.render({n: segments[n] for n in ARM})  # the arm alone: nothing else to draw elsewhere
            shoulder = next(m.joint for m in pose.members if m.name == "upper_arm_left")
            assert drawn(image, along(shoulder, angle, 30, 0.9 * REACH), bg) >= 0.95, angle
            for wrong in (-angle, 180 - angle, angle + 180):  # mirrored left-right, up-down, and turned round
                if abs(wrap(wrong - angle)) > 45:
                    assert drawn(image, along(shoulder, wrong, 30, 0.9 * REACH), bg) == 0.0, (angle, wrong)
    finally:
        r.release()


@pytest.mark.parametrize("character", CHARACTERS)
def test_frames_of_two_poses_differ_where_the_members_are(character):
    r = CharacterRenderer(BODY, character, 640, 480)
    bg = background_bgr(r)
    moved = ["upper_arm_left", "forearm_left", "upper_arm_right", "forearm_right", "thigh_left", "shin_left"]
    try:
        rest = pose_message(BODY, forward_kinematics(BODY, {}))
        busy = pose_message(BODY, forward_kinematics(BODY, {"upper_arm_left": -50, "forearm_left": 30,
                                                            "upper_arm_right": 100, "forearm_right": -40,
                                                            "thigh_left": -140, "shin_left": 40}))
        images = {id(p): r.render(r.segments_from_pose(p, (640, 480))) for p in (rest, busy)}
        for shown, other in ((busy, rest), (rest, busy)):
            points = [p for p in clear_of(on_member(shown, moved), other, BODY)  # where only `shown` has a
                      if p[1] < 0.9 * 480]  # member, above the ground strip
            assert len(points) >= 20, len(points)
            assert drawn(images[id(shown)], points, bg) >= 0.95
            assert drawn(images[id(other)], points, bg) == 0.0
    finally:
        r.release()


def test_seed_gingy_colours_match_the_seed_picture(seed_dir):
    r = CharacterRenderer(BODY, "seed_gingy", 640, 480)
    img = r.render(pose_segments({}))
    torso = img[190:240, 305:335].reshape(-1, 3).mean(axis=0)  # BGR: orange dough, as in gingy_opengl.png
    assert torso[2] > 150 and torso[1] > 60 and torso[0] < 80
    r.release()


def test_overlay_draws_boxes_and_skeleton():
    img = np.full((100, 100, 3), 90, np.uint8)
    red = MarkerBox(colour="red", rank=0, area=200, centroid=(50, 50), center=(50, 50), size=(20, 10),
                    angle_deg=0, axis=(1, 0), length=20, width=10)
    blue = red.model_copy(update={"colour": "blue", "centroid": (50, 20), "center": (50, 20)})
    markers = MarkerSet(header=Header(seq=0, stamp_ns=0), width=100, height=100, boxes=[red, blue])
    pose = BodyPose(header=Header(seq=0, stamp_ns=0), root=(10, 90), members=[
        MemberPose(name="torso", abs_deg=0, rel_deg=0, conf=1, joint=(10, 90), end=(10, 60))])
    out = draw_overlay(img, markers, pose).astype(int)
    for y, x in ((45, 50), (55, 50), (50, 40), (50, 60)):  # the red box's four edges, in red (BGR)
        b, g, r = out[y, x]
        assert r > 200 and g < 60 and b < 60, (y, x, out[y, x])
        b, g, r = out[y - 30, x]  # the blue one's in the overlay's blue (BGR 255, 200, 0)
        assert b > 200 and 150 < g < 230 and r < 60, (y - 30, x, out[y - 30, x])
    assert (out[50, 50] == 90).all() and (out[20, 50] == 90).all()  # inside the boxes: the frame itself
    assert out[75, 10].min() > 200  # skeleton line in white (conf 1: full shade)
    assert (img == 90).all()  # the input frame is not drawn on


def test_preview_serves_page_streams_and_stats():
    p = Preview(0)
    try:
        frame = np.full((48, 64, 3), 128, np.uint8)
        p.push(frame, frame)
        p.set_stats("segment", {"rate_hz": 30.0, "latency_ms_p50": 1.0, "latency_ms_p99": 2.0, "dropped": 0})
        page = urllib.request.urlopen(p.address, timeout=5).read()
        assert b"/overlay.mjpg" in page and b"http" not in page  # no external assets
        jpg = urllib.request.urlopen(p.address + "render.jpg", timeout=5).read()
        assert cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_COLOR).shape == (48, 64, 3)
        stats = json.loads(urllib.request.urlopen(p.address + "stats.json", timeout=5).read())
        assert stats["segment"]["rate_hz"] == 30.0
        stream = urllib.request.urlopen(p.address + "overlay.mjpg", timeout=5)
        assert stream.headers["Content-Type"].startswith("multipart/x-mixed-replace")
        assert stream.read(7) == b"--frame"
        assert p.address.startswith("http://127.0.0.1:")
    finally:
        p.close()


def test_playback_cli_renders_a_motion_file(tmp_path):
    from body.motion_csv import MotionCsvWriter

    csv = tmp_path / "motion.csv"
    w = MotionCsvWriter(csv, BODY)
    for i in range(15):
        fk = forward_kinematics(BODY, {"upper_arm_left": -160 + 8 * i})
        absd = {n: s.abs_deg for n, s in fk.items()}
        w.write(i, i / 15, BODY.position, absd, absd, {})
    w.close()
    out = tmp_path / "render.mp4"
    r = subprocess.run([sys.executable, "-m", "nodes.render", str(csv), "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    cap = cv2.VideoCapture(str(out))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(15, abs=0.1)
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 15
    r = subprocess.run([sys.executable, "-m", "nodes.render", str(tmp_path / "none.csv")], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no such motion file" in r.stderr and "Traceback" not in r.stderr


def read_video(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            return frames
        frames.append(f)


def test_playback_follows_the_angles_of_the_motion_file(tmp_path):
    """Two motion files, two videos: each draws its members where its own file puts them, not the other's."""
    from body.motion_csv import MotionCsvWriter

    poses = {"raised": {"upper_arm_left": -50, "forearm_left": 30, "upper_arm_right": 110, "forearm_right": -30},
             "lowered": {"upper_arm_left": -150, "forearm_left": -10, "upper_arm_right": 150, "forearm_right": 10,
                         "thigh_left": -150, "shin_left": 30}}
    videos, messages = {}, {}
    for name, rel in poses.items():
        fk = forward_kinematics(BODY, rel)
        messages[name] = pose_message(BODY, fk)
        w = MotionCsvWriter(tmp_path / f"{name}.csv", BODY)
        for i in range(5):
            w.write(i, i / 30, BODY.position, {n: s.abs_deg for n, s in fk.items()},
                    {n: rel.get(n, m.angle) for n, m in BODY.members.items()}, {n: 1.0 for n in BODY.members})
        w.close()
        out = tmp_path / f"{name}.mp4"
        r = subprocess.run([sys.executable, "-m", "nodes.render", str(tmp_path / f"{name}.csv"), "--out", str(out)],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        videos[name] = read_video(out)
        assert len(videos[name]) == 5
    bg = videos["raised"][0][5, 5]  # the background, as the video encoded it
    moved = ["upper_arm_left", "forearm_left", "upper_arm_right", "forearm_right", "thigh_left", "shin_left"]
    for shown, other in (("raised", "lowered"), ("lowered", "raised")):
        points = [p for p in clear_of(on_member(messages[shown], moved), messages[other], BODY) if p[1] < 0.9 * 480]
        assert len(points) >= 20, len(points)
        for frame in (0, 4):
            assert drawn(videos[shown][frame], points, bg) >= 0.9, (shown, frame)
            assert drawn(videos[other][frame], points, bg) <= 0.05, (shown, frame)


def test_no_egl_is_one_clear_line_naming_the_library(monkeypatch):
    import ctypes.util

    from nodes.render import renderer

    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    with pytest.raises(renderer.RenderError, match=r"libEGL\.so\.1 is missing"):
        renderer.create_context()


JOINTS = [("upper_arm_left", "forearm_left", -90.0), ("upper_arm_right", "forearm_right", 90.0),
          ("thigh_left", "shin_left", 180.0), ("thigh_right", "shin_right", 180.0)]  # father, child, father abs
BENDS = [-150.0, -120.0, -90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0, 120.0, 150.0]


def joint_points(joint, father_abs, child_abs, radius):
    """Around a joint: across the father's end and the child's base, and out along the bend's outside (where
    two capsules part), every pixel up to `radius` from the joint."""
    points = []
    for a in (father_abs, child_abs):
        points += along(joint, a + 90, -radius, radius + 0.01, 1.0)
    outside = (father_abs + child_abs) / 2 + (180 if abs(wrap(child_abs - father_abs)) < 1e-9 else 0)
    for side in (outside, outside + 180):  # the outside of the bend is one of the two bisectors
        points += along(joint, side, 0, radius + 0.01, 1.0)
    return points


def uncovered_joints(character):
    """(father, bend) where some pixel between the two members' ends at their joint is not drawn."""
    r = CharacterRenderer(BODY, character, 640, 480)
    bg, bad = background_bgr(r), []
    try:
        for father, child, father_abs in JOINTS:
            for bend in BENDS:
                rel = {n: 0.0 for n in BODY.members} | {father: father_abs, child: bend}
                fk = forward_kinematics(BODY, rel)
                image = r.render({n: (fk[n].joint, fk[n].abs_deg) for n in (father, child)})  # those two alone
                radius = 0.8 * min(BODY.members[father].width, BODY.members[child].width) / 2
                if drawn(image, joint_points(fk[child].joint, fk[father].abs_deg, fk[child].abs_deg, radius),
                         bg) < 1.0:
                    bad.append((father, bend))
    finally:
        r.release()
    return bad


def test_the_default_character_bends_in_one_piece():
    """Elbows and knees at every bend from -150 to 150 degrees: no gap between upper arm and forearm, thigh
    and shin (the old capsules, like the cylinders below, parted at the joint's outside)."""
    assert uncovered_joints("gingy") == []


def test_separate_members_do_part_at_a_bend():
    """The check above can fail: the seed's cylinders (one rigid piece per member) leave the outside of every
    bent joint open."""
    bad = uncovered_joints("cylinders")
    assert {b for _, b in bad} >= {b for b in BENDS if abs(b) >= 60}
