"""3-D motion from two cameras: pairing by source time, member directions triangulated on the fake rig against
its 3-D truth, the whole rig through launch/two_cameras.yaml, and bad inputs (one line, exit 2)."""

from __future__ import annotations

import csv
import json
import re

import cv2
import numpy as np
import pytest

from bench.pose3d import film, solve_take
from body.accuracy import angle_deg
from body.bvh import read_bvh
from body.gaps import GAP3D_S, fill_directions, filled_directions
from body.model import MARKER_SPAN, load_body
from body.rig import Attachments, Rig, Take3d
from cameras import save_cameras
from cameras.fake import make_rig
from graph.join import StampJoin
from messages import BodyPose, BodyPose3d, Header, MarkerBox, MemberPose, MemberPose3d
from nodes.capture.sources import SyntheticSource
from nodes.capture.synthetic import PRESETS
from nodes.pose3d.core import ALONE_FRAMES, PLACINGS, Pose3dSolver
from nodes.pose3d.identify import (
    STRETCH_COST,
    VISIBLE_PX,
    Blobs,
    Layout,
    _lookouts,
    _missed,
    _Options,
    _options,
    _prior,
    _views,
    unit,
    view_blobs,
)
from nodes.pose3d.node import Pose3dNode, pose3d_message
from tests.conftest import launch

BODY = load_body("full_body")
RIG = make_rig(2)
MS = 1_000_000


# -- pairing --------------------------------------------------------------------------------------------------
def test_pairs_by_source_time_counting_unpaired_and_late():
    join: StampJoin[str] = StampJoin(["cam0", "cam1"], tolerance_ns=round(0.5e9 / 30))
    sets = []
    # cam1 runs 7 ms behind and drops its frame 3; cam0 drops frame 5
    for i in range(7):
        if i != 5:
            sets += join.push("cam0", i * 33 * MS, f"a{i}")
        if i != 3:
            sets += join.push("cam1", i * 33 * MS + 7 * MS, f"b{i}")
    assert sets == [[f"a{i}", f"b{i}"] for i in (0, 1, 2, 4, 6)]  # never a frame with another moment's
    assert join.stats.unpaired == {"cam0": 1, "cam1": 1}  # a3 and b5: their partner never came
    assert join.stats.spread_ms(50) == pytest.approx(7.0)
    assert join.push("cam0", 2 * 33 * MS, "late") == [] and join.stats.late["cam0"] == 1  # its moment is gone
    assert join.push("cam1", 7 * 33 * MS + 7 * MS, "b7") == []
    assert join.push("cam0", 7 * 33 * MS, "a7") == [["a7", "b7"]]
    join.push("cam0", 8 * 33 * MS, "a8")
    join.end("cam1")  # cam1 stops: what cam0 holds can never be paired
    assert join.stats.unpaired["cam0"] == 2 and not join.queues["cam0"]
    assert join.stats.sets == 6


def test_a_camera_that_stops_leaves_bounded_queues():
    join: StampJoin[int] = StampJoin(["cam0", "cam1"], tolerance_ns=16 * MS, max_wait=10)
    for i in range(100):
        join.push("cam0", i * 33 * MS, i)
    assert len(join.queues["cam0"]) == 10 and join.stats.unpaired["cam0"] == 90 and join.stats.sets == 0


# -- triangulation against the fake rig's truth ----------------------------------------------------------------
def _exact_poses(world: dict, hide: dict[int, set[str]] | None = None) -> list[BodyPose]:
    """Each camera's 2-D pose as a perfect 2-D chain would give it: every fabric exactly where the camera sees it."""
    poses = []
    for v, cam in enumerate(RIG):
        members = []
        for name in BODY.members:
            j, e = (np.asarray(p) for p in world[name])
            a, b = cam.project(j + MARKER_SPAN[0] * (e - j)), cam.project(j + MARKER_SPAN[1] * (e - j))
            shown = BODY.members[name].colour and name not in (hide or {}).get(v, set())
            members.append(MemberPose(name=name, abs_deg=0.0, rel_deg=0.0, conf=1.0,
                                      fabric=(tuple(a), tuple(b)) if shown else None))
        poses.append(BodyPose(header=Header(seq=0, stamp_ns=0), root=(0.0, 0.0), members=members))
    return poses


def _truth(world: dict) -> dict[str, np.ndarray]:
    return {m: np.subtract(e, j) / np.linalg.norm(np.subtract(e, j)) for m, (j, e) in world.items()}


def _clip_world(motion: str, frames: int) -> list[dict]:
    src = SyntheticSource(BODY, motion, 30.0, 640, 480, PRESETS["plain"], 0, view=RIG[0])
    return [src.read().world for _ in range(frames)]


def test_member_directions_from_exact_sightings_match_the_truth():
    solver = Pose3dSolver(BODY, RIG, learn_frames=10)
    errors, lengths = [], []
    for world in _clip_world("mocap:punch", 40):
        sol = solver.solve(_exact_poses(world))
        truth = _truth(world)
        errors += [angle_deg(sol.direction[m], truth[m]) for m in BODY.members if BODY.members[m].colour]
        assert all(sol.conf[m] >= 0.5 and sol.views[m] == 2 for m in BODY.members if BODY.members[m].colour)
    # (the worst: a forearm punching along the cameras' epipolar plane, where both views' planes are one and its
    # joint's line and the forecast carry it)
    assert np.mean(errors) < 0.3 and np.max(errors) < 4.0
    true_len = np.linalg.norm(np.subtract(*world["thigh_left"][::-1]))
    lengths = solver.lengths["thigh_left"]
    assert abs(lengths - true_len) < 0.02  # the actor's own bone, learned (the body model's is 0.36 m)
    hips = sol.root
    assert np.linalg.norm(hips - np.asarray(world["torso"][0])) < 0.03


def _resized(world: dict, scale: dict[str, float]) -> dict:
    """The same motion by an actor of other proportions: each member `scale` times as long, hung where its father
    (scaled) carries it."""
    out: dict = {}
    for name in BODY.order:
        j, e = (np.asarray(p, float) for p in world[name])
        father = BODY.members[name].father
        if father:
            fj = np.asarray(world[father][0], float)
            j = np.asarray(out[father][0]) + scale[father] * (j - fj)
        out[name] = (tuple(j), tuple(j + scale[name] * (e - np.asarray(world[name][0], float))))
    return out


