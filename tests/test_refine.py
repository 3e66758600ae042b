"""`python -m cameras.refine`: a bumped camera's pose refined from the actor's own fabrics in a run's log, on
the fake rig against its truth; the shared Levenberg-Marquardt; and bad inputs (one line, exit 2, nothing
written)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from bench.pose3d import Take, film, solve_take
from body.model import load_body
from cameras import refine as rf
from cameras.camera import Camera, load_cameras, rotation_error_deg, save_cameras
from cameras.fake import make_rig
from messages import Header
from nodes.record.mcap_io import LogWriter
from tests.conftest import ROOT, launch

BODY = load_body("full_body")
RIG = make_rig(2)
CLIPS = ("mocap:dance_a", "mocap:punch@70", "mocap:kick")  # 160 frame sets: the actor turning, reaching, kicking
BASE = (RIG[1].centre - RIG[0].centre) / np.linalg.norm(RIG[1].centre - RIG[0].centre)


def bump(cam: Camera, deg: float, cm: float, seed: int = 1, keep_baseline: bool = True) -> Camera:
    """`cam` knocked: turned `deg` about a random axis and moved `cm` (across the baseline, so that its
    length, the refinement's scale, stays; else in any direction)."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    R = cv2.Rodrigues(axis / np.linalg.norm(axis) * np.radians(deg))[0] @ cam.R
    d = rng.normal(size=3)
    if keep_baseline:
        d -= (d @ BASE) * BASE
    C = cam.centre + d / np.linalg.norm(d) * cm / 100
    return Camera(cam.name, cam.width, cam.height, cam.K, cam.dist, R, -R @ C)


def errors(cam: Camera, truth: Camera) -> tuple[float, float]:
    """(rotation deg, centre cm across the baseline: what the images can tell) from the truth."""
    d = cam.centre - truth.centre
    return rotation_error_deg(cam.R, truth.R), float(100 * np.linalg.norm(d - (d @ BASE) * BASE))


def write_log(path: Path, takes: list[Take], repeat: int = 1) -> Path:
    """A run's log as the graph records it: each camera's /NAME/body/pose and /NAME/markers, stamped by source
    time (a take after another 10 s on)."""
    w = LogWriter(path)
    t0, seq = 0, 0
    for take in takes:
        for poses, markers in zip(take.poses, take.markers, strict=True):
            for _ in range(repeat):
                stamp = t0 + round(seq * 1e9 / 30)
                for cam, pose, ms in zip(RIG, poses, markers, strict=True):
                    h = Header(seq=seq, stamp_ns=stamp, frame_id=cam.name)
                    w.write(f"/{cam.name}/body/pose", pose.model_copy(update={"header": h}))
                    w.write(f"/{cam.name}/markers", ms.model_copy(update={"header": h}))
                seq += 1
        t0 += round(10e9)
    w.close()
    return path


@pytest.fixture(scope="module")
def takes() -> list[Take]:
    return [film(BODY, RIG, clip) for clip in CLIPS]


@pytest.fixture(scope="module")
def log(takes: list[Take], tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_log(tmp_path_factory.mktemp("refine") / "session.mcap", takes)


def _refine(cams: list[Camera], log: Path) -> rf.Refined:
    return rf.refine(cams, rf.read_sightings(log, cams))


def test_a_bumped_camera_comes_back_to_its_place(takes, log):
    """Camera 1 knocked by 3 deg and 8 cm: refined from the actor's fabrics back within 0.25 deg and 1.5 cm of
    the truth (measured: 0.04 deg, 0.11 cm; the bumped pose fails both), and the 3-D member directions the
    solver gives with it are those of the true rig, not of the bumped one. (Knocked by 2 deg and 5 cm, as this
    test was first written, the directions had come to lose only 0.03 deg: too little to tell refined from
    bumped.)"""
    bumped = [RIG[0], bump(RIG[1], 3.0, 8.0)]
    res = _refine(bumped, log)
    deg, cm = errors(res.cameras[1], RIG[1])
    assert deg < 0.25 and cm < 1.5, (deg, cm)
    assert errors(bumped[1], RIG[1])[0] > 0.25 and errors(bumped[1], RIG[1])[1] > 1.5
    assert res.cameras[0] is RIG[0]  # the world (camera 0) stays
    assert np.linalg.norm(res.cameras[1].centre - RIG[0].centre) == pytest.approx(
        np.linalg.norm(bumped[1].centre - RIG[0].centre), abs=1e-9)  # the scale: the input's baseline
    assert res.after["cam1"].median_px < 0.5 * res.before["cam1"].median_px
    assert res.std_deg["cam1"] < rf.MAX_STD_DEG
    # what it is for: the 3-D directions (the solver's mean error over the take, deg)
    mean = {}
    for name, cams in (("true", RIG), ("bumped", bumped), ("refined", res.cameras)):
        acc = [solve_take(BODY, cams, t)[0].report() for t in takes]
        mean[name] = sum(a["mean_deg"] * a["frames"] for a in acc) / sum(a["frames"] for a in acc)
    # (measured: true 3.674, bumped 5.504, refined 3.628: the rest is the solver's own error on this take; knocked
    # 2 deg / 5 cm before: 3.889 / 4.066 / 3.890, and earlier 5.30 / 5.83 / 5.30, so the margin is relative)
    lost = mean["bumped"] - mean["true"]
    assert lost > 0.05 and mean["refined"] - mean["true"] < 0.2 * lost, mean


def test_a_move_along_the_baseline_is_the_part_it_cannot_see(log):
    """Images fix the rig but for its size: a move in any direction comes back but for its part along the
    baseline (kept as the input has it), the rotation all the same."""
    bumped = [RIG[0], bump(RIG[1], 2.0, 5.0, seed=3, keep_baseline=False)]
    res = _refine(bumped, log)
    deg, across = errors(res.cameras[1], RIG[1])
    along = abs((bumped[1].centre - RIG[1].centre) @ BASE)
    assert deg < 0.25 and across < 1.5
    assert abs(np.linalg.norm(res.cameras[1].centre - RIG[1].centre) - along) < 0.015  # the along part stays


def test_the_command_writes_the_refined_rig(log, tmp_path):
    cams = tmp_path / "cameras.yaml"
    save_cameras(cams, [RIG[0], bump(RIG[1], 2.0, 5.0)], {"cam0": 0.05, "cam1": 0.06})
    out = tmp_path / "refined.yaml"
    assert rf.main(["--log", str(log), "--cameras", str(cams), "--out", str(out)]) == 0
    got = load_cameras(out)
    assert errors(got["cam1"], RIG[1])[0] < 0.25
    assert np.allclose(got["cam0"].R, RIG[0].R, atol=1e-9) and np.allclose(got["cam0"].t, RIG[0].t, atol=1e-9)
    assert np.array_equal(got["cam1"].K, RIG[1].K)  # the lens as calibrated
    assert "refined by python -m cameras.refine" in out.read_text()


def _run(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "cameras.refine", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=60)


def _refused(r: subprocess.CompletedProcess, *words: str) -> str:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def test_bad_inputs_are_one_line_and_exit_2(takes, tmp_path):
    cams = tmp_path / "cameras.yaml"
    save_cameras(cams, [RIG[0], bump(RIG[1], 2.0, 5.0)])
    out = tmp_path / "refined.yaml"
    _refused(_run("--log", tmp_path / "none.mcap", "--cameras", cams, "--out", out), "no such log file")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + os.urandom(300))
    _refused(_run("--log", junk, "--cameras", cams, "--out", out), "corrupt or truncated")
    # a log without camera 1's frames
    one = tmp_path / "one.mcap"
    w = LogWriter(one)
    for pose in [p[0] for p in takes[0].poses]:
        w.write("/cam0/body/pose", pose)
    w.close()
    _refused(_run("--log", one, "--cameras", cams, "--out", out), "no frames of camera cam1")
    # too short a take: how many sightings it found, how many are needed
    short = Take(takes[2].poses[:20], takes[2].markers[:20], takes[2].truth[:20], "", 0.0)
    line = _refused(_run("--log", write_log(tmp_path / "short.mcap", [short]), "--cameras", cams, "--out", out),
                    f"at least {rf.MIN_SIGHTINGS} are needed", "record a longer take")
    assert int(line.split(": ")[2].split()[0]) < rf.MIN_SIGHTINGS
    # an actor standing still: thousands of sightings, of one pose
    still = Take(takes[0].poses[:1], takes[0].markers[:1], takes[0].truth[:1], "", 0.0)
    _refused(_run("--log", write_log(tmp_path / "still.mcap", [still], repeat=120), "--cameras", cams, "--out", out),
             "barely moved")
    # the input as the output
    _refused(_run("--log", tmp_path / "none.mcap", "--cameras", cams, "--out", cams), "is the input")
    assert not out.exists() and not list(tmp_path.glob(".refined*"))  # nothing written, not even half


def test_a_camera_moved_too_far_is_sent_back_to_calibration(log, tmp_path):
    far = [RIG[0], bump(RIG[1], 14.0, 20.0)]
    with pytest.raises(rf.RefineError, match="calibrate"):
        _refine(far, log)


def test_help_says_how_and_what(tmp_path):
    r = _run("--help")
    assert r.returncode == 0
    for words in ("--log", "--cameras", "--out", "baseline", "exit status 2", "Huber"):
        assert words in r.stdout


@pytest.mark.slow
def test_the_command_on_a_real_graph_run(tmp_path):
    """A real run (python -m launch two_cameras.yaml ... record:=true) of the fake rig, its session.mcap and a
    cameras.yaml with camera 1 bumped: the command puts it back (spin, one clip: within 0.8 deg from 2)."""
    out = tmp_path / "run"
    r = launch("two_cameras.yaml", f"out:={out}", "motion:=mocap:spin", "record:=true", "render:=false",
               "evaluate:=false", "--quiet", timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    cams = tmp_path / "cameras.yaml"
    save_cameras(cams, [RIG[0], bump(RIG[1], 2.0, 5.0)])
    got = _run("--log", out / "session.mcap", "--cameras", cams, "--out", tmp_path / "refined.yaml")
    assert got.returncode == 0, got.stderr
    assert "cam1" in got.stdout and "wrote" in got.stdout
    deg, cm = errors(load_cameras(tmp_path / "refined.yaml")["cam1"], RIG[1])
    assert deg < 0.8 and cm < 3.0, (deg, cm, got.stdout)
