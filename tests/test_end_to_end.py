"""The product as a user meets it: full_body.yaml on the fake camera, every output checked."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import cv2
import pytest

from body.bvh import read_bvh
from body.model import wrap
from body.motion_csv import read_motion_csv
from nodes.record.mcap_io import read_all
from tests.conftest import ROOT, graph_processes, launch

pytestmark = pytest.mark.slow
BLENDER = ROOT / ".venv-blender" / "bin" / "python"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    r = launch("full_body.yaml", f"out:={out}", "frames:=60", "record:=true", "motion:=jumping_jack", timeout=240)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    return out, r


def video_frames(path):
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    return n


def test_every_output_lands_and_is_valid(run):
    out, r = run
    rows = read_motion_csv(out / "motion.csv")
    assert [int(x["frame"]) for x in rows] == list(range(60))
    assert read_bvh(out / "motion.bvh").motion.shape[0] == 60
    assert video_frames(out / "render.mp4") == 60 and video_frames(out / "overlay.mp4") == 60
    msgs, problem = read_all(out / "session.mcap")
    assert problem is None
    counts = {}
    for m in msgs:
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert counts["/camera/image"] == counts["/body/pose"] == counts["/markers"] == 60
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_code"] == 0 and summary["nodes"]["skeleton"]["frames_in"] == 60
    acc = summary["accuracy"]
    assert acc["frames"] == 60 and acc["mean_deg"] <= 1.0 and acc["identity_swaps"] == 0
    assert "summary" in r.stdout and "skeleton" in r.stdout
    assert f"error against the source's truth over 60 frames: mean {acc['mean_deg']:.2f} deg" in r.stdout


def test_blender_imports_motion_bvh_with_the_angles_of_motion_csv(run):
    out, _ = run
    assert BLENDER.exists(), "make test installs .venv-blender (requirements-blender.txt)"
    r = subprocess.run([str(BLENDER), str(ROOT / "tools" / "blender_check.py"), str(out / "motion.bvh")],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    data = json.loads(r.stdout.strip().splitlines()[-1])
    rows = read_motion_csv(out / "motion.csv")
    leaves = ["head", "forearm_left", "forearm_right", "shin_left", "shin_right", "upper_arm_left", "thigh_right"]
    checked = 0
    for row, joints in zip(rows, data["frames"], strict=False):
        for name in leaves:
            (hx, _, hz), (tx, _, tz) = joints[name]
            blender_abs = math.degrees(math.atan2(-(tx - hx), tz - hz))
            diff = (blender_abs - float(row[f"abs_{name}"]) + 180) % 360 - 180
            assert abs(diff) < 0.05, (name, row["frame"], blender_abs, row[f"abs_{name}"])
            checked += 1
    assert checked == 60 * len(leaves)


def test_replaying_the_log_gives_an_identical_motion_csv(run, tmp_path):
    out, _ = run
    r = launch("full_body.yaml", f"source:={out / 'session.mcap'}", f"out:={tmp_path}", "render:=false", timeout=120)
    assert r.returncode == 0, r.stdout[-2000:]
    assert (tmp_path / "motion.csv").read_bytes() == (out / "motion.csv").read_bytes()
    r = subprocess.run([sys.executable, "-m", "launch.replay", "play", str(out / "session.mcap"), "--topics",
                        "/markers,/camera/truth", "full_body.yaml", f"out:={tmp_path / 'again'}", "render:=false"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-2000:]
    assert (tmp_path / "again" / "motion.csv").read_bytes() == (out / "motion.csv").read_bytes()


def test_replay_info(run):
    out, _ = run
    r = subprocess.run([sys.executable, "-m", "launch.replay", "info", str(out / "session.mcap")], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    assert "/camera/image" in r.stdout and "30.00" in r.stdout and "duration:" in r.stdout


def test_truncated_log_is_one_line_with_a_count(run, tmp_path):
    out, _ = run
    data = (out / "session.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    r = subprocess.run([sys.executable, "-m", "launch.replay", "info", str(cut)], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "readable messages" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_sigkilled_recorder_leaves_a_readable_log(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), EMC_TEST_MARK=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-m", "launch", "full_body.yaml", f"out:={tmp_path}", "record:=true",
                             "render:=false", "realtime:=true", "frames:=900"], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (tmp_path / "session.mcap").exists():
            time.sleep(0.1)
        time.sleep(3.5)
        recorder = [p for p in graph_processes(str(tmp_path))
                    if b"record.json" in open(f"/proc/{p}/cmdline", "rb").read()]
        assert recorder
        os.kill(recorder[0], signal.SIGKILL)
        time.sleep(0.5)
        msgs, problem = read_all(tmp_path / "session.mcap")
        images = sum(1 for m in msgs if m.topic == "/camera/image")
        assert images >= 60  # 3.5 s at 30 fps, less at most the last second
        assert problem is not None  # no footer: the file was cut mid-way, yet readable up to its last chunk
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)


def test_a_video_file_runs_the_whole_graph_and_the_pose_follows_the_actor(tmp_path):
    """The fake camera's frames as an MP4 (lossy, no truth attached): the graph still finds the actor."""
    frames = tmp_path / "frames"
    r = subprocess.run([sys.executable, "-m", "nodes.capture", "--motion", "arms_up_down", "--frames", "45",
                        "--write", str(frames)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    clip = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (640, 480))
    for png in sorted(frames.glob("frame_*.png")):
        writer.write(cv2.imread(str(png)))
    writer.release()
    out = tmp_path / "out"
    r = launch("full_body.yaml", f"source:={clip}", f"out:={out}", "render:=false", timeout=120)
    assert r.returncode == 0, r.stdout[-3000:]
    rows, truth = read_motion_csv(out / "motion.csv"), read_motion_csv(frames / "truth.csv")
    assert len(rows) == len(truth) == 45
    errors = [abs(wrap(float(a[f"abs_{m}"]) - float(t[f"abs_{m}"])))
              for a, t in zip(rows, truth, strict=True) for m in ("upper_arm_left", "forearm_right", "thigh_left")]
    assert sum(errors) / len(errors) < 2.0 and max(errors) < 8.0  # mp4v blurs the colours a little
    assert "accuracy" not in json.loads((out / "summary.json").read_text())  # a video has no truth


def test_upper_body_launch_file_the_seeds_own_tests(tmp_path):
    r = launch("upper_body.yaml", f"out:={tmp_path}", "frames:=45", timeout=120)
    assert r.returncode == 0, r.stdout[-3000:]
    rows = read_motion_csv(tmp_path / "motion.csv")
    assert len(rows) == 45 and "abs_thigh_left" not in rows[0]  # torso and arms only
    acc = json.loads((tmp_path / "summary.json").read_text())["accuracy"]
    assert acc["mean_deg"] <= 1.0 and acc["identity_swaps"] == 0
    assert video_frames(tmp_path / "render.mp4") == 45


def _kill_node_mid_run(tmp_path, node: str, *args: str):
    env = dict(os.environ, PYTHONPATH=str(ROOT), EMC_TEST_MARK=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-m", "launch", "full_body.yaml", f"out:={tmp_path}", "realtime:=true",
                             "frames:=150", *args], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (tmp_path / "motion.csv").exists():
        time.sleep(0.1)
    time.sleep(1.0)
    victim = [p for p in graph_processes(str(tmp_path)) if f"{node}.json".encode() in open(f"/proc/{p}/cmdline", "rb").read()]
    assert victim, f"no {node} process"
    os.kill(victim[0], signal.SIGKILL)
    out, _ = proc.communicate(timeout=60)
    return proc.returncode, out


def test_sigkilled_required_node_stops_the_graph_with_a_clear_line_and_valid_outputs(tmp_path):
    code, out = _kill_node_mid_run(tmp_path, "segment", "render:=false")
    assert code == 1 and "required node 'segment'" in out and "Traceback" not in out, out[-3000:]
    rows = read_motion_csv(tmp_path / "motion.csv")
    assert 10 < len(rows) < 150 and [int(r["frame"]) for r in rows] == list(range(len(rows)))
    assert read_bvh(tmp_path / "motion.bvh").motion.shape[0] == len(rows)  # closed, complete, readable
    assert json.loads((tmp_path / "summary.json").read_text())["exit_code"] == 1


def test_sigkilled_render_node_leaves_the_rest_of_the_graph_running(tmp_path):
    code, out = _kill_node_mid_run(tmp_path, "render")
    assert "node 'render' exited with status -9; the graph goes on without it" in out and "Traceback" not in out
    assert code == 1  # the run still says something failed
    # the pose chain never noticed: it ran to the last frame, and live (latest) delivery skipped no more
    # frames than a stall of this shared machine explains, each one counted
    frames = [int(r["frame"]) for r in read_motion_csv(tmp_path / "motion.csv")]
    skipped = json.loads((tmp_path / "summary.json").read_text())["nodes"]["skeleton"]["dropped"]
    assert frames == sorted(set(frames)) and frames[-1] == 149 and len(frames) + skipped == 150
    assert len(frames) >= 140
    assert not (tmp_path / "render.mp4").exists()  # no half-written video under the final name