def _rig_lengths(rig: Rig) -> dict[str, float]:
    """Each member's bone in a `members` rig: to the joint of the child hung at its end, else its End Site."""
    pos, ends = rig.rest_positions()
    out = {}
    for name, i in rig.carrier.items():
        tips = [c for c in BODY.children(name) if BODY.members[c].fixation >= BODY.members[name].length - 1e-9]
        out[name] = float(np.linalg.norm((pos[rig.carrier[tips[0]]] if tips else ends[i]) - pos[i]))
    return out


@pytest.mark.parametrize("size", [{"arms": 1.15, "legs": 0.88, "torso": 1.06}, {"arms": 0.85, "legs": 0.9, "torso": 0.9}])
def test_an_actor_of_another_size_gets_its_own_bones_in_the_rig(size):
    """A fake actor of other proportions: the learned lengths, and the offsets of the rig motion.bvh is written
    with, are its own within 3 % (the body model's at 1.75 m are up to 20 % off)."""
    scale = {m: size["arms"] if "arm" in m else size["legs"] if ("thigh" in m or "shin" in m) else size["torso"]
             for m in BODY.members}
    solver = Pose3dSolver(BODY, RIG, learn_frames=15)
    for world in _clip_world("mocap:punch", 40):
        world = _resized(world, scale)
        solver.solve(_exact_poses(world))
    assert solver.learned
    truth = {m: float(np.linalg.norm(np.subtract(*world[m][::-1]))) for m in BODY.members if BODY.members[m].colour}
    model = Rig.build(BODY, "members", 1.75)
    rig = model.with_lengths(solver.lengths)
    got, before = _rig_lengths(rig), _rig_lengths(model)
    for m, true in truth.items():
        assert abs(solver.lengths[m] / true - 1) < 0.03, (m, solver.lengths[m], true)
        assert abs(got[m] / true - 1) < 0.03, (m, got[m], true, before[m])
    assert max(abs(before[m] / t - 1) for m, t in truth.items()) > 0.1  # the model's bones would not do
    # every bone keeps its rest direction (an offset only stretched along its father's bone: the shoulders' and
    # hips' widths stay), the soles stay on the floor
    for a, b in zip(model.joints, rig.joints, strict=True):
        if a.parent >= 0:
            r = model.rest_dir[model.owner(a.parent)]
            assert np.allclose(a.offset - np.dot(a.offset, r) * r, b.offset - np.dot(b.offset, r) * r, atol=1e-12)
    pos, ends = rig.rest_positions()
    assert abs(np.nanmin(np.concatenate([pos, ends])[:, 1]) + rig.hip_height) < 1e-9
    # the shoulders and hips where the actor's are: learned from the solved joints in the torso's frame
    attach = Attachments(model, frames=15)
    take = Take3d(model)
    for world in _clip_world("mocap:punch", 20):
        world = _resized(world, scale)
        sol = solver.solve(_exact_poses(world))
        msg = pose3d_message(_exact_poses(world)[0], sol, {})
        directions = {m.name: m.direction for m in msg.members}
        joints = {m.name: m.joint for m in msg.members}
        take.rig = model.with_lengths(solver.lengths, attach.offsets())
        _, w = take.frame(msg.root, directions, joints)
        attach.update(w["torso"], joints, {m.name: m.conf for m in msg.members})
    assert attach.learned
    actor = model.with_lengths(solver.lengths, attach.offsets())
    pos, _ = actor.rest_positions()
    hips = pos[actor.carrier["torso"]]
    for a, b in (("upper_arm_left", "upper_arm_right"), ("thigh_left", "thigh_right")):
        width = np.linalg.norm(pos[actor.carrier[a]] - pos[actor.carrier[b]])
        true = np.linalg.norm(np.subtract(world[a][0], world[b][0]))
        assert abs(width / true - 1) < 0.05, (a, width, true)
    shoulder = np.mean([pos[actor.carrier[n]] for n in ("upper_arm_left", "upper_arm_right")], axis=0) - hips
    true = np.linalg.norm(np.mean([world[n][0] for n in ("upper_arm_left", "upper_arm_right")], axis=0)
                          - np.asarray(world["torso"][0]))
    assert abs(np.linalg.norm(shoulder) / true - 1) < 0.05


def test_a_member_pointing_at_a_camera_and_one_hidden_in_a_view_are_carried():
    worlds = _clip_world("mocap:dance_a", 12)
    solver = Pose3dSolver(BODY, RIG)
    for world in worlds[:10]:
        solver.solve(_exact_poses(world))
    world = {k: (tuple(v[0]), tuple(v[1])) for k, v in worlds[10].items()}
    # the right forearm turned to point straight at camera 0: a blob there, a full fabric in camera 1
    j = np.asarray(world["forearm_right"][0])
    at_lens = (RIG[0].centre - j) / np.linalg.norm(RIG[0].centre - j)
    length = np.linalg.norm(np.subtract(*world["forearm_right"][::-1]))
    world["forearm_right"] = (tuple(j), tuple(j + length * at_lens))
    sol = solver.solve(_exact_poses(world, hide={1: {"upper_arm_left"}}))
    truth = _truth(world)
    # (it turned there within one frame: the forecast, still elsewhere, pulls a little)
    assert angle_deg(sol.direction["forearm_right"], at_lens) < 5.0 and sol.conf["forearm_right"] >= 0.5
    # hidden in camera 1: one view and its shoulder's place on the torso carry it, and it says so (sure, less so
    # than what two views see)
    assert angle_deg(sol.direction["upper_arm_left"], truth["upper_arm_left"]) < 8.0
    assert sol.views["upper_arm_left"] == 1 and 0.5 <= sol.conf["upper_arm_left"] < sol.conf["upper_arm_right"]
    once = sol.conf["upper_arm_left"]
    sol = solver.solve(_exact_poses(world, hide={0: {"upper_arm_left"}, 1: {"upper_arm_left"}}))
    assert sol.direction["upper_arm_left"] is not None and sol.conf["upper_arm_left"] <= 0.5 * once  # seen nowhere


def test_a_thigh_no_view_sees_runs_from_the_hip_to_the_knee_its_shin_puts():
    """Hidden in both views for 20 frame sets of a spin, its shin seen by both: the thigh is said from its hip to
    the knee the shin's fabric puts (the old core said its forecast, held in the world: 9 to 37 deg off), and
    still honestly unsure (no view sees it)."""
    solver = Pose3dSolver(BODY, RIG)
    for k, world in enumerate(_clip_world("mocap:spin", 31)):
        hide = {"thigh_left"} if k >= 10 else set()
        sol = solver.solve(_exact_poses(world, hide={0: hide, 1: hide}))
        if k >= 10:
            assert sol.views["thigh_left"] == 0 and sol.conf["thigh_left"] < 0.5
            assert angle_deg(sol.direction["thigh_left"], _truth(world)["thigh_left"]) < 5.0, k


