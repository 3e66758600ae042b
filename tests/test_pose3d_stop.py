"""A camera that stops: the pose3d node says so once, goes on with the other cameras (never waiting for a
partner nor mixing moments), takes the camera back when its frames return; one that stopped for good: the
whole take written, then one error line and exit 2; the ragged end of a take is not a stop. The node's handlers are driven as the
runtime drives them (its clock replaced for the live case), then the real graph with one camera shorter."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from graph import NodeError
from messages import BodyPose, Header, MarkerBox, MarkerSet
from nodes.pose3d import node as pose3d_node
from nodes.pose3d.node import Pose3dNode
from tests.conftest import launch
from tests.test_pose3d import BODY, _clip_world, _exact_poses

PERIOD_NS = round(1e9 / 30)
WORLDS = _clip_world("mocap:jump", 40)


class Driven:
    """A pose3d node with the poses of both cameras as its inputs, fed message by message."""

    def __init__(self, out: str = "", live: bool = False, stall_s: float = 1.0) -> None:
        self.node = Pose3dNode({"name": "pose3d", "params": {"out": out, "learn_frames": 5, "stall_s": stall_s},
                                "inputs": {"cam0": {}, "cam1": {}}})
        self.node.setup()
        self.node.live = live
        self.published: list = []
        self.logs: list[str] = []
        self.ended: set[str] = set()
        self.node.publish = lambda output, msg: self.published.append(msg)
        self.node.log = self.logs.append
        self.node.ended = lambda stream: stream in self.ended  # the runtime's end-of-stream, as the test says

    def send(self, view: str, k: int) -> None:
        pose = _exact_poses(WORLDS[k])[int(view[-1])]
        self.node.topic = f"/{view}/body/pose"
        self.node.on_message(BodyPose(header=Header(seq=k, stamp_ns=k * PERIOD_NS, frame_id=view),
                                      root=pose.root, members=pose.members))

    def stats(self) -> dict:
        self.node.before_stats()
        return dict(self.node._extra_stats)

    def mixed(self) -> list:
        """Published sets whose cameras' stamps are of different moments."""
        return [m.stamps_ns for m in self.published if max(m.stamps_ns.values()) - min(m.stamps_ns.values()) > 0]


def test_a_camera_whose_stream_ends_early_is_said_once_and_the_others_go_on(tmp_path):
    d = Driven(str(tmp_path))
    for k in range(40):
        d.send("cam0", k)
        if k < 10:
            d.send("cam1", k)
        elif k == 10:
            d.ended.add("cam1")  # its capture ended: EOS on its stream
    warnings = [x for x in d.logs if "warning" in x]
    assert len(warnings) == 1 and "camera cam1 stopped" in warnings[0] and "cam0 alone" in warnings[0]
    assert len(d.published) == 40 and not d.mixed()  # every cam0 frame solved, none held back or mixed
    assert [sorted(m.stamps_ns) for m in d.published[10:]] == [["cam0"]] * 30
    assert all(m.conf < 0.6 for m in d.published[-1].members)  # one view: not sure of its depth
    s = d.stats()
    assert s["without_cam1"] == 30 and s["stopped_cam1"] == 1 and s["without_cam0"] == 0
    with pytest.raises(NodeError, match=r"camera cam1 stopped \(its stream ended\) 1\.0 s before the others' end: "
                                         r"30 of 40 frame sets were solved without it"):
        d.node.on_end()
    assert len(list(csv.reader(open(tmp_path / "motion3d.csv")))) == 41  # the whole take, written before the error
    assert (tmp_path / "motion.bvh").stat().st_size > 0


def test_the_ragged_end_of_a_take_is_no_stop():
    d = Driven()
    for k in range(20):
        d.send("cam0", k)
        if k < 19:
            d.send("cam1", k)
    d.ended.add("cam1")  # cam1 ended a frame before cam0: the last cam0 frame has no partner
    d.node.on_end()  # no error
    assert len(d.published) == 19 and not any("warning" in x for x in d.logs)
    s = d.stats()
    assert s["without_cam1"] == 0 and s["unpaired_cam0"] == 1


