"""Markers in a real room: real photographs, marker-coloured things, real motion capture (cores only)."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from bench.accuracy import decode
from bench.corpus import build_clip, frames_of, load_corpus, read_truth
from body.accuracy import VISIBLE_SHARE, AccuracyTracker
from body.model import load_body, wrap
from nodes.capture.sources import SyntheticSource
from nodes.capture.synthetic import PRESETS
from nodes.components.core import MarkerFinder, open_labels
from nodes.components.node import make_finder
from nodes.segment.calibrate import calibrate
from nodes.segment.core import LabelLut, RoomModel, load_table
from nodes.skeleton.bothways import backward, both_ways, fill_gaps, merge
from nodes.skeleton.core import SkeletonSolver

TABLE = load_table("seed")
LUT = LabelLut(TABLE)
BODY = load_body("full_body")


def _near(box, point, radius):
    return np.hypot(box.centroid[0] - point[0], box.centroid[1] - point[1]) < radius


def test_the_room_model_learns_still_things_and_not_a_fabric_passing_over_one_of_its_colour():
    room_bgr = np.full((48, 64, 3), 120, np.uint8)
    room_bgr[4:20, 4:60] = (40, 110, 230)  # a still orange cushion, which the red filter may take too
    room = RoomModel(settle=10)
    for i in range(30):
        frame = room_bgr.copy()
        frame[8:14, 20 + i:28 + i] = (50, 30, 200)  # a red fabric sliding over it
        still = room.update(frame)
    assert still.shape == (24, 32)  # half resolution
    assert still[8:10, 2:30].all() and still[14:, :].all()  # the cushion beside the fabric, the floor
    assert not still[4:7, 25:28].any()  # where the fabric is now: its colour is not the cushion's
    moved = room_bgr.copy()
    moved[4:20, 4:60] = 120  # the cushion taken away: no longer still
    assert not room.update(moved)[2:10, 2:30].any()


def test_opening_removes_specks_but_keeps_a_fabric():
    rng = np.random.default_rng(0)
    labels = np.where(rng.random((120, 160)) < 0.3, 4, 0).astype(np.uint8)  # fur speckled "yellow"
    labels[40:80, 60:80] = 4  # a fabric 20 px wide
    out = open_labels(labels, 5)
    assert out[45:75, 63:77].all()
    assert np.count_nonzero(out[:, :40]) < 0.02 * out[:, :40].size


def test_a_green_sofa_bigger_than_the_torso_does_not_take_its_place():
    src = SyntheticSource(BODY, "wave", 30, 640, 480, PRESETS["plain"], 0)
    find, room, solver = make_finder(BODY, TABLE.colours), RoomModel(), SkeletonSolver(BODY)
    for i in range(40):
        f = src.read()
        img = f.image.copy()
        cv2.rectangle(img, (470, 300), (630, 420), (39, 180, 62), -1)  # the fabric's own green, 2.5x its area
        sol = solver.solve(find(LUT(img), room.update(img)), int(i * 1e9 / 30))
        assert sol.abs_deg["torso"] is not None and abs(wrap(sol.abs_deg["torso"] - f.truth.abs_deg["torso"])) < 5
        assert abs(sol.root[0] - f.truth.root[0]) < 15 and abs(sol.root[1] - f.truth.root[1]) < 15


def test_a_sofa_many_times_the_torsos_size_is_never_taken_for_it_at_its_own_scale():
    """The corpus's kick_cat (built-in filters) in the first two seconds, before the room is learned: the actor
    kicks, the body fits poorly, and a torso-colour blob taken at its own scale (to recover a track that had
    the torso wrong) was once the green sofa, 12x the torso's area: the whole body blown up 3.1x and held there
    for the clip (torso 110-136 deg off). A blob at most TRUST_BIGGER times the torso so far may be. After the
    kick the torso is read across its square blob for a few frames (90 deg off: since a stub's end is where its
    fabric ends, frames 30-37; before, none), mostly unsure, and found again."""
    spec = next(s for s in load_corpus() if s.name == "kick_cat")
    find, room, solver = make_finder(BODY, TABLE.colours), RoomModel(), SkeletonSolver(BODY)
    for i, (img, truth) in enumerate(frames_of(spec, BODY)):
        sol = solver.solve(find(LUT(img), room.update(img)), int(i * 1e9 / 30))
        assert solver._scale(None) < 1.5, i  # the actor's own is 0.85-1.15
        if i >= 38:  # the kick over, the torso found again
            assert abs(wrap(sol.abs_deg["torso"] - truth.abs_deg["torso"])) < 10, i


def test_the_backward_pass_starts_knowing_the_actors_size_and_leaves_the_sofa_alone(tmp_path):
    """The corpus's kick_cat as its MJPG clip (built-in filters), solved both ways. The backward pass used to
    start blind at the clip's end and take the green sofa, 8x the actor's torso, for the torso, with conf up to
    1.0 and the body around it 110-130 deg off, held while the merge took it for a third of the clip. Started
    from the forward pass's torso area (`afresh`), it begins on the actor."""
    spec = next(s for s in load_corpus() if s.name == "kick_cat")
    images = decode(build_clip(spec, tmp_path, BODY))
    truth = [true_abs["torso"] for true_abs, _visible in read_truth(tmp_path / spec.name / "truth.csv")]
    find, room, solver = make_finder(BODY, TABLE.colours), RoomModel(), SkeletonSolver(BODY)
    frames = [(find(LUT(image), room.update(image)), int(i * 1e9 / 30)) for i, image in enumerate(images)]
    forward = [solver.solve(*f) for f in frames]
    sofa = min(max(b.area for b in boxes if b.colour == "green") for boxes, _ in frames)
    back = [abs(wrap(s.abs_deg["torso"] - t)) for s, t in zip(backward(frames, solver.afresh()), truth, strict=True)]
    both = [abs(wrap(s.abs_deg["torso"] - t)) for s, t in zip(both_ways(frames, forward, solver), truth, strict=True)]
    assert len(both) == 47 and sofa > 8 * solver.torso_area
    assert max(back[32:]) < 10 and np.median(both) < 5, ([round(e) for e in back], [round(e) for e in both])


