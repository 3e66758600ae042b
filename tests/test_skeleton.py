"""Skeleton solver on fake-camera clips (cores only, no processes), and the One Euro filter."""

import dataclasses

import pytest

from body.accuracy import AccuracyTracker
from body.gaps import GAP_S
from body.model import MARKER_SPAN, MARKER_WIDTH, load_body, wrap
from messages import MarkerBox
from nodes.capture.sources import SyntheticSource
from nodes.capture.synthetic import PRESETS, Realism
from nodes.components.core import extract_markers
from nodes.components.node import make_finder
from nodes.segment.core import LabelLut, RoomModel, load_table
from nodes.skeleton import bothways
from nodes.skeleton.bothways import APART_CONF, CLEARLY_BETTER, TORSO_AGREE_DEG, fill_gaps, limbs, merge, surer_limbs
from nodes.skeleton.core import BODY_FIT_GOOD, BODY_FIT_POOR, OneEuro, SkeletonSolver, Solution

TABLE = load_table("seed")
LUT = LabelLut(TABLE)


COVERED = 0.97  # share of visible member-frames given an angle with conf >= 0.5 (measured: 1.0 on every clip)


def run_clip(motion, realism, frames=90, body_name="full_body", spare=1, trace=None):
    """The accuracy report of one fake-camera clip; `trace` (a list) gets (truth, solved, occluded) per frame.

    The solver's confidences and the truth's visibility go in: a member solved as nothing, or given with no
    confidence, is uncovered, so an empty solution reads as coverage 0 (no error figures), never as perfect."""
    body = load_body(body_name)
    keep = {c: n + spare for c, n in body.marker_counts().items()}
    src = SyntheticSource(body, motion, 30, 640, 480, realism, 0)
    solver, acc = SkeletonSolver(body), AccuracyTracker(body)
    for i in range(frames):
        f = src.read()
        sol = solver.solve(extract_markers(LUT(f.image), TABLE.colours, keep, 40), int(i * 1e9 / 30))
        acc.update(f.truth.abs_deg, sol.abs_deg, f.truth.occluded, sol.conf, f.truth.visible)
        if trace is not None:
            trace.append((f.truth.abs_deg, sol.abs_deg, f.truth.occluded))
    return acc.report()


@pytest.mark.parametrize("motion", ["wave", "arms_up_down", "jumping_jack", "walk", "cross_arms", "squat", "turn"])
def test_plain_clips_are_accurate(motion):
    r = run_clip(motion, PRESETS["plain"])
    assert r["coverage"] >= COVERED, r
    assert r["mean_deg"] <= 1.0 and r["p95_deg"] <= 3.0, r
    assert r["identity_swaps"] == 0 and r["frames_member_missing"] == 0


@pytest.mark.parametrize("motion", ["arms_up_down", "wave"])
def test_hard_clip_within_targets(motion):
    r = run_clip(motion, PRESETS["studio"], frames=140)  # half of forearm_left hidden in frames 40-48, 130-138
    assert r["coverage"] >= COVERED and r["confident_gross_pct"] == 0.0, r
    assert r["mean_deg"] <= 2.5 and r["p95_deg"] <= 6.0, r
    assert r["identity_swaps"] == 0
    assert r["occluded_max_deg"] is not None and r["occluded_max_deg"] <= 20.0, r


