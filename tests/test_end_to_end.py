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
from body.model import load_body, relative_from_absolute, wrap
from body.motion_csv import read_motion_csv
from nodes.record.mcap_io import read_all
from nodes.skeleton.bothways import both_ways
from nodes.skeleton.core import SkeletonSolver
from nodes.skeleton.export import MotionFiles
from tests.conftest import ROOT, graph_processes, launch
from tests.pixels import clear_of, drawn, on_member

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
    files = summary["accuracy_motion_files"]  # motion.csv's rows (both ways) against the same truths
    assert files["frames"] == 60 and files["mean_deg"] <= 1.0 and files["identity_swaps"] == 0
    assert f"the motion files' error against the source's truth over 60 frames: mean {files['mean_deg']:.2f}" in r.stdout


def test_the_rendered_character_follows_the_solved_pose(run):
    """render.mp4 frame by frame against the /body/pose the render node was sent (session.mcap): at two
    moments of the jumping jack, each frame has the character's arms where that moment's pose has them, and
    not where the other moment's has them."""
    out, _ = run
    msgs, problem = read_all(out / "session.mcap", ["/body/pose"])
    assert problem is None
    poses = {m.message.header.seq: m.message for m in msgs}
    frames = []
    cap = cv2.VideoCapture(str(out / "render.mp4"))
    while (got := cap.read())[0]:
        frames.append(got[1])
    assert sorted(poses) == list(range(60)) and len(frames) == 60

    def raised(seq):
        return next(abs(m.abs_deg) for m in poses[seq].members if m.name == "upper_arm_left")
    down, up = max(range(60), key=raised), min(range(60), key=raised)  # the left arm lowest, and highest
    assert raised(down) - raised(up) > 60, (raised(down), raised(up))
    body, bg = load_body("full_body"), frames[0][5, 5]  # the background colour, as encoded
    arms = ["upper_arm_left", "forearm_left", "upper_arm_right", "forearm_right"]
    for shown, other in ((up, down), (down, up)):
        points = clear_of(on_member(poses[shown], arms), poses[other], body)  # only `shown` has a member here
        assert len(points) >= 20, (shown, len(points))
        assert drawn(frames[shown], points, bg) >= 0.9, shown
        assert drawn(frames[other], points, bg) <= 0.05, shown


@pytest.fixture(scope="module")
def mixamo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("mixamo")
    r = launch("full_body.yaml", f"out:={out}", "frames:=60", "motion:=jumping_jack", "skeleton:=mixamo",
               "height:=1.62", "render:=false", "evaluate:=false", timeout=240)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    return out, r


# member -> (bone at its joint, where its free end is: "tail" of that bone, or the head of the bone named)
BONES = {
    "members": {m: (m, "tail") for m in ("head", "forearm_left", "forearm_right", "shin_left", "shin_right")}
    | {"upper_arm_left": ("upper_arm_left", "forearm_left"), "thigh_right": ("thigh_right", "shin_right"),
       "upper_arm_right": ("upper_arm_right", "forearm_right"), "thigh_left": ("thigh_left", "shin_left")},
    "mixamo": {"torso": ("Hips", "Neck"), "head": ("Head", "tail"), "upper_arm_left": ("LeftArm", "LeftForeArm"),
               "forearm_left": ("LeftForeArm", "LeftHand"), "upper_arm_right": ("RightArm", "RightForeArm"),
               "forearm_right": ("RightForeArm", "RightHand"), "thigh_left": ("LeftUpLeg", "LeftLeg"),
               "shin_left": ("LeftLeg", "LeftFoot"), "thigh_right": ("RightUpLeg", "RightLeg"),
               "shin_right": ("RightLeg", "RightFoot")},
}
MIXAMO_NAMES = {"Hips", "Spine", "Spine1", "Spine2", "Neck", "Head"} | {
    f"{side}{part}" for side in ("Left", "Right")
    for part in ("Shoulder", "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot", "ToeBase")}