def test_a_shin_both_views_see_stays_seen_while_its_thigh_is_hidden_for_long():
    """Its thigh hidden in both views for 50 frame sets of a spin: the shin, seen by both, hangs in the search
    from the hip (`identify._joints`: its father lost), not from the end of the thigh's forecast, held in the
    world while the body turned: the old core dropped the shin after 24 frame sets and 37 in said it 158-171 deg
    off (its thigh 86-140). It stays seen, and the thigh runs to the knee it puts."""
    solver = Pose3dSolver(BODY, RIG)
    for k, world in enumerate(_clip_world("mocap:spin", 60)):
        hide = {"thigh_left"} if k >= 10 else set()
        sol = solver.solve(_exact_poses(world, hide={0: hide, 1: hide}))
        truth = _truth(world)
        if k >= 10:
            assert sol.views["shin_left"] == 2 and angle_deg(sol.direction["shin_left"], truth["shin_left"]) < 5.0, k
            assert angle_deg(sol.direction["thigh_left"], truth["thigh_left"]) < 25.0, k


def test_views_that_disagree_are_not_confident():
    world = _clip_world("mocap:walk", 1)[0]
    poses = _exact_poses(world)
    # camera 1's chain took the left thigh's yellow blob for the right shin's and kept the shin's for the thigh
    # ... and moved its left upper arm's fabric to where nothing is
    m1 = {m.name: m for m in poses[1].members}
    m1["upper_arm_left"].fabric = tuple((x + 60.0, y - 40.0) for x, y in m1["upper_arm_left"].fabric)
    sol = Pose3dSolver(BODY, RIG).solve(poses)
    assert sol.conf["upper_arm_left"] < 0.5
    assert sol.conf["torso"] >= 0.5 and sol.conf["thigh_left"] >= 0.5


def _boxes(pose: BodyPose, clutter: tuple[tuple[str, tuple[float, float]], ...] = ()) -> list[MarkerBox]:
    """The components' boxes a view's exact fabrics make (each 8 px wide), and scraps of colour elsewhere."""
    def box(colour: str, a: np.ndarray, b: np.ndarray, rank: int) -> MarkerBox:
        d = b - a
        length = max(float(np.linalg.norm(d)), 1.0)
        return MarkerBox(colour=colour, rank=rank, area=int(8 * length), centroid=tuple((a + b) / 2),
                         center=tuple((a + b) / 2), size=(length, 8.0), angle_deg=float(np.degrees(np.arctan2(d[1], d[0]))),
                         axis=tuple(d / length), length=length, width=8.0)
    out = [box(BODY.members[m.name].colour or "", *np.asarray(m.fabric), 0) for m in pose.members if m.fabric]
    half = np.array([6.0, 0.0])
    return out + [box(c, np.asarray(at) - half, np.asarray(at) + half, 2) for c, at in clutter]


def _misread(poses: list[BodyPose]) -> None:
    """Camera 1's 2-D chain, sure of itself, swapped the two red fabrics (the left upper arm's and the right
    forearm's), read the left thigh's box along its short side, gave the right upper arm a blue scrap and lost
    the right shin."""
    m1 = {m.name: m for m in poses[1].members}
    m1["upper_arm_left"].fabric, m1["forearm_right"].fabric = m1["forearm_right"].fabric, m1["upper_arm_left"].fabric
    (ax, ay), (bx, by) = m1["thigh_left"].fabric
    cx, cy, hx, hy = (ax + bx) / 2, (ay + by) / 2, (bx - ax) / 2, (by - ay) / 2
    m1["thigh_left"].fabric = ((cx + hy, cy - hx), (cx - hy, cy + hx))
    m1["upper_arm_right"].fabric = ((594.0, 60.0), (606.0, 60.0))
    m1["shin_right"].fabric = None
    for m in m1.values():
        m.conf = 1.0


def test_blobs_are_told_apart_by_both_views_not_by_one_views_chain():
    """What camera 1's chain got wrong (`_misread`) the two views' geometry puts right: each blob taken for the
    member whose chain and views it fits, every member within a few degrees and sure. (The core that trusted
    each view's identification, re-pairing only twins across views, had the left thigh 90 deg off, the right
    upper arm and shin from one view.)"""
    worlds = _clip_world("mocap:walk", 8)
    solver = Pose3dSolver(BODY, RIG)
    for world in worlds[:7]:
        poses = _exact_poses(world)
        solver.solve(poses, [_boxes(p) for p in poses])
    poses = _exact_poses(worlds[7])
    boxes = [_boxes(p, (("blue", (600.0, 60.0)),)) for p in poses]
    _misread(poses)
    sol = solver.solve(poses, boxes)
    truth = _truth(worlds[7])
    for m in truth:
        if BODY.members[m].colour:
            assert angle_deg(sol.direction[m], truth[m]) < 3.0 and sol.views[m] == 2 and sol.conf[m] >= 0.5, m


def test_the_fake_rig_through_each_cameras_2d_chain():
    """Rendered frames, segment -> components -> skeleton per view, then 3-D from each view's pose and boxes (a
    jump and a kick, 30 frames each): no member is given confidently with a gross error, no identity swaps,
    and the kick's members within a few degrees, nearly all of them sure. Measured (2026-12-16): jump 5.9 deg
    mean, coverage 80 %; kick 4.3 deg, p95 24, coverage 99.6 %. The 3-D core before its identification of
    the blobs (each view's 2-D chain's own, re-paired across views): jump 7.8 deg, 55 %; kick 10.6 deg, p95
    88, 74 %."""
    for motion, mean, p95, coverage in (("mocap:jump", 7.0, 35.0, 0.75), ("mocap:kick", 6.0, 30.0, 0.95)):
        take = film(BODY, RIG, motion, "plain", frames=30)
        r = solve_take(BODY, RIG, take)[0].report()
        assert r["frames"] == 30 and r["identity_swaps"] == 0 and r["confident_gross_pct"] == 0.0, (motion, r)
        assert r["mean_deg"] < mean and r["p95_deg"] < p95 and r["coverage"] >= coverage, (motion, r)