def test_no_limb_is_surer_than_the_body_it_hangs_in():
    """A body fitting badly (a torso taken across, limbs on background blobs) makes every limb of it unsure,
    however well the limb's own blob fits: the same frame's body, its fit made poorer step by step."""
    body = load_body("full_body")
    keep = {c: n + 1 for c, n in body.marker_counts().items()}
    src = SyntheticSource(body, "wave", 30, 640, 480, PRESETS["plain"], 0)
    solver = SkeletonSolver(body)
    for i in range(3):
        boxes = extract_markers(LUT(src.read().image), TABLE.colours, keep, 40)
        sol = solver.solve(boxes, int(i * 1e9 / 30))
    limbs = [n for n in sol.assigned if n != body.root]
    assert len(limbs) == 8 and min(sol.conf[n] for n in limbs) >= 0.9, sol.conf  # a plain frame: all sure
    solver._sides, solver._terms = {}, {}
    h = solver._hypothesis(sol.assigned[body.root], boxes, solver._shortlist(boxes))
    assert h.cost < BODY_FIT_GOOD and set(h.assigned) == set(sol.assigned)
    for cost, most in ((BODY_FIT_GOOD, 1.0), (0.5 * (BODY_FIT_GOOD + BODY_FIT_POOR), 0.65), (BODY_FIT_POOR + 1, 0.3)):
        sure = solver._sureness(dataclasses.replace(h, cost=cost), boxes)
        assert max(sure[n] for n in limbs) <= most + 1e-9 and sure[body.root] == pytest.approx(most), (cost, sure)
    assert min(solver._sureness(h, boxes)[n] for n in limbs) >= 0.9
    # a torso mostly hidden, its angle only the lean of a small blob of it, is no surer than the body either
    # (it read as sure, 1.0, whatever the fit: on the corpus a third of the confidently wrong torsos)
    leaning = dataclasses.replace(h, torso=None, partial=True, cost=BODY_FIT_POOR + 1)
    assert solver._sureness(leaning, boxes)[body.root] == pytest.approx(0.3)
    # a body fitting nearly as well that turns the torso (a square torso blob read along its other side)
    # leaves the torso, and each limb it also puts elsewhere, unsure; the limbs it leaves where they are stay
    # sure (on the corpus, a getting-up actor's torso 90 deg off at conf 1.0 for 50 frames, its rival 0.8 dearer)
    turned = {**h.abs_now, body.root: wrap(h.abs_now[body.root] + 90), "thigh_left": wrap(h.abs_now["thigh_left"] + 180)}
    solver._bodies.append(dataclasses.replace(h, cost=h.cost + 0.1, abs_now=turned))
    sure = solver._sureness(h, boxes)
    assert sure[body.root] < 0.5 and sure["thigh_left"] < 0.5, sure
    assert min(sure[n] for n in limbs if n != "thigh_left") >= 0.9, sure
    solver._bodies[-1] = dataclasses.replace(h, cost=h.cost + 2.0, abs_now=turned)  # far dearer: no doubt
    assert min(solver._sureness(h, boxes)[n] for n in limbs) >= 0.9


def test_a_limb_its_father_may_end_short_of_is_not_sure_of_its_way():
    """Real motion capture (a punch): the right upper arm points at the camera, so its fabric is a short
    square and the model's length puts the elbow beyond it; hung there, the forearm folded below it reads
    the wrong way round. Where the elbow could be at the fabric's own end instead, and the forearm would turn
    round hung there, it must not read as sure (it was, conf 1.0, 180 deg off for the first 19 frames)."""
    r = run_clip("mocap:punch", PRESETS["plain"], frames=20)
    forearm = r["members"]["forearm_right"]
    assert forearm["confident_gross_pct"] == 0.0, forearm
    assert r["confident_gross_pct"] == 0.0 and r["coverage"] >= 0.8, r


def test_a_forearm_hanging_on_is_not_read_folded_back_along_its_upper_arm():
    """Real motion capture (the punch's end): the left upper arm points down and at the camera, its fabric a
    stub 0.36-0.42 of its length, so the elbow hangs a model's length below it, past the forearm's fabric;
    read from there the forearm points back up along the upper arm (a fold of 170 deg and more, which motion
    capture shows in 0.5 % of forearm frames). The fold's cost (`_fold_weight`) reads it hanging on down in
    the three frames it first shows in (it was 180 deg off at conf 1.0; from the fourth, the stub longer,
    it folds again: still weak)."""
    body = load_body("full_body")
    src, find, room = SyntheticSource(body, "mocap:punch", 30, 640, 480, PRESETS["plain"], 0), make_finder(
        body, TABLE.colours), RoomModel()
    solver, errors = SkeletonSolver(body), []
    for i in range(61):
        f = src.read()
        sol = solver.solve(find(LUT(f.image), room.update(f.image)), int(i * 1e9 / 30))  # the components node's
        if i >= 58:
            errors.append(abs(wrap(sol.abs_deg["forearm_left"] - f.truth.abs_deg["forearm_left"])))
    assert max(errors) < 10, [round(e) for e in errors]