def blender_import(path, *args):
    assert BLENDER.exists(), "make test installs .venv-blender (requirements-blender.txt)"
    r = subprocess.run([str(BLENDER), str(ROOT / "tools" / "blender_check.py"), str(path), *args],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("variant, height", [("members", 1.75), ("mixamo", 1.62)])
def test_blender_imports_motion_bvh_with_the_angles_of_motion_csv(run, mixamo_run, variant, height):
    """Each naming, as Blender imports it: every member's angle from the joint positions, and the rest pose
    (the T-pose) as tall as the actor, feet on the floor once the motion plays."""
    out = (run if variant == "members" else mixamo_run)[0]
    data = blender_import(out / "motion.bvh")
    rows = read_motion_csv(out / "motion.csv")
    if variant == "mixamo":
        assert set(data["rest"]) == MIXAMO_NAMES
    checked = 0
    for row, joints in zip(rows, data["frames"], strict=False):
        for name, (bone, end) in BONES[variant].items():
            (hx, _, hz) = joints[bone][0]
            (tx, _, tz) = joints[bone][1] if end == "tail" else joints[end][0]
            blender_abs = math.degrees(math.atan2(-(tx - hx), tz - hz))
            diff = abs((blender_abs - float(row[f"abs_{name}"]) + 180) % 360 - 180)
            assert diff < 0.05, (name, row["frame"], blender_abs, row[f"abs_{name}"])
            checked += 1
    assert checked == 60 * len(BONES[variant])
    tops = [z for head, tail in data["rest"].values() for z in (head[2], tail[2])]
    assert max(tops) - min(tops) == pytest.approx(height, rel=0.005)  # metres, head top to soles
    hips = BONES[variant]["torso"][0] if variant == "mixamo" else "torso"
    assert data["frames"][0][hips][0][2] == pytest.approx(-min(tops), abs=1e-4)  # playing: the soles at 0
    for name in ("upper_arm_left", "forearm_right"):  # a T-pose: the arms level
        (_, _, hz), (_, _, tz) = data["rest"][BONES[variant][name][0]]
        assert tz == pytest.approx(hz, abs=1e-4)


def test_blender_imports_motion_glb_the_character_skinned_to_the_motion(run):
    """motion.glb through Blender's own glTF importer: the rig's bones, one keyframe per row of motion.csv at
    its time, the joint positions giving its angles, and the character's mesh bound to those bones."""
    out, _ = run
    data = blender_import(out / "motion.glb", "--fps", "30")
    rows = read_motion_csv(out / "motion.csv")
    bones = {n for n in load_body("full_body").members} | {f"{n}_end" for n in ("head", "forearm_left",
             "forearm_right", "shin_left", "shin_right")}
    assert set(data["rest"]) == bones
    assert data["keys"] == pytest.approx([float(r["time_s"]) * 30 for r in rows], abs=1e-3) and len(rows) == 60
    ends = {"upper_arm_left": "forearm_left", "thigh_right": "shin_right", "torso": "head"} | {
        n: f"{n}_end" for n in ("head", "forearm_left", "forearm_right", "shin_left", "shin_right")}
    for row, joints in zip(rows, data["frames"], strict=True):
        for name, end in ends.items():
            (hx, _, hz), (tx, _, tz) = joints[name][0], joints[end][0]
            diff = (math.degrees(math.atan2(-(tx - hx), tz - hz)) - float(row[f"abs_{name}"]) + 180) % 360 - 180
            assert abs(diff) < 0.05, (name, row["frame"], diff)
    character = next(m for m in data["meshes"] if m["name"] == "gingy")
    assert character["vertices"] > 1000 and set(load_body("full_body").members) <= set(character["groups"])


def test_an_offline_runs_motion_files_are_the_clip_solved_both_ways(run, tmp_path):
    """Offline, the skeleton writes its motion files again at the end from both passes: exactly what the core
    gives for the markers it was sent (read back from the log), and the forward pass is what /body/pose
    carried."""
    out, r = run
    msgs, _ = read_all(out / "session.mcap", ["/markers", "/body/pose"])
    markers = [m.message for m in msgs if m.topic == "/markers"]
    poses = [m.message for m in msgs if m.topic == "/body/pose"]
    body = load_body("full_body")
    solver = SkeletonSolver(body)
    forward = [solver.solve(m.boxes, m.header.stamp_ns) for m in markers]
    assert [[p.abs_deg for p in pose.members] for pose in poses] == [[s.abs_deg[n] for n in body.members]
                                                                      for s in forward]
    merged = both_ways([(m.boxes, m.header.stamp_ns) for m in markers], forward, solver)
    files = MotionFiles(tmp_path, body)
    for m, sol in zip(markers, merged, strict=True):
        files.write(m.header.seq, m.header.stamp_ns, m.fps, m.height, sol, relative_from_absolute(body, sol.abs_deg))
    files.close()
    assert (tmp_path / "motion.csv").read_bytes() == (out / "motion.csv").read_bytes()
    assert (tmp_path / "motion.bvh").read_bytes() == (out / "motion.bvh").read_bytes()
    assert not (out / ".both_ways").exists() and "(both ways)" in r.stdout + r.stderr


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
    log = tmp_path / "session.mcap"

    def images_in_log() -> int:
        return sum(1 for m in read_all(log)[0] if m.topic == "/camera/image") if log.exists() else 0
    try:
        deadline = time.monotonic() + 60
        while (before := images_in_log()) < 60 and time.monotonic() < deadline:  # two seconds of camera
            time.sleep(0.5)
        assert before >= 60, f"only {before} images in the log after 60 s"
        recorder = [p for p in graph_processes(str(tmp_path))
                    if b"record.json" in open(f"/proc/{p}/cmdline", "rb").read()]
        assert recorder
        os.kill(recorder[0], signal.SIGKILL)
        deadline = time.monotonic() + 10
        while recorder[0] in graph_processes(str(tmp_path)) and time.monotonic() < deadline:
            time.sleep(0.05)
        msgs, problem = read_all(log)
        assert sum(1 for m in msgs if m.topic == "/camera/image") >= before  # what was readable still is
        assert problem is not None  # no footer: the file was cut mid-way, yet readable up to its last chunk
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)