# -- offline gap filling (body/gaps.py) ---------------------------------------------------------------
def _arc(deg: float) -> list[float]:
    return [float(np.cos(np.radians(deg))), float(np.sin(np.radians(deg))), 0.0]


def test_an_unsure_gap_between_sure_frame_sets_is_drawn_along_the_great_circle():
    """Member 0: sure at frame sets 0 and 4 (90 deg apart), a guess between (one of them none at all): the guesses
    become the slerp by time; its sure ends, its conf, and member 1 (never sure twice) as they were."""
    d = np.array([[_arc(0), _arc(0)], [[0, 0, -1], _arc(10)], [[np.nan] * 3, _arc(20)], [[0, 0, 1], _arc(30)],
                  [_arc(90), _arc(40)]])
    conf = np.array([[0.9, 0.2], [0.3, 0.2], [0.0, 0.2], [0.45, 0.9], [0.8, 0.2]])
    before = conf.copy()
    filled = fill_directions(d, conf, np.arange(5) / 30)
    for k in range(5):
        assert filled[k, 0] == pytest.approx(_arc(22.5 * k), abs=1e-6), k
    assert np.array_equal(filled[:, 1], d[:, 1]) and np.array_equal(conf, before)


def test_a_gap_longer_than_gap_s_and_the_frame_sets_outside_the_sure_ones_are_left_alone():
    d = np.array([[[0, 0, 1]], [_arc(0)], [[0, 0, -1]], [_arc(90)], [[0, 1.0, 0]]])
    conf = np.array([[0.2], [0.9], [0.3], [0.9], [0.2]])  # before the first sure one, a gap, after the last
    long = fill_directions(d, conf, np.arange(5) * 0.51 * GAP3D_S)  # sets 1 and 3: over GAP3D_S apart
    assert np.array_equal(long, d)
    short = fill_directions(d, conf, np.arange(5) / 30)
    assert short[2, 0] == pytest.approx(_arc(45), abs=1e-6)
    assert np.array_equal(short[[0, 1, 3, 4]], d[[0, 1, 3, 4]])
    opposite = d.copy()
    opposite[3, 0] = [-1.0, 0, 0]  # no shorter way round
    assert np.array_equal(fill_directions(opposite, conf, np.arange(5) / 30), opposite)


def test_a_member_without_a_marker_follows_its_fathers_filled_direction():
    def pose(k: int, torso: list[float], conf: float) -> BodyPose3d:
        return BodyPose3d(header=Header(seq=k, stamp_ns=round(k * 1e9 / 30)), root=None, members=[
            MemberPose3d(name=n, direction=tuple(torso) if n in ("torso", "head") else None,
                         conf=conf if n == "torso" else 0.5 * conf) for n in BODY.order])

    filled = filled_directions(BODY, [pose(0, _arc(90), 0.9), pose(1, [0, 0, 1.0], 0.2), pose(2, _arc(0), 0.9)])
    assert filled[1]["torso"] == pytest.approx(_arc(45)) and filled[1]["head"] == filled[1]["torso"]
    assert filled[0]["head"] == pytest.approx(_arc(90)) and filled[1]["forearm_left"] is None


class _Fed:
    """A pose3d node (cameras' poses only) fed exact sightings of a clip, forearm_right hidden from both views
    in `gap` frame sets: unsure there (its forecast)."""

    def __init__(self, out, gap: range, frames: int = 20) -> None:
        self.node = Pose3dNode({"name": "pose3d", "params": {"out": str(out), "learn_frames": 5, "fill_gaps": True},
                                "inputs": {"cam0": {}, "cam1": {}}})
        self.node.setup()
        self.published: list = []
        self.node.publish = lambda output, msg: self.published.append(msg)
        self.node.log = lambda line: None
        self.node.ended = lambda stream: False
        for k, world in enumerate(_clip_world("mocap:jump", frames)):
            poses = _exact_poses(world, {0: {"forearm_right"}, 1: {"forearm_right"}} if k in gap else None)
            for v, pose in enumerate(poses):
                self.node.topic = f"/cam{v}/body/pose"
                self.node.on_message(BodyPose(header=Header(seq=k, stamp_ns=round(k * 1e9 / 30), frame_id=f"cam{v}"),
                                              root=pose.root, members=pose.members))


def test_an_offline_runs_motion3d_csv_and_bvh_have_the_gaps_filled_and_a_stopped_one_keeps_them_as_solved(tmp_path):
    fed = _Fed(tmp_path / "run", range(8, 13))
    fed.node.on_end()
    rows = _read_rows(tmp_path / "run" / "motion3d.csv")
    said = [{m.name: m for m in msg.members} for msg in fed.published]
    assert len(rows) == len(said) == 20 and not (tmp_path / "run" / ".fill_gaps").exists()
    assert [said[k]["forearm_right"].conf < 0.5 for k in range(7, 14)] == [False] + [True] * 5 + [False]
    moved = 0.0
    for k, (row, msg, filled) in enumerate(zip(rows, said, filled_directions(BODY, fed.published), strict=True)):
        for name, m in msg.items():
            assert float(row[f"conf_{name}"]) == pytest.approx(m.conf, abs=1e-3)  # conf as solved
            got = np.array([float(row[f"d{a}_{name}"]) for a in "xyz"])
            assert got == pytest.approx(filled[name], abs=1e-5), (k, name)
            if name != "forearm_right" or k not in range(8, 13):
                assert got == pytest.approx(m.direction, abs=1e-5), (k, name)  # only the gap is drawn anew
            else:
                moved = max(moved, angle_deg(got, m.direction))
    ends = said[7]["forearm_right"].direction, said[13]["forearm_right"].direction
    assert angle_deg(np.array([float(rows[10][f"d{a}_forearm_right"]) for a in "xyz"]),
                     np.add(*ends)) < 0.5  # halfway between the sure ends (a short turn: the chord's middle)
    assert moved > 0.1 and read_bvh(tmp_path / "run" / "motion.bvh").motion.shape[0] == 20
    stopped = _Fed(tmp_path / "stopped", range(8, 13))
    stopped.node._stopping = True
    stopped.node.on_end()
    rows = _read_rows(tmp_path / "stopped" / "motion3d.csv")
    assert [r["dx_forearm_right"] for r in rows] == [f"{m.members[BODY.order.index('forearm_right')].direction[0]:.5f}"
                                                     for m in stopped.published]