def test_spurious_blobs_of_marker_colours_are_rejected():
    r = run_clip("wave", Realism(spurious=4), spare=2)
    assert r["coverage"] >= COVERED and r["frames_member_missing"] == 0, r
    assert r["max_deg"] <= 5.0 and r["identity_swaps"] == 0, r


def test_crossing_arms_keep_their_identities():
    r = run_clip("cross_arms", PRESETS["mild"], frames=150)
    assert r["coverage"] >= COVERED and r["frames_member_missing"] == 0, r
    assert r["identity_swaps"] == 0 and r["max_deg"] < 10, r


@pytest.mark.parametrize("motion", ["wave", "arms_up_down", "jumping_jack", "walk", "cross_arms", "squat", "turn"])
def test_fully_occluded_member_stays_within_20_degrees(motion):
    trace = []
    r = run_clip(motion, Realism(occlusion=1.0), frames=140, trace=trace)  # forearm_left hidden: 40-48, 130-138
    assert r["occluded_max_deg"] is not None and r["occluded_max_deg"] <= 20.0, r
    assert r["members"]["forearm_left"]["max"] <= 20.0
    # an angle every frame; the hidden forearm's confidence decays (measured: 0.89 for it, 0.97-0.99 overall)
    assert r["frames_member_missing"] == 0 and r["coverage"] >= 0.9, r
    for first, back in ((40, 49), (130, 139)):  # on reappearance, no jump larger than the true motion:
        assert all("forearm_left" in trace[i][2] for i in range(first, back))  # how far the hidden limb
        assert "forearm_left" not in trace[back][2]  # really got from where it was last seen
        seen_last = trace[first - 1][0]["forearm_left"]
        true_motion = max(abs(wrap(trace[i][0]["forearm_left"] - seen_last)) for i in range(first, back + 1))
        jump = abs(wrap(trace[back][1]["forearm_left"] - trace[back - 1][1]["forearm_left"]))
        assert jump <= true_motion + 3.0, (first, jump, true_motion)


def test_upper_body_model():
    r = run_clip("wave", PRESETS["plain"], body_name="upper_body")
    assert set(r["members"]) == {"torso", "upper_arm_left", "forearm_left", "upper_arm_right", "forearm_right"}
    assert r["coverage"] >= COVERED, r
    assert r["mean_deg"] <= 1.0 and r["identity_swaps"] == 0


def test_one_euro_adds_less_than_a_frame_of_lag():
    f = OneEuro(min_cutoff=1.5, beta=0.5, d_cutoff=2.0)
    dt, speed = 1 / 30, 120.0  # a limb sweeping at 120 deg/s
    out = [f(wrap(-90 + speed * i * dt), dt) for i in range(60)]
    lag_frames = wrap((-90 + speed * 59 * dt) - out[-1]) / (speed * dt)
    assert 0 <= lag_frames <= 1.0


def test_one_euro_smooths_jitter_at_rest_and_unwraps():
    f = OneEuro(1.5, 0.5, 2.0)
    noisy = [179.0 + (2 if i % 2 else -2) for i in range(60)]  # jitter across the +-180 wrap
    out = [f(wrap(v), 1 / 30) for v in noisy]
    assert all(abs(wrap(o - 179.0)) < 1.5 for o in out[20:])


def test_chains_group_members_that_share_colours():
    chains = SkeletonSolver(load_body("full_body")).chains
    as_sets = sorted(sorted(c) for c in chains)
    assert ["forearm_left", "forearm_right", "upper_arm_left", "upper_arm_right"] in as_sets
    assert ["shin_left", "shin_right", "thigh_left", "thigh_right"] in as_sets


def _solution(angle: float, cost: float, conf: float = 1.0) -> Solution:
    return Solution({"torso": 0.0, "forearm_left": angle}, {"torso": 1.0, "forearm_left": conf}, {}, (0.0, 0.0), {},
                    cost)


