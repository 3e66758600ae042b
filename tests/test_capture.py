"""Capture sources: the fake camera (deterministic, with truth), files, folders, bad input."""

import subprocess
import sys

import cv2
import numpy as np
import pytest

from body.bvh import BvhWriter
from body.model import forward_kinematics, load_body, wrap
from body.motion_csv import read_motion_csv
from nodes.capture.motions import SCRIPTED, Motion
from nodes.capture.sources import FolderSource, SourceError, SyntheticSource, VideoSource, open_source
from nodes.capture.synthetic import FABRIC_BGR, PRESETS, Realism
from nodes.segment.core import load_table, seed_hsv
from tests.conftest import ROOT

BODY = load_body("full_body")


def synth(motion="wave", realism=None, seed=0):
    return SyntheticSource(BODY, motion, 30, 640, 480, realism or Realism(), seed)


def test_fake_camera_is_deterministic_and_knows_the_truth():
    a, b = synth(seed=5), synth(seed=5)
    for _ in range(3):
        fa, fb = a.read(), b.read()
        assert np.array_equal(fa.image, fb.image)
    assert set(fa.truth.abs_deg) == set(BODY.members)
    rel = fa.truth.rel_deg
    assert wrap(fa.truth.abs_deg["forearm_left"] - fa.truth.abs_deg["upper_arm_left"]) == pytest.approx(rel["forearm_left"])


def test_the_seed_alone_decides_the_hard_presets_randomness():
    """Every random knob on (noise, clutter, texture, ragged edges, spurious objects): one seed gives the
    same frames every time, another seed other frames of the same motion and preset."""
    hard = PRESETS["studio"]
    a, b, c = synth(realism=hard, seed=5), synth(realism=hard, seed=5), synth(realism=hard, seed=6)
    for _ in range(3):
        fa, fb, fc = a.read(), b.read(), c.read()
        assert np.array_equal(fa.image, fb.image) and fa.truth == fb.truth
        differ = np.any(fa.image != fc.image, axis=2)
        assert differ.mean() > 0.2, differ.mean()  # the sensor noise alone differs nearly everywhere


def test_fabric_colours_sit_inside_the_seed_filters_with_margin():
    table = {f.colour: f for f in load_table("seed").filters}
    for colour, bgr in FABRIC_BGR.items():
        f = table[colour]
        for gain in (0.85, 1.15):  # the hard preset's lighting swing
            px = np.clip(np.array([[bgr]], np.float32) * gain, 0, 255).astype(np.uint8)
            h, s, v = (int(x[0, 0]) for x in seed_hsv(px))
            assert f.matches(h, s, v), (colour, gain, h, s, v)


def test_every_scripted_motion_stays_in_frame():
    for name in SCRIPTED:
        m = Motion(name, BODY)
        for t in np.linspace(0, 6, 25):
            p = m.pose(float(t))
            rel = {n: wrap(p.abs_deg[n] - p.abs_deg[BODY.members[n].father]) if BODY.members[n].father else p.abs_deg[n]
                   for n in BODY.members}
            for seg in forward_kinematics(BODY, rel, p.root).values():
                assert 0 <= seg.end[0] <= 640 and 0 <= seg.end[1] <= 480, (name, t)


def test_bvh_motion_drives_the_fake_camera(tmp_path):
    path = tmp_path / "m.bvh"
    w = BvhWriter(path, BODY, 1 / 30, 480)
    for k in range(20):
        w.write(BODY.position, {"upper_arm_left": -160 + 4 * k})
    w.close()
    src = SyntheticSource(BODY, str(path), 30, 640, 480, Realism(), 0)
    frames = [src.read() for _ in range(21)]
    assert frames[-1] is None  # the motion's length ends the stream
    assert frames[10].truth.abs_deg["upper_arm_left"] == pytest.approx(-120, abs=1e-6)


def test_folder_source_reads_sorted_images_and_rejects_other_files(tmp_path):
    for i in (2, 0, 1):
        cv2.imwrite(str(tmp_path / f"f{i}.png"), np.full((8, 8, 3), i * 50, np.uint8))
    src = FolderSource(tmp_path, 10)
    assert [int(src.read().image[0, 0, 0]) for _ in range(3)] == [0, 50, 100] and src.read() is None
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(SourceError, match=r"notes\.txt is not an image"):
        FolderSource(tmp_path, 10)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SourceError, match="has no images"):
        FolderSource(empty, 10)


def test_video_source_and_truncated_file(tmp_path):
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25, (64, 48))
    for i in range(30):
        w.write(np.full((48, 64, 3), i * 8, np.uint8))
    w.release()
    src = VideoSource(path)
    assert src.fps == pytest.approx(25)
    assert sum(1 for _ in iter(src.read, None)) == 30
    cut = tmp_path / "cut.avi"
    cut.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    src = VideoSource(cut)
    n = sum(1 for _ in iter(src.read, None))
    assert 0 < n < 30
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video at all")
    with pytest.raises(SourceError, match="not a video OpenCV can read"):
        VideoSource(junk)


def test_seed_debug_video_reads(seed_dir):
    src = open_source(str(seed_dir / "images" / "real_capture_boxes.avi"), body=BODY, motion="wave", fps=30,
                      width=640, height=480, realism=Realism(), seed=0)
    assert sum(1 for _ in iter(src.read, None)) == 68


def test_missing_sources_are_one_line_errors(tmp_path):
    with pytest.raises(SourceError, match="no such file or folder"):
        open_source(str(tmp_path / "nope.mp4"), body=BODY, motion="wave", fps=30, width=640, height=480,
                    realism=Realism(), seed=0)
    with pytest.raises(SourceError, match="camera 9: no such camera"):
        open_source("9", body=BODY, motion="wave", fps=30, width=640, height=480, realism=Realism(), seed=0)


def test_write_cli_produces_frames_and_truth(tmp_path):
    r = subprocess.run([sys.executable, "-m", "nodes.capture", "--motion", "squat", "--frames", "12", "--write",
                        str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert len(list(tmp_path.glob("frame_*.png"))) == 12
    rows = read_motion_csv(tmp_path / "truth.csv")
    assert len(rows) == 12 and float(rows[5]["time_s"]) == pytest.approx(5 / 30, abs=1e-6)


def test_write_cli_grabs_frames_of_a_real_video_for_calibration(tmp_path, seed_dir):
    video = seed_dir / "images" / "real_capture_boxes.avi"
    r = subprocess.run([sys.executable, "-m", "nodes.capture", "--source", str(video), "--frames", "2", "--write",
                        str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    frames = sorted(tmp_path.glob("frame_*.png"))
    assert len(frames) == 2 and not (tmp_path / "truth.csv").exists()  # no truth for a real video
    cap = cv2.VideoCapture(str(video))
    ok, first = cap.read()
    assert ok and np.array_equal(cv2.imread(str(frames[0])), first)
    r = subprocess.run([sys.executable, "-m", "nodes.capture", "--source", "37", "--write", str(tmp_path)],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no such camera" in r.stderr and "Traceback" not in r.stderr