def test_a_live_camera_gone_silent_is_stopped_then_taken_back(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(pose3d_node, "_clock", lambda: clock[0])
    d = Driven(live=True, stall_s=0.3)
    for k in range(40):  # 30 fps; cam1 silent from frame 10 to 24 (half a second: past stall_s)
        clock[0] = 100.0 + k / 30
        d.send("cam0", k)
        if not 10 <= k < 25:
            d.send("cam1", k)
    stopped = [x for x in d.logs if "camera cam1 stopped" in x]
    assert len(stopped) == 1 and "nothing from it for" in stopped[0]
    assert any("camera cam1 is back" in x for x in d.logs)
    assert not d.mixed()
    both = [m.header.seq for m in d.published if len(m.stamps_ns) == 2]
    alone = [m.header.seq for m in d.published if len(m.stamps_ns) == 1]
    # paired again once it is back (its first frame back came after cam0's of that moment, solved alone)
    assert both[:10] == list(range(10)) and both[-14:] == list(range(26, 40))
    assert alone and all(10 <= k <= 25 for k in alone) and len(alone) == d.stats()["without_cam1"]
    assert d.stats()["stopped_cam1"] == 0
    d.node.on_end()  # it came back: its lines and stats tell, the take is no failure


def test_a_silence_shorter_than_stall_s_is_no_stop(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(pose3d_node, "_clock", lambda: clock[0])
    d = Driven(live=True, stall_s=0.5)
    for k in range(30):  # cam1 drops frames 5..14 (a third of a second, within stall_s): unpaired, not stopped
        clock[0] = k / 30
        d.send("cam0", k)
        if not 5 <= k < 15:
            d.send("cam1", k)
    d.node.on_end()
    assert len(d.published) == 20 and d.stats()["without_cam1"] == 0 and not any("warning" in x for x in d.logs)


def test_the_rig_with_a_camera_that_stops_early_writes_the_take_and_exits_2(tmp_path):
    out = tmp_path / "run"
    r = launch("two_cameras.yaml", f"out:={out}", "frames:=40", "frames1:=12", "motion:=mocap:jump", "render:=false",
               timeout=180)
    text = r.stdout + r.stderr
    assert r.returncode == 2, text[-2000:]
    errors = [x for x in text.splitlines() if "error:" in x]
    assert len(errors) == 1 and "camera cam1 stopped (its stream ended) 0.9 s before the others' end: 28 of 40 " \
        "frame sets were solved without it" in errors[0], text[-2000:]
    assert sum("warning: camera cam1 stopped (its stream ended) after 12 frame sets" in x
               for x in text.splitlines()) == 1
    assert "Traceback" not in text
    rows = list(csv.reader(open(out / "motion3d.csv")))
    assert len(rows) == 41 and [int(r[0]) for r in rows[1:]] == list(range(40))
    pose3d = json.loads((out / "summary.json").read_text())["nodes"]["pose3d"]
    assert pose3d["pairs"] == 40 and pose3d["without_cam1"] == 28 and pose3d["stopped_cam1"] == 1
    torso = np.array([[float(x) for x in r[5:8]] for r in rows[1:]])
    assert np.isfinite(torso).all()  # the torso carried through the frames cam0 saw alone


def test_a_camera_that_ended_early_behind_the_others_last_frames_is_stopped_at_the_end():
    d = Driven()
    for k in range(40):  # cam0's chain ran ahead: all its frames are in before cam1's stream ends
        d.send("cam0", k)
    for k in range(10):
        d.send("cam1", k)
    d.ended |= {"cam0", "cam1"}
    with pytest.raises(NodeError, match=r"camera cam1 stopped \(its stream ended\) 1\.0 s before the others' end: "
                                         r"30 of 40 frame sets"):
        d.node.on_end()
    assert len(d.published) == 40 and not d.mixed()


def test_a_live_camera_that_never_sends_is_waited_for_then_left_out(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(pose3d_node, "_clock", lambda: clock[0])
    d = Driven(live=True, stall_s=0.3)
    solved = []
    for k in range(40):  # cam1 never opens; webcams open at their own pace: it is given START_GRACE_S
        clock[0] = k * pose3d_node.START_GRACE_S / 30
        d.send("cam0", k)
        solved.append(len(d.published))
    stopped = [x for x in d.logs if "camera cam1 stopped" in x]
    assert len(stopped) == 1 and solved.index(next(n for n in solved if n)) == 31  # waited for, then left out
    # the frames a live join holds (30, a second) solved then, and every one after
    assert [m.header.seq for m in d.published] == list(range(2, 40))
    with pytest.raises(NodeError, match=r"camera cam1 stopped \(nothing from it for 5\.\d s\) before its first frame"):
        d.node.on_end()


def test_the_blobs_alone_without_a_2d_prior_and_a_camera_with_neither_is_one_line():
    """Without each camera's 2-D skeleton (its /NAME/body/pose not in the launch) the node pairs and solves the
    blobs alone; a camera with neither input is refused in one line."""
    node = Pose3dNode({"name": "pose3d", "params": {}, "inputs": {"markers_cam0": {}, "markers_cam1": {}}})
    node.setup()
    out: list = []
    node.publish = lambda output, msg: out.append(msg)
    assert not node.priors and node.join.streams == ["markers_cam0", "markers_cam1"]
    with pytest.raises(NodeError, match=r"camera 'cam1' has neither /cam1/markers nor /cam1/body/pose"):
        Pose3dNode({"name": "pose3d", "params": {}, "inputs": {"cam0": {}, "markers_cam0": {}}}).setup()
    for view in ("cam0", "cam1"):  # an empty frame from each camera: one set, solved, nothing seen
        node.topic = f"/{view}/markers"
        node.on_message(MarkerSet(header=Header(seq=0, stamp_ns=0, frame_id=view), width=640, height=480, fps=30.0,
                                  boxes=[]))
    assert len(out) == 1 and sorted(out[0].stamps_ns) == ["cam0", "cam1"]


def _boxes(pose: BodyPose) -> list[MarkerBox]:
    """Each fabric of an exact pose as its components' box (as long as it is, a tenth as wide)."""
    out = []
    for mp in pose.members:
        if mp.fabric is None:
            continue
        (x0, y0), (x1, y1) = mp.fabric
        length = float(np.hypot(x1 - x0, y1 - y0))
        angle = float(np.degrees(np.arctan2(y1 - y0, x1 - x0)))
        out.append(MarkerBox(colour=BODY.members[mp.name].colour, rank=0, area=max(1, round(0.1 * length ** 2)),
                             centroid=(0.5 * (x0 + x1), 0.5 * (y0 + y1)), center=(0.5 * (x0 + x1), 0.5 * (y0 + y1)),
                             size=(length, 0.1 * length), angle_deg=angle,
                             axis=((x1 - x0) / max(length, 1e-9), (y1 - y0) / max(length, 1e-9)), length=length,
                             width=0.1 * length))
    return out


@pytest.mark.parametrize("live", [False, True])
def test_live_a_pose_whose_blobs_were_dropped_is_solved_from_its_fabrics(live):
    """`latest` inputs drop samples, each its own: live, a set is the cameras' poses, each with its blobs of that
    moment where they came; offline (lossless) a set is every stream's sample of the moment, as ever."""
    node = Pose3dNode({"name": "pose3d", "params": {},
                       "inputs": {k: {} for k in ("cam0", "cam1", "markers_cam0", "markers_cam1")}})
    node.setup()
    node.live = live
    out: list = []
    node.publish = lambda output, msg: out.append(msg)
    for k in range(12):
        header = {v: Header(seq=k, stamp_ns=k * PERIOD_NS, frame_id=v) for v in ("cam0", "cam1")}
        poses = _exact_poses(WORLDS[k])
        for v, pose in zip(("cam0", "cam1"), poses, strict=True):
            if not (v == "cam1" and k in (3, 4)):  # cam1's blobs of frames 3 and 4 dropped
                node.topic = f"/{v}/markers"
                node.on_message(MarkerSet(header=header[v], width=640, height=480, fps=30.0, boxes=_boxes(pose)))
        for v, pose in zip(("cam0", "cam1"), poses, strict=True):
            node.topic = f"/{v}/body/pose"
            node.on_message(BodyPose(header=header[v], root=pose.root, members=pose.members))
    assert [m.header.seq for m in out] == (list(range(12)) if live else [k for k in range(12) if k not in (3, 4)])
    node.before_stats()
    assert node._extra_stats["fabrics_only_cam1"] == (2 if live else 0) and node._extra_stats["without_cam1"] == 0
    assert all(len(m.stamps_ns) == 2 for m in out)