def test_a_forearm_hangs_where_an_upper_arm_turned_towards_the_camera_ends():
    """Real motion capture (the punch) on a plain background: the left upper arm turns towards the camera, its
    fabric a short stub as wide as ever. Hung a model length along it, the elbow was 49 px past the real one,
    so the forearm fitted best turned round and came out 90-180 deg off, at conf 1.0 by frame 63. A stub as
    wide as its fabric ends where its fabric does."""
    src = SyntheticSource(BODY, "mocap:punch", 30, 640, 480, PRESETS["plain"], 0)
    find, room, solver = make_finder(BODY, TABLE.colours), RoomModel(), SkeletonSolver(BODY)
    frames, truths = [], []
    while (f := src.read()) is not None:
        frames.append((find(LUT(f.image), room.update(f.image)), int(len(frames) * 1e9 / 30)))
        truths.append(f.truth.abs_deg)
    forward = [solver.solve(*frame) for frame in frames]
    both = both_ways(frames, forward, solver)
    errors = [abs(wrap(s.abs_deg["forearm_left"] - t["forearm_left"])) for s, t in zip(both, truths, strict=True)]
    assert len(errors) == 65 and max(errors[55:]) < 10, [round(e) for e in errors[50:]]


def test_a_whole_torso_in_view_is_not_left_for_a_torso_kept_as_predicted(tmp_path):
    """The corpus's spinkick_cat as its MJPG clip (built-in filters): the arms pass in front of the torso, whose
    blob shrinks, so the body kept the torso as predicted, its forecast ran on, and once the torso blob was whole
    again a body built around a small green scrap (the torso still "as predicted") beat it: 90-105 deg off for
    the rest of the clip. A body keeping the torso as predicted now pays for a whole torso blob it leaves
    unexplained, and that blob is judged afresh against it."""
    spec = next(s for s in load_corpus() if s.name == "spinkick_cat")
    frames = decode(build_clip(spec, tmp_path, BODY))
    truth = read_truth(tmp_path / spec.name / "truth.csv")
    find, room, solver = make_finder(BODY, TABLE.colours), RoomModel(), SkeletonSolver(BODY)
    errors = []
    for i, (image, (true_abs, _visible)) in enumerate(zip(frames, truth, strict=True)):
        sol = solver.solve(find(LUT(image), room.update(image)), int(i * 1e9 / 30))
        errors.append(abs(wrap(sol.abs_deg["torso"] - true_abs["torso"])))
    assert len(errors) == 39 and max(errors) < 20, [round(e) for e in errors]


