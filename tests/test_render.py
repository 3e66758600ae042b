"""Rendering: real OpenGL through EGL (llvmpipe here), the seed's RTG meshes, overlay, preview, playback."""

import json
import subprocess
import sys
import urllib.request

import cv2
import numpy as np
import pytest

from body.model import forward_kinematics, load_body
from messages import BodyPose, Header, MarkerBox, MarkerSet, MemberPose
from nodes.render.meshes import MeshError, load_obj, load_rtg
from nodes.render.preview import Preview
from nodes.render.renderer import CharacterRenderer, draw_overlay
from tests.conftest import ROOT

BODY = load_body("full_body")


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


@pytest.mark.parametrize("character", ["gingy", "cylinders", "seed_gingy"])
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


def test_seed_gingy_colours_match_the_seed_picture(seed_dir):
    r = CharacterRenderer(BODY, "seed_gingy", 640, 480)
    img = r.render(pose_segments({}))
    torso = img[190:240, 305:335].reshape(-1, 3).mean(axis=0)  # BGR: orange dough, as in gingy_opengl.png
    assert torso[2] > 150 and torso[1] > 60 and torso[0] < 80
    r.release()


def test_overlay_draws_boxes_and_skeleton():
    img = np.zeros((100, 100, 3), np.uint8)
    box = MarkerBox(colour="red", rank=0, area=100, centroid=(50, 50), center=(50, 50), size=(20, 10),
                    angle_deg=0, axis=(1, 0), length=20, width=10)
    markers = MarkerSet(header=Header(seq=0, stamp_ns=0), width=100, height=100, boxes=[box])
    pose = BodyPose(header=Header(seq=0, stamp_ns=0), root=(10, 90), members=[
        MemberPose(name="torso", abs_deg=0, rel_deg=0, conf=1, joint=(10, 90), end=(10, 60))])
    out = draw_overlay(img, markers, pose)
    assert out[45, 50, 2] > 200  # box edge in red
    assert out[75, 10].min() > 200  # skeleton line in white
    assert img.max() == 0  # the input frame is not drawn on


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


def test_no_egl_is_one_clear_line_naming_the_library(monkeypatch):
    import ctypes.util

    from nodes.render import renderer

    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    with pytest.raises(renderer.RenderError, match=r"libEGL\.so\.1 is missing"):
        renderer.create_context()