def test_both_ways_takes_each_frame_from_the_pass_that_fits_better_around_it():
    """The forward pass lost for frames 10-19 (a body costing 5, the forearm at 170 deg), the backward pass
    right there (cost 1, at 10 deg); elsewhere the forward pass fits better. Each frame is taken by the mean
    cost over WINDOW frames either side, so one frame's odd cost does not switch it."""
    forward = [_solution(170.0 if 10 <= i < 20 else 0.0, 5.0 if 10 <= i < 20 else 0.5) for i in range(30)]
    backward = [_solution(10.0 if 10 <= i < 20 else 0.0, 1.0) for i in range(30)]
    forward[25] = _solution(0.0, 3.0)  # one odd frame inside a stretch the forward pass fits better
    merged = merge(forward, backward)
    angles = [s.abs_deg["forearm_left"] for s in merged]
    assert angles[12:18] == [10.0] * 6 and angles[:5] == [0.0] * 5 and merged[25].cost == 3.0
    assert [s.cost for s in merged[:5]] == [0.5] * 5 and all(s.cost == 1.0 for s in merged[12:18])
    with pytest.raises(ValueError, match="same clip"):
        merge(forward, backward[:-1])


def test_both_ways_leaves_a_member_the_passes_disagree_on_unsure_unless_one_fits_clearly_better():
    close = merge([_solution(170.0, 1.0)] * 3, [_solution(10.0, 1.2)] * 3)  # 160 deg apart, fitting alike
    clear = merge([_solution(170.0, 0.5)] * 3, [_solution(10.0, 0.5 + CLEARLY_BETTER)] * 3)
    agree = merge([_solution(20.0, 1.0)] * 3, [_solution(10.0, 1.2)] * 3)  # 10 deg apart: no rival
    assert close[1].abs_deg["forearm_left"] == 170.0 and close[1].conf["forearm_left"] < 0.5
    assert close[1].conf["torso"] == 1.0  # where they agree, the pass's own confidence
    assert clear[1].conf["forearm_left"] == 1.0 and agree[1].conf["forearm_left"] == 1.0


def _body_solution(torso: float, arm: tuple[float, float], arm_conf: float, box: int) -> Solution:
    """Every member at 0 deg and sure, but the torso at `torso` and the left arm (upper arm, forearm) at `arm`,
    `arm_conf` sure, on blobs `box` and `box + 1`."""
    body = load_body("full_body")
    deg = {n: 0.0 for n in body.members} | {"torso": torso, "upper_arm_left": arm[0], "forearm_left": arm[1]}
    conf = {n: 1.0 for n in body.members} | {"upper_arm_left": arm_conf, "forearm_left": arm_conf}
    joints = {n: ((float(box), 0.0), (0.0, 0.0)) for n in deg}
    return Solution(deg, conf, joints, (0.0, 0.0), {"upper_arm_left": box, "forearm_left": box + 1}, 1.0)


def test_a_limb_comes_from_the_pass_surer_of_it_where_both_passes_hold_the_same_torso():
    """The frame's pass (forward) lost the left arm (unsure); the backward pass, on the same torso, is sure of it:
    the arm, its joints and blobs come from the backward pass. Where the backward pass puts it far from the
    forward's guess, it comes no surer than APART_CONF; on another torso, nothing is taken."""
    body = load_body("full_body")
    assert ["upper_arm_left", "forearm_left"] in limbs(body) and len(limbs(body)) == len(body.children(body.root))
    lost = _body_solution(0.0, (90.0, 100.0), 0.2, 0)
    near = surer_limbs([lost], [lost], [_body_solution(5.0, (95.0, 110.0), 1.0, 7)], body)[0]
    assert [near.abs_deg[n] for n in ("upper_arm_left", "forearm_left", "torso")] == [95.0, 110.0, 0.0]
    assert near.conf["forearm_left"] == 1.0 and near.assigned["forearm_left"] == 8
    assert near.joints["forearm_left"][0] == (7.0, 0.0) and near.joints["torso"][0] == (0.0, 0.0)
    far = surer_limbs([lost], [lost], [_body_solution(5.0, (-90.0, -80.0), 1.0, 7)], body)[0]
    assert far.abs_deg["upper_arm_left"] == -90.0 and far.conf["upper_arm_left"] == APART_CONF
    turned = _body_solution(TORSO_AGREE_DEG + 1.0, (95.0, 110.0), 1.0, 7)
    assert surer_limbs([lost], [lost], [turned], body)[0] == lost