def test_an_actor_getting_up_is_found_again_turned_round_after_the_torso_was_lost(tmp_path):
    """The corpus's getup_up_rocket_shop as its MJPG clip, calibrated from its calibration.png: the torso hides
    as the actor rolls (frames 44-60), the forecast runs on, and the body that comes back was held the wrong way
    round: 90 deg off, at conf up to 1.0, for the rest of the clip. Judged afresh facing either way, the torso
    is found again within a few frames and stays right."""
    spec = next(s for s in load_corpus() if s.name == "getup_up_rocket_shop")
    frames = decode(build_clip(spec, tmp_path, BODY))
    truth = read_truth(tmp_path / spec.name / "truth.csv")
    table = calibrate(cv2.imread(str(tmp_path / spec.name / "calibration.png")))
    lut, find, room, solver = LabelLut(table), make_finder(BODY, table.colours), RoomModel(), SkeletonSolver(BODY)
    errors = []
    for i, (image, (true_abs, _visible)) in enumerate(zip(frames, truth, strict=True)):
        sol = solver.solve(find(lut(image), room.update(image)), int(i * 1e9 / 30))
        errors.append(abs(wrap(sol.abs_deg["torso"] - true_abs["torso"])))
    assert len(errors) > 100 and max(errors[34:44]) < 10 and max(errors[65:]) < 10, [round(e) for e in errors]


def test_a_body_upside_down_keeps_the_size_its_limbs_fabrics_show(tmp_path):
    """The corpus's backflip_rocket as its MJPG clip, calibrated from its calibration.png, the forward pass of an
    offline run (`limb_scaled`, which full_body.yaml sets with both ways): upside down, the torso lies along the
    view and its blob, taken at its own scale, made the body a fraction of its size, so the limbs' blobs were too
    big to be limbs: 26.9 deg mean, p90 130 (still so with `limb_scaled` off, as live). The scale is now at least
    LIMB_SCALE_FLOOR of what the limbs' fabric widths give: 11.4, p90 24."""
    spec = next(s for s in load_corpus() if s.name == "backflip_rocket")
    frames = decode(build_clip(spec, tmp_path, BODY))
    truth = read_truth(tmp_path / spec.name / "truth.csv")
    table = calibrate(cv2.imread(str(tmp_path / spec.name / "calibration.png")))
    lut, find, room = LabelLut(table), make_finder(BODY, table.colours), RoomModel()
    solver = SkeletonSolver(BODY, limb_scaled=True)
    errors = []
    for i, (image, (true_abs, visible)) in enumerate(zip(frames, truth, strict=True)):
        sol = solver.solve(find(lut(image), room.update(image)), int(i * 1e9 / 30))
        errors += [180.0 if sol.abs_deg.get(m) is None else abs(wrap(sol.abs_deg[m] - true_abs[m]))
                   for m in true_abs if m != "head" and visible.get(m, 1.0) >= VISIBLE_SHARE]
    mean, p90 = float(np.mean(errors)), float(np.percentile(errors, 90))
    assert mean < 15 and p90 < 40, (round(mean, 1), round(p90, 1))


def test_a_fabric_held_still_stays_a_candidate_among_flickering_specks_once_the_room_is_learned():
    """Legs still while the arms wave: the thigh's fabric is as still as the room, so ranked by moving area it
    would lose its place to any speck that flickers in the room's shadows; the biggest by whole area stay."""
    labels = np.zeros((240, 320), np.uint8)
    for k in range(10):  # moving specks of the thigh's colour, each bigger than the fabric's moving area
        labels[10 + 20 * k:10 + 20 * k + 6, 250:260] = 1
    labels[100:140, 40:52] = 1  # the still fabric: 480 px
    still = np.zeros((120, 160), np.uint8)
    still[50:70, 20:26] = 255  # the room model (half resolution): the fabric's pixels unchanged for seconds
    boxes = MarkerFinder(["yellow"], {"yellow": 8}, 40, open_px=0)(labels, still)
    fabric = [b for b in boxes if _near(b, (45.5, 119.5), 3)]
    assert len(fabric) == 1 and fabric[0].static == 1.0 and fabric[0].area == 480, boxes
    assert len(boxes) == 9  # the 8 by moving area (specks and all), and the fabric by its whole area