def test_an_offline_run_stopped_with_ctrl_c_keeps_the_forward_motion_files_whole(tmp_path):
    """Ctrl-C before the clip's end: there is no end to solve back from, so the skeleton leaves the files the
    forward pass wrote, every row whole, and says so in one line."""
    proc = subprocess.Popen([sys.executable, "-m", "launch", "full_body.yaml", f"out:={tmp_path}", "render:=false",
                             "frames:=5000"], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        csv_path, deadline = tmp_path / "motion.csv", time.monotonic() + 90
        while time.monotonic() < deadline and (not csv_path.exists() or len(csv_path.read_text().splitlines()) < 62):
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, out[-2000:]
    rows = read_motion_csv(csv_path)
    assert len(rows) >= 61 and [int(r["frame"]) for r in rows] == list(range(len(rows)))
    assert read_bvh(tmp_path / "motion.bvh").motion.shape[0] == len(rows)
    assert "stopped: the motion files keep the forward pass" in out and "(both ways)" not in out
    assert not (tmp_path / ".both_ways").exists()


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


def _kill_node_mid_run(tmp_path, node: str, *args: str, frames: int = 150, within: float = 60):
    """SIGKILL `node` in a live run of `frames` frames, once motion.csv has rows (it is flushed every 30); (exit
    code, output, seconds from the kill to the launcher's exit). A run still going `within` s after the kill
    fails the test."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), EMC_TEST_MARK=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-m", "launch", "full_body.yaml", f"out:={tmp_path}", "realtime:=true",
                             f"frames:={frames}", *args], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        csv, deadline = tmp_path / "motion.csv", time.monotonic() + 60
        while time.monotonic() < deadline and not (csv.exists() and csv.read_text().count("\n") > 1):
            time.sleep(0.1)
        assert csv.exists() and csv.read_text().count("\n") > 1, "no pose written within 60 s"
        victim = [p for p in graph_processes(str(tmp_path))
                  if f"{node}.json".encode() in open(f"/proc/{p}/cmdline", "rb").read()]
        assert victim, f"no {node} process"
        os.kill(victim[0], signal.SIGKILL)
        killed = time.monotonic()
        try:
            out, _ = proc.communicate(timeout=within)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the graph was still running {within:.0f} s after {node} was killed")
        return proc.returncode, out, time.monotonic() - killed
    finally:
        if proc.poll() is None:
            proc.kill()  # its nodes die with it (PR_SET_PDEATHSIG)
            proc.communicate()


def _every_frame_handled_or_counted(tmp_path, last: int | None = None) -> list[int]:
    """motion.csv's frame numbers: increasing, and with the frames live delivery skipped (the skeleton's
    `dropped`, counted from gaps in the camera's sequence numbers) they account for every frame up to the
    last one (`last`, if given). How many are skipped depends on the machine's load; that each is counted
    does not."""
    frames = [int(r["frame"]) for r in read_motion_csv(tmp_path / "motion.csv")]
    skipped = json.loads((tmp_path / "summary.json").read_text())["nodes"]["skeleton"]["dropped"]
    assert frames and frames == sorted(set(frames)) and frames[0] >= 0, frames
    assert len(frames) + skipped == frames[-1] + 1, (len(frames), skipped, frames[-1])
    if last is not None:
        assert frames[-1] == last, frames[-1]
    return frames


def test_sigkilled_required_node_stops_the_graph_with_a_clear_line_and_valid_outputs(tmp_path):
    # 3000 live frames would take 100 s: only the shutdown a required node's death causes ends it in time
    code, out, after_kill = _kill_node_mid_run(tmp_path, "segment", "render:=false", frames=3000, within=45)
    assert code == 1 and "required node 'segment'" in out and "Traceback" not in out, out[-3000:]
    assert "shutting down: required node 'segment' died" in out and "goes on without it" not in out
    assert after_kill < 30, f"{after_kill:.1f} s from the kill to the end: not stopped at once"  # real: ~2 s
    assert not graph_processes(str(tmp_path))
    frames = _every_frame_handled_or_counted(tmp_path)
    assert len(frames) >= 30 and frames[-1] < 2999  # what was handled before the kill, flushed
    assert read_bvh(tmp_path / "motion.bvh").motion.shape[0] == len(frames)  # closed, complete, readable
    assert json.loads((tmp_path / "summary.json").read_text())["exit_code"] == 1


def test_sigkilled_render_node_leaves_the_rest_of_the_graph_running(tmp_path):
    code, out, _ = _kill_node_mid_run(tmp_path, "render")
    assert "node 'render' exited with status -9; the graph goes on without it" in out and "Traceback" not in out
    assert code == 1  # the run still says something failed
    # the pose chain never noticed: it ran to the last frame, and each frame live (latest) delivery skipped
    # under this machine's load is counted
    frames = _every_frame_handled_or_counted(tmp_path, last=149)
    assert json.loads((tmp_path / "summary.json").read_text())["nodes"]["skeleton"]["frames_in"] == len(frames)
    assert not (tmp_path / "render.mp4").exists()  # no half-written video under the final name