def test_a_member_unsure_between_two_sure_frames_is_drawn_between_them_the_shorter_way_round():
    """Sure at 170 deg in frame 0 and at -170 in frame 4, lost (a guess at 20, then nothing) in between: the
    gap is drawn across 180, not back through 0; its conf stays unsure. A gap longer than GAP_S, and the
    frames before the first sure one, keep what the solver said."""
    angles = [170.0, 20.0, None, 20.0, -170.0]
    sols = [_solution(a, 1.0, 1.0 if i in (0, 4) else 0.1) for i, a in enumerate(angles)]
    filled = fill_gaps(sols, [int(i * 1e9 / 30) for i in range(5)])
    got = [s.abs_deg["forearm_left"] for s in filled]
    assert got[0] == 170.0 and got[4] == -170.0 and [round(abs(a), 4) for a in got[1:4]] == [175.0, 180.0, 175.0]
    assert [s.conf["forearm_left"] for s in filled] == [1.0, 0.1, 0.1, 0.1, 1.0]
    assert [s.abs_deg["torso"] for s in filled] == [0.0] * 5
    slow = fill_gaps(sols, [int(i * GAP_S * 1e9 / 3.9) for i in range(5)])  # frames 0 and 4 over GAP_S apart
    assert [s.abs_deg["forearm_left"] for s in slow] == angles
    late = fill_gaps(sols[1:], [int(i * 1e9 / 30) for i in range(4)])  # no sure frame before the guesses
    assert [s.abs_deg["forearm_left"] for s in late] == angles[1:]


def test_the_backward_pass_reports_progress_and_stops_when_asked(monkeypatch):
    """A long clip's backward pass says how far it is, and a run asked to stop gives up on it (the node then
    keeps the forward pass's files, whole)."""
    monkeypatch.setattr(bothways, "PROGRESS_EVERY", 2)
    frames = [([], int(i * 1e9 / 30)) for i in range(7)]
    calls: list[int] = []
    assert bothways.backward(frames, SkeletonSolver(load_body("full_body")), lambda d: calls.append(d) or d < 4) is None
    assert calls == [2, 4]
    done = bothways.backward(frames, SkeletonSolver(load_body("full_body")), lambda d: calls.append(d) or True)
    assert done is not None and len(done) == 7 and calls[2:] == [2, 4, 6]


def _torso_box(length: float, width: float, axis: tuple[float, float]) -> MarkerBox:
    return MarkerBox(colour="green", rank=0, area=int(length * width), centroid=(320.0, 240.0), center=(320.0, 240.0),
                     size=(width, length), angle_deg=0.0, axis=axis, length=length, width=width)


def test_a_torso_leaning_towards_the_camera_is_scaled_by_its_width_not_its_short_length():
    """Upright, a torso blob's scale is its length's. Leaning towards the camera (at scale 2, a quarter of its
    length on screen, as wide as ever), the scale its width gives, where the torso's direction is known; not
    known, its length's. Turned sideways (narrow), its length's."""
    solver = SkeletonSolver(load_body("full_body"))
    torso = solver.body.members["torso"]
    span, wide = (MARKER_SPAN[1] - MARKER_SPAN[0]) * torso.length, MARKER_WIDTH * torso.width
    assert solver._torso_scale(_torso_box(span, wide, (0.0, -1.0)), 0.0) == pytest.approx(1.0)
    leaning = _torso_box(2 * wide, 0.5 * span, (1.0, 0.0))  # the principal axis across the torso
    assert solver._torso_scale(leaning, 0.0) == pytest.approx(2.0)
    assert solver._torso_scale(leaning, None) == pytest.approx(2 * wide / span)
    assert solver._torso_scale(_torso_box(span, 0.4 * wide, (0.0, -1.0)), 0.0) == pytest.approx(1.0)