def test_still_marker_coloured_things_are_learned_and_moving_fabric_is_not():
    src = SyntheticSource(BODY, "wave", 30, 640, 480, PRESETS["hard"].model_copy(update={"moving": 0, "fabrics": "seed"}), 3)
    find, room = make_finder(BODY, TABLE.colours), RoomModel()
    for _ in range(75):
        f = src.read()
        boxes = find(LUT(f.image), room.update(f.image))
    joint, end = f.truth.joints["forearm_left"]  # the waving forearm
    mid = ((joint[0] + end[0]) / 2, (joint[1] + end[1]) / 2)
    fabric = [b for b in boxes if b.colour == "blue" and _near(b, mid, 25)]
    assert fabric and fabric[0].static < 0.2, [(b.centroid, b.static) for b in boxes if b.colour == "blue"]
    actor = [pt for pair in f.truth.joints.values() for pt in pair]
    far = [b for b in boxes if min(np.hypot(b.centroid[0] - x, b.centroid[1] - y) for x, y in actor) > 120]
    assert far, "the hard preset (a room) has marker-coloured things away from the actor"
    # by area: a thing whose colour sits on the edge of two filters flickers between them and is not learned
    learned = sum(b.area * b.static for b in far) / sum(b.area for b in far)
    assert learned > 0.6, [(b.colour, b.area, b.static) for b in far]


@pytest.mark.parametrize("clip", ["jump_garage", "walk_cat"])
def test_corpus_clips_through_webcam_compression(clip):
    """Two short corpus clips (real motion capture, real photos, JPEG like an MJPG webcam): regression guards
    at the accuracy measured when they were added (see the README's corpus table), not the issue's targets."""
    spec = next(s for s in load_corpus() if s.name == clip)
    find, room, solver, acc = make_finder(BODY, TABLE.colours), RoomModel(), SkeletonSolver(BODY), AccuracyTracker(BODY)
    for i, (image, truth) in enumerate(frames_of(spec, BODY)):
        jpeg = cv2.imdecode(cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, spec.quality])[1], cv2.IMREAD_COLOR)
        sol = solver.solve(find(LUT(jpeg), room.update(jpeg)), int(i * 1e9 / 30))
        acc.update(truth.abs_deg, sol.abs_deg, None, sol.conf, truth.visible)
    r = acc.report()
    assert r["frames"] >= 39 and r["coverage"] >= GUARDS[clip][0], r
    assert r["confident_gross_pct"] is not None and r["confident_gross_pct"] <= GUARDS[clip][1], r


# (coverage at least, % of confident answers off by over 45 degrees at most): measured 0.85 / 3.6 % and
# 0.80 / 0.9 %; the mean itself swings by several degrees with one flipped member-frame, so it is not guarded
GUARDS = {"jump_garage": (0.75, 8.0), "walk_cat": (0.7, 4.0)}


# (mean deg at most, % of confident answers off by over 45 degrees at most) on a plain background, so that
# only the solver is judged: measured 9.2 / 1.8, 12.4 / 2.5 and 12.9 / 2.0 when the fabric-end joints, the
# actor's facing and the lean of a small torso blob came in (19-42 deg / 7-12 % before); the kick 16.0 / 4.5
# since a limb folded back along its father costs (FOLD_COST: the corpus and the plain clips better as a whole,
# the kick's forward pass worse)
MOCAP_GUARDS = {"mocap:dance_a": (12.0, 3.0), "mocap:kick": (17.0, 5.0), "mocap:spin@30": (16.0, 3.5)}


@pytest.mark.parametrize("motion", list(MOCAP_GUARDS))
def test_real_motion_capture_turned_bent_and_folded(motion):
    """Real motion capture (a dance that turns its back to the camera, a kick bent double, a spin), seen by
    the fake camera on a plain background: regression guards at the accuracy measured, not the targets."""
    src = SyntheticSource(BODY, motion, 30, 640, 480, PRESETS["plain"], 0)
    find, room, solver, acc = make_finder(BODY, TABLE.colours), RoomModel(), SkeletonSolver(BODY), AccuracyTracker(BODY)
    i = 0
    while (f := src.read()) is not None and i < 150:
        sol = solver.solve(find(LUT(f.image), room.update(f.image)), int(i * 1e9 / 30))
        acc.update(f.truth.abs_deg, sol.abs_deg, None, sol.conf, f.truth.visible)
        i += 1
    r = acc.report()
    assert i >= 45 and r["mean_deg"] is not None and r["mean_deg"] <= MOCAP_GUARDS[motion][0], r
    assert r["confident_gross_pct"] is not None and r["confident_gross_pct"] <= MOCAP_GUARDS[motion][1], r