# -- the node, through the launch file ---------------------------------------------------------------------------
def test_two_cameras_launch_writes_motion3d_and_pairs_every_frame(tmp_path):
    out = tmp_path / "run"
    r = launch("two_cameras.yaml", f"out:={out}", "frames:=20", "motion:=mocap:jump", "--quiet", timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = list(csv.reader(open(out / "motion3d.csv")))
    assert rows[0][:5] == ["frame", "time_s", "root_x", "root_y", "root_z"]
    assert rows[0][5:9] == ["dx_torso", "dy_torso", "dz_torso", "conf_torso"]
    assert len(rows[0]) == 5 + 4 * len(BODY.members) and len(rows) == 21
    d = np.array([float(x) for x in rows[10][5:8]])
    assert abs(np.linalg.norm(d) - 1) < 1e-3 and d[1] > 0.5  # the torso points up (crouching), a unit vector
    assert 0.6 < float(rows[10][3]) < 1.2  # the hips' height, metres
    summary = json.loads((out / "summary.json").read_text())
    pose3d = summary["nodes"]["pose3d"]
    assert pose3d["pairs"] == 20 and pose3d["unpaired_cam0"] == 0 and pose3d["late_cam1"] == 0
    assert pose3d["pair_gap_ms_max"] == 0.0  # the fake rig's cameras are synchronised
    assert summary["accuracy"]["frames"] == 20 and summary["accuracy"]["members"]["torso"]["mean"] < 3.0
    bvh = read_bvh(out / "motion.bvh")  # held back till the end (20 sets: not all learned), then the bones so far
    assert bvh.motion.shape[0] == 20
    thigh = np.linalg.norm(next(j for j in bvh.joints if j.name == "shin_left").offset)
    world = _clip_world("mocap:jump", 1)[0]
    true = np.linalg.norm(np.subtract(*world["thigh_left"]))
    model = Rig.build(BODY, "members", 1.75)
    model_thigh = np.linalg.norm(model.joints[model.carrier["shin_left"]].offset)
    # the thigh as learned through the real 2-D chains (their boxes run ~5-10 % long), not the model's
    assert abs(thigh / true - 1) < 0.1 and abs(thigh - model_thigh) > 1e-3


@pytest.mark.parametrize("args, expected", [
    (["cameras:=NOPE.yaml"], r"NOPE.yaml: no such camera file"),
    (["cameras:={rig}"], r"no camera 'cam1' \(the file has cam0\)"),
    (["cam0:={small}"], r"gives 320x240 frames but was calibrated at 640x480"),
    (["motion:=wave"], r"motion 'wave' is drawn in 2-D"),
    (["view:=side"], r"view:=side: input should be 'cam0', 'cam1' or 'orbit'"),
])
def test_bad_rig_inputs_are_one_line_and_exit_2(tmp_path, args, expected):
    save_cameras(tmp_path / "one.yaml", RIG[:1])
    small = tmp_path / "small"
    small.mkdir()
    for i in range(3):
        cv2.imwrite(str(small / f"{i}.png"), np.zeros((240, 320, 3), np.uint8))
    args = [a.format(rig=tmp_path / "one.yaml", small=small) for a in args]
    r = launch("two_cameras.yaml", f"out:={tmp_path / 'out'}", "--quiet", *args, timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr[-1500:])
    errors = [line for line in (r.stdout + r.stderr).splitlines() if "error:" in line]
    assert errors and any(re.search(expected, e) for e in errors), r.stdout[-1500:] + r.stderr[-1500:]
    assert "Traceback" not in r.stdout + r.stderr


# -- a 3-D run end to end: motion.bvh and motion.glb in Blender, the render, the overlays, a replay -------------
@pytest.fixture(scope="module")
def run3d(tmp_path_factory):
    out = tmp_path_factory.mktemp("run3d")
    r = launch("two_cameras.yaml", f"out:={out}", "frames:=30", "motion:=mocap:spin", "record:=true", "--quiet",
               timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def mixamo3d(tmp_path_factory):
    out = tmp_path_factory.mktemp("mixamo3d")
    r = launch("two_cameras.yaml", f"out:={out}", "frames:=30", "motion:=mocap:spin", "skeleton:=mixamo",
               "height:=1.62", "render:=false", "evaluate:=false", "--quiet", timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


def _directions(row: dict[str, str]) -> dict[str, np.ndarray]:
    return {m: np.array([float(row[f"d{a}_{m}"]) for a in "xyz"]) for m in BODY.members if row[f"dx_{m}"]}


def _read_rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["members", "mixamo"])
def test_blender_imports_the_3d_motion_bvh_with_the_directions_of_motion3d_csv(run3d, mixamo3d, variant):
    """A 3-D run's motion.bvh through Blender's own importer (Forward -Z, Up Y, native rotations): every
    member's direction from the imported joint positions within 0.5 deg of motion3d.csv's, in all three axes
    (the actor spins: the members point towards and away from the cameras), the hips where the csv has them."""
    from tests.test_end_to_end import BONES, blender_import

    out = run3d if variant == "members" else mixamo3d
    bones = BONES[variant] | ({"torso": ("torso", "head")} if variant == "members" else {})
    data = blender_import(out / "motion.bvh", "--file-axes")
    rows = _read_rows(out / "motion3d.csv")
    assert len(data["frames"]) == len(rows) == 30
    worst, checked, depth = 0.0, 0, 0.0
    for row, joints in zip(rows, data["frames"], strict=True):
        for name, d in _directions(row).items():
            bone, end = bones[name]
            head = np.array(joints[bone][0])
            tail = np.array(joints[bone][1] if end == "tail" else joints[end][0])
            worst = max(worst, angle_deg(tail - head, d))
            depth = max(depth, abs(d[2]))
            checked += 1
        hips = bones["torso"][0]
        assert joints[hips][0] == pytest.approx([float(row[f"root_{a}"]) for a in "xyz"], abs=2e-3)
    assert checked >= 30 * 8 and depth > 0.7
    assert worst < 0.5, worst
    tops = [y for head, tail in data["rest"].values() for y in (head[1], tail[1])]
    # the actor's own bones as pose3d learned them (the fake actor stands ~1.6 m), not the model at height:=
    assert 1.45 < max(tops) - min(tops) < 1.75


@pytest.mark.slow
def test_blender_imports_the_3d_motion_glb_with_the_directions_of_motion3d_csv(run3d):
    from tests.test_end_to_end import blender_import

    data = blender_import(run3d / "motion.glb", "--fps", "30", "--file-axes")
    rows = _read_rows(run3d / "motion3d.csv")
    assert data["keys"] == pytest.approx([float(r["time_s"]) * 30 for r in rows], abs=1e-3)
    ends = {"torso": "head", "upper_arm_left": "forearm_left", "upper_arm_right": "forearm_right",
            "thigh_left": "shin_left", "thigh_right": "shin_right"} | {
        n: f"{n}_end" for n in ("head", "forearm_left", "forearm_right", "shin_left", "shin_right")}
    worst = 0.0
    for row, joints in zip(rows, data["frames"], strict=True):
        for name, d in _directions(row).items():
            worst = max(worst, angle_deg(np.subtract(joints[ends[name]][0], joints[name][0]), d))
    assert worst < 0.5, worst


def _frames(path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = []
    while (got := cap.read())[0]:
        out.append(got[1])
    return out


@pytest.mark.slow
def test_the_3d_render_and_each_cameras_overlay_follow_the_solved_3d_pose(run3d):
    """render.mp4 (camera 0's view, the default): the character's dough lies on the solved 3-D members
    projected through camera 0. overlay_cam1.mp4: camera 1's recorded frame, changed along the solved members
    projected through camera 1 and nowhere far from them."""
    from nodes.record.mcap_io import read_all
    from tests.test_render3d import _near

    msgs, problem = read_all(run3d / "session.mcap", ["/body/pose3d", "/cam1/camera/image"])
    assert problem is None
    poses = [m.message for m in msgs if m.topic == "/body/pose3d"]
    images = {m.message.header.stamp_ns: m.message.data for m in msgs if m.topic == "/cam1/camera/image"}
    render, overlay = _frames(run3d / "render.mp4"), _frames(run3d / "overlay_cam1.mp4")
    assert len(render) == len(overlay) == len(poses) == 30
    assert len(_frames(run3d / "overlay_cam0.mp4")) == 30
    from nodes.render.view3d import pinhole

    view0 = pinhole(RIG[0], 640, 480)
    covered = []
    for k in (5, 15, 25):
        world = {m.name: (m.joint, m.end) for m in poses[k].members if m.joint and m.end and m.conf >= 0.5}
        assert len(world) >= 5
        frame = render[k].astype(int)
        dough = (frame[..., 2] - frame[..., 0] > 60)  # orange on a blue-grey room
        pts = np.array([view0.project(np.asarray(j) + f * np.subtract(e, j)) for j, e in world.values()
                        for f in np.linspace(0.3, 0.8, 6)])
        covered += list(dough[np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)])
        ys, xs = np.nonzero(dough)
        assert _near(np.stack([xs, ys], 1).astype(float), view0,
                     {m.name: (m.joint, m.end) for m in poses[k].members if m.joint and m.end}, 25.0).mean() > 0.85
        changed = np.abs(overlay[k].astype(int) - images[poses[k].stamps_ns["cam1"]].astype(int)).sum(axis=2) > 60
        pts = np.array([RIG[1].project(np.asarray(j) + f * np.subtract(e, j)) for j, e in world.values()
                        for f in np.linspace(0.2, 0.8, 8)])
        assert changed[np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)].mean() >= 0.8, k
        ys, xs = np.nonzero(changed)
        assert _near(np.stack([xs, ys], 1).astype(float), RIG[1],
                     {m.name: (m.joint, m.end) for m in poses[k].members if m.joint and m.end}, 8.0).mean() > 0.9
    # pooled over the three moments: the character is rigid (shoulders and hips fixed on the torso, at the
    # actor's learned places) while the solver hangs an upper arm or thigh at its own fabric, so at a moment
    # one member's piece may lie beside its solved line (it is ~10 cm off at frame 25 of this spin)
    assert np.mean(covered) >= 0.9, np.mean(covered)


@pytest.mark.slow
@pytest.mark.parametrize("topics", ["/cam0/body/pose,/cam1/body/pose,/cam0/markers,/cam1/markers",
                                    "/cam0/camera/image,/cam1/camera/image"])
def test_replaying_a_two_camera_log_gives_identical_motion3d_csv(run3d, tmp_path, topics):
    """The cameras' recorded poses and blobs (pose3d again) or frames (every camera's chain and pose3d again) from
    the log into the same graph: motion3d.csv and motion.bvh byte for byte."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    r = subprocess.run([sys.executable, "-m", "launch.replay", "play", str(run3d / "session.mcap"), "--topics", topics,
                        "two_cameras.yaml", f"out:={tmp_path}", "render:=false", "evaluate:=false", "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-1500:] + r.stderr[-1500:]
    for name in ("motion3d.csv", "motion.bvh"):
        assert (tmp_path / name).read_bytes() == (run3d / name).read_bytes(), name


@pytest.mark.slow
def test_an_offline_two_camera_runs_motion3d_csv_has_the_gaps_of_what_pose3d_said_filled(run3d):
    """/body/pose3d (the log) carries the sets as solved; motion3d.csv is them with the gaps filled (this spin's
    torso, unsure for a few sets while it turns, and the head with it), conf as solved; a live run does not."""
    from nodes.record.mcap_io import read_all

    msgs, problem = read_all(run3d / "session.mcap", ["/body/pose3d"])
    assert problem is None
    poses = [m.message for m in msgs]
    rows = _read_rows(run3d / "motion3d.csv")
    moved = set()
    for k, (row, pose, filled) in enumerate(zip(rows, poses, filled_directions(BODY, poses), strict=True)):
        for m in pose.members:
            assert float(row[f"conf_{m.name}"]) == pytest.approx(m.conf, abs=1e-3)
            if m.direction is None:
                assert row[f"dx_{m.name}"] == "" and filled[m.name] is None
                continue
            got = np.array([float(row[f"d{a}_{m.name}"]) for a in "xyz"])
            assert got == pytest.approx(filled[m.name], abs=1e-5), (k, m.name)
            if angle_deg(got, m.direction) > 1.0:
                moved.add(m.name)
    assert {"torso", "head"} <= moved and not (run3d / ".fill_gaps").exists()
    live = launch("--print", "two_cameras", "realtime:=true")
    assert live.returncode == 0 and "fill_gaps = True" not in live.stdout and "fill_gaps = False" in live.stdout
    offline = launch("--print", "two_cameras")
    assert offline.stdout.count("fill_gaps = True") == 2  # pose3d's files and render's motion.glb


def _turned_out_of_view(world: dict, name: str, camera: int, deg: float) -> dict:
    """`world` with member `name` turned about its joint to lie `deg` out of camera `camera`'s image plane, towards
    it (its side in the image kept)."""
    out = {k: (tuple(v[0]), tuple(v[1])) for k, v in world.items()}
    j, e = (np.asarray(p, float) for p in world[name])
    length = np.linalg.norm(e - j)
    ray = RIG[camera].centre - j
    ray = ray / np.linalg.norm(ray)
    across = (e - j) - ((e - j) @ ray) * ray
    across = across / np.linalg.norm(across)
    d = np.cos(np.radians(deg)) * across + np.sin(np.radians(deg)) * ray
    out[name] = (tuple(j), tuple(j + length * d))
    return out


def test_a_member_one_view_has_followed_for_long_is_not_sure_which_way_it_points():
    """Seen by camera 0 alone, a forearm 50 deg out of its image plane could as well point 50 deg the other way
    (its fabric nearer or further along the ray, half a bone from the elbow): 100 deg apart. Just after two
    views placed it, the forecast tells them apart and it is sure (and right); after `ALONE_FRAMES` frame sets of
    one view, which one the forecast holds is a coin's toss (measured: half of those on the fake rig's clips were
    more than 45 deg off), and its conf says so (the old core said 0.55 throughout)."""
    world = _turned_out_of_view(_clip_world("mocap:dance_a", 1)[0], "forearm_right", 0, 50.0)
    truth = _truth(world)
    solver = Pose3dSolver(BODY, RIG)
    for _ in range(5):
        sol = solver.solve(_exact_poses(world))
    assert sol.views["forearm_right"] == 2 and sol.conf["forearm_right"] >= 0.5
    confs = []
    for _ in range(ALONE_FRAMES + 2):
        sol = solver.solve(_exact_poses(world, hide={1: {"forearm_right"}}))
        assert sol.views["forearm_right"] == 1
        assert angle_deg(sol.direction["forearm_right"], truth["forearm_right"]) < 8.0  # still the right way
        confs.append(sol.conf["forearm_right"])
    assert min(confs[:ALONE_FRAMES - 1]) >= 0.5 and max(confs[ALONE_FRAMES:]) < 0.5, confs
    assert sol.conf["upper_arm_right"] >= 0.5  # its father, seen twice, is as sure as ever


def test_a_torso_misplaced_in_one_frame_leaves_the_shoulders_places_on_it():
    """Both views see the torso's fabric tilted 10 deg for one frame set, the rest of the body where it was (as a
    torso read from a wrong side of its box, or from a piece of it, swings): the places of the shoulders and hips
    in the torso's frame are not learned from that frame, so an upper arm camera 1 loses right after is still
    placed from its shoulder within a few degrees. (The old core took the swung torso's places: 11 deg off.)"""
    worlds = _clip_world("mocap:walk", 14)
    solver = Pose3dSolver(BODY, RIG)
    for world in worlds[:12]:
        solver.solve(_exact_poses(world))
    swung = {k: (np.asarray(v[0], float), np.asarray(v[1], float)) for k, v in worlds[12].items()}
    j, e = swung["torso"]
    c, a = (j + e) / 2, np.radians(10.0)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    swung["torso"] = (c + R @ (j - c), c + R @ (e - c))
    sol = solver.solve(_exact_poses(swung))
    assert sol.views["torso"] == 2 and sol.conf["torso"] >= 0.5  # taken, and sure
    assert angle_deg(sol.direction["torso"], _truth(worlds[12])["torso"]) > 8.0
    sol = solver.solve(_exact_poses(worlds[13], hide={1: {"upper_arm_left"}}))
    assert sol.views["upper_arm_left"] == 1 and sol.conf["upper_arm_left"] >= 0.5
    assert angle_deg(sol.direction["upper_arm_left"], _truth(worlds[13])["upper_arm_left"]) < 3.0


def test_a_member_one_view_sees_tilts_as_its_fabrics_length_on_screen_says_not_as_its_joints_depth():
    """Camera 1 loses an upper arm whose shoulder's learned place in the torso's frame is 4 cm off forward (as
    the shoulders' places come out through the real 2-D chains: a few cm): the line from that joint to the fabric
    tilts the arm in depth by ~10 deg; its fabric's length on camera 0's screen says how far it tilts out of that
    image whatever the joint's depth, and the arm comes within a few degrees (the old core: 9.1 deg off)."""
    worlds = _clip_world("mocap:walk", 14)
    solver = Pose3dSolver(BODY, RIG)
    for world in worlds[:13]:
        solver.solve(_exact_poses(world))
    arm = solver.index["upper_arm_left"]
    solver.local[arm] = solver.local[arm] + [0.0, 0.0, 0.04]
    sol = solver.solve(_exact_poses(worlds[13], hide={1: {"upper_arm_left"}}))
    assert sol.views["upper_arm_left"] == 1
    assert angle_deg(sol.direction["upper_arm_left"], _truth(worlds[13])["upper_arm_left"]) < 5.0


def _seen_from_camera_1(world: dict, points: np.ndarray) -> np.ndarray:
    """`_missed` for fabrics camera 0 alone sees at world `points` (N, 3) (a blob of camera 0's through each),
    camera 1 seeing the actor's exact boxes: 1 where camera 1 would have shown it, else 0."""
    poses = _exact_poses(world)
    layout = Layout.of(BODY)
    at = RIG[0].project(points)
    mine = Blobs(np.arange(len(points)), np.zeros(len(points), dtype=int), np.stack([at, at - 5.0, at + 5.0], axis=1),
                 np.ones(len(points)), np.zeros(len(points)), np.full(len(points), -1), np.zeros(len(points)))
    views, _ = _views(RIG, [mine, view_blobs(layout, poses[1], _boxes(poses[1]))])
    n = len(points)
    opt = _Options(*[np.zeros(n)] * 13, np.zeros(n, dtype=int), np.zeros(n), np.zeros((n, 2, 2, 3)))._replace(
        pick=np.stack([np.arange(n), np.full(n, -1)], axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):  # as in `search`
        look = _lookouts(RIG, views, opt, np.ones(n, dtype=bool))
    return _missed(look, np.linalg.norm(points - RIG[0].centre, axis=-1)[None])[0]


def test_a_reading_whose_views_stretches_disagree_costs_more_than_one_whose_agree():
    """Camera 1's box of the left forearm is wide, so its short side is a reading too: with camera 0's, it puts
    the axis ~86 deg off, where the two views' blob ends fall on different stretches of it. That reading of the
    pair costs `STRETCH_COST` more than the right one, whose stretches agree (and which costs nothing more)."""
    world = _clip_world("mocap:walk", 1)[0]
    poses = _exact_poses(world)
    boxes = [_boxes(p) for p in poses]
    centre = np.mean(next(m.fabric for m in poses[1].members if m.name == "forearm_left"), axis=0)
    k = next(i for i, b in enumerate(boxes[1]) if np.allclose(b.center, centre))
    boxes[1][k] = boxes[1][k].model_copy(update={"size": (boxes[1][k].size[0], 0.7 * boxes[1][k].size[0])})
    layout = Layout.of(BODY)
    views, _ = _views(RIG, [view_blobs(layout, p, b) for p, b in zip(poses, boxes, strict=True)])
    order = [m for group in layout.levels for m in group]
    opt, sizes = _options(RIG, views, layout, order)
    M = len(layout.names)
    lengths = np.array([np.linalg.norm(np.subtract(*world[n][::-1])) for n in layout.names])
    with np.errstate(divide="ignore", invalid="ignore"):  # as in `search`
        opt, prior = _prior(layout, opt, sizes, order, lengths, np.full((M, 3), np.nan), np.full((M, 3), np.nan),
                            np.zeros((M, 2)), np.stack([c.centre for c in RIG]))
        added = prior.alone - (opt.base - prior.mine.sum(axis=1))  # BONUS is 1 (inf - inf: not one fabric)
    mine = np.repeat(order, sizes) == layout.names.index("forearm_left")
    pair = mine & (opt.n == 2) & (opt.flat == opt.flat[mine & (opt.n == 2)][0]).all(axis=1)
    off = np.degrees(np.arccos(np.minimum(1.0, np.abs(opt.axis[pair] @ _truth(world)["forearm_left"]))))
    assert sorted(zip(off.round(), added[pair], strict=True)) == [(0.0, 0.0), (86.0, STRETCH_COST)]


def test_a_placement_the_other_camera_would_have_seen_is_told_from_one_behind_its_blobs():
    """A fabric only camera 0 sees is nearer or further along its ray; a placement camera 1 sees in the open (in
    its frame, on none of its boxes) would have been a blob there, one behind a box of camera 1's (the torso's)
    may be hidden: only the first costs (`VISIBLE_COST`), which is what tells the two apart where the forecast
    has followed one view for long."""
    world = _clip_world("mocap:walk", 1)[0]
    j, e = (np.asarray(p) for p in world["torso"])
    behind = 0.5 * (j + e) + 0.3 * unit(0.5 * (j + e) - RIG[1].centre)  # behind the torso from camera 1
    hip = np.asarray(world["thigh_left"][0])
    aside = hip + 0.6 * unit(np.cross(hip - RIG[1].centre, [0.0, 1.0, 0.0]))  # beside the actor, in the open
    back = RIG[1].centre - 0.5 * unit(hip - RIG[1].centre)  # behind camera 1
    assert _seen_from_camera_1(world, np.stack([behind, aside, back])).tolist() == [0.0, 1.0, 0.0]


def test_where_the_other_camera_sees_a_ray_is_where_it_projects_in_its_frame_and_off_its_boxes():
    """The stretches of a ray the other camera sees (worked out once a frame, `_lookouts`) say what projecting
    each placement into it says: in its frame and off each of its boxes (`VISIBLE_PX` of slack)."""
    world = _clip_world("mocap:walk", 1)[0]
    rng = np.random.default_rng(3)
    hip = np.asarray(world["thigh_left"][0])
    fabrics = np.array([np.mean(world[m], axis=0) for m in BODY.members if BODY.members[m].colour])
    points = np.concatenate([hip + rng.uniform(-1.5, 1.5, (300, 3)),
                             fabrics[rng.integers(len(fabrics), size=300)] + rng.normal(0.0, 0.06, (300, 3))])
    cam, boxes = RIG[1], _boxes(_exact_poses(world)[1])
    uv = cam.project(points)
    m = VISIBLE_PX
    inside = (uv[:, 0] >= m) & (uv[:, 0] <= cam.width - m) & (uv[:, 1] >= m) & (uv[:, 1] <= cam.height - m)
    on = np.zeros(len(points), dtype=bool)
    for b in boxes:  # in the box's own frame, its half sides (each `VISIBLE_PX` longer)
        a = np.radians(b.angle_deg)
        rel = uv - b.center
        u, v = rel @ [np.cos(a), np.sin(a)], rel @ [-np.sin(a), np.cos(a)]
        on |= (np.abs(u) <= 0.5 * b.size[0] + m) & (np.abs(v) <= 0.5 * b.size[1] + m)
    truth = (inside & ~on).astype(float)
    got = _seen_from_camera_1(world, points)
    assert 0.2 < truth.mean() < 0.9 and on.sum() >= 50, (truth.mean(), on.sum())
    # within the lens's bend over a box's side, which neither models
    assert np.mean(got == truth) >= 0.98, np.mean(got == truth)


def test_a_member_hung_alone_from_a_shoulder_whose_place_one_frame_taught_is_not_sure():
    """A shoulder's place in the torso's frame learned from one frame set (the first, where a misread torso has
    no frame before it to be told from) may be off: an upper arm one view sees hung there says conf < 0.5 till
    `PLACINGS` frame sets have placed its shoulder (the old core: 0.55 from the first; on the fake rig's `dance_a`,
    a thigh hung from a hip taught by three frames where it was 30 deg off was said sure and 50-70 deg off)."""
    worlds = _clip_world("mocap:walk", PLACINGS + 2)
    solver = Pose3dSolver(BODY, RIG)
    solver.solve(_exact_poses(worlds[0]))
    sol = solver.solve(_exact_poses(worlds[1], hide={1: {"upper_arm_left"}}))
    assert sol.views["upper_arm_left"] == 1 and sol.conf["upper_arm_left"] < 0.5
    for world in worlds[2:PLACINGS + 1]:
        solver.solve(_exact_poses(world))
    sol = solver.solve(_exact_poses(worlds[PLACINGS + 1], hide={1: {"upper_arm_left"}}))
    assert sol.views["upper_arm_left"] == 1 and sol.conf["upper_arm_left"] >= 0.5