@pytest.mark.slow
def test_the_hard_preset_as_a_user_runs_it(tmp_path):
    """The fake camera's `hard` preset (a room: photo, marker-coloured things, shop fabrics, light, webcam) the
    way the README says: one frame of the actor standing, calibrate, then the whole graph with those filters.
    Measured: mean 2.9 deg, p95 8.8, no gross errors, coverage 87 % (68.6 deg, 22 % with the built-in filters,
    which the shop shades do not fit)."""
    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=300)

    still = run("nodes.capture", "--preset", "hard", "--motion", "still", "--frames", "1", "--write", str(tmp_path / "cal"))
    assert still.returncode == 0, still.stderr
    cal = run("nodes.segment.calibrate", str(tmp_path / "cal" / "frame_000000.png"), "--out", str(tmp_path / "cal.yaml"))
    assert cal.returncode == 0, cal.stderr
    out = tmp_path / "run"
    r = run("launch", "full_body.yaml", "preset:=hard", f"filters:={tmp_path / 'cal.yaml'}", "frames:=90",
            "render:=false", f"out:={out}", "--quiet")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    acc = json.loads((out / "summary.json").read_text())["accuracy"]
    assert acc["mean_deg"] <= 5.0 and acc["gross_pct"] <= 1.0 and acc["coverage"] >= 0.8, acc


def test_an_offline_clip_solved_both_ways_recovers_what_the_forward_pass_lost():
    """A spin (real motion capture, turned 30 deg) loses members for seconds in the forward pass, a wrong body
    held by the motion so far; solved from the end too, each frame from the pass that fits better around it,
    those frames come right (measured over its 133 frames: forward p95 94.8 deg, confidently gross 1.4 %; both ways
    31.2 deg, 0.35 %)."""
    src = SyntheticSource(BODY, "mocap:spin@30", 30, 640, 480, PRESETS["plain"], 0)
    find, room, solver = make_finder(BODY, TABLE.colours), RoomModel(), SkeletonSolver(BODY)
    frames, truths, forward = [], [], []
    while (f := src.read()) is not None and len(frames) < 150:
        frames.append((find(LUT(f.image), room.update(f.image)), int(len(frames) * 1e9 / 30)))
        forward.append(solver.solve(*frames[-1]))
        truths.append(f.truth)
    reports = {}
    for name, sols in (("forward", forward), ("both", both_ways(frames, forward, solver))):
        acc = AccuracyTracker(BODY)
        for t, s in zip(truths, sols, strict=True):
            acc.update(t.abs_deg, s.abs_deg, None, s.conf, t.visible)
        reports[name] = acc.report()
    fwd, both = reports["forward"], reports["both"]
    assert len(frames) >= 120 and fwd["p95_deg"] > 60, fwd  # the case: the forward pass is lost for a while
    assert both["p95_deg"] < 45 and both["mean_deg"] < 0.8 * fwd["mean_deg"], both
    assert both["confident_gross_pct"] < fwd["confident_gross_pct"] and both["coverage"] >= fwd["coverage"], both


def test_gaps_between_sure_frames_come_closer_to_the_truth_than_the_solvers_guesses():
    """The plain punch (real motion capture) solved both ways: where a member is unsure between two sure frames
    the line between them beats the solver's guesses (measured: 56 visible member-frames filled, guessed 57.6
    deg off on average, filled 26.0; since the body judged afresh either way round, 78 filled, guessed 45.2,
    filled 30.0; since a stub's end is where its fabric ends, the guesses are better: 62 filled, guessed 25.7,
    filled 21.2)."""
    src = SyntheticSource(BODY, "mocap:punch", 30, 640, 480, PRESETS["plain"], 0)
    find, room, solver = make_finder(BODY, TABLE.colours), RoomModel(), SkeletonSolver(BODY)
    frames, truths, forward = [], [], []
    while (f := src.read()) is not None:
        frames.append((find(LUT(f.image), room.update(f.image)), int(len(frames) * 1e9 / 30)))
        forward.append(solver.solve(*frames[-1]))
        truths.append(f.truth)
    merged = merge(forward, backward(frames, SkeletonSolver(BODY)))
    guessed, filled = [], []
    for t, old, new in zip(truths, merged, fill_gaps(merged, [stamp for _, stamp in frames]), strict=True):
        for m, angle in new.abs_deg.items():
            if angle != old.abs_deg.get(m) and t.abs_deg.get(m) is not None and t.visible.get(m, 1.0) >= VISIBLE_SHARE:
                assert new.conf == old.conf
                guessed.append(180.0 if old.abs_deg.get(m) is None else abs(wrap(old.abs_deg[m] - t.abs_deg[m])))
                filled.append(abs(wrap(angle - t.abs_deg[m])))
    assert len(filled) >= 20 and np.mean(filled) < 0.9 * np.mean(guessed), (len(filled), np.mean(guessed), np.mean(filled))
