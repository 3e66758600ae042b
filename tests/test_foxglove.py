"""Foxglove sees what the graph produced: the log's views through the official readers (mcap and Foxglove's
protobuf schemas), the live bridge through a WebSocket client of its protocol, and old logs still replaying."""

import json
import re
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from body.model import DISPLAY_BGR
from messages import BodyPose, Header, Image, LabelImage, MarkerBox, MarkerSet, MemberPose
from messages.foxglove import SCENE_M_PER_PX, image_view, views
from nodes.record.mcap_io import LogWriter, read_log
from tests.conftest import ROOT, launch, write
from tests.foxglove_client import FoxgloveClient

DECODERS = {"foxglove.RawImage": RawImage, "foxglove.CompressedImage": CompressedImage,
            "foxglove.ImageAnnotations": ImageAnnotations, "foxglove.SceneUpdate": SceneUpdate}
FRAMES = 20


def decode(schema_name: str, data: bytes):
    return json.loads(data) if schema_name.startswith("easymocap.view.") else DECODERS[schema_name].FromString(data)


def ns(stamp) -> int:
    return stamp.seconds * 1_000_000_000 + stamp.nanos


def limbs(pose: BodyPose) -> list[MemberPose]:
    return [m for m in pose.members if m.joint is not None and m.end is not None]


def check_box_loop(ann, box: MarkerBox) -> None:
    """A closed line whose centre is the box's and whose sides are the box's width and height."""
    assert ann.type == PointsAnnotation.LINE_LOOP and len(ann.points) == 4
    pts = np.array([(p.x, p.y) for p in ann.points])
    assert np.allclose(pts.mean(axis=0), box.center, atol=1e-3)
    sides = sorted(np.hypot(*(pts[i] - pts[(i + 1) % 4])) for i in range(2))
    assert np.allclose(sides, sorted(box.size), atol=1e-3)
    want = DISPLAY_BGR[box.colour]
    got = ann.outline_color
    assert np.allclose((got.b, got.g, got.r), np.array(want) / 255)


def check_scene(scene, pose: BodyPose) -> None:
    (entity,) = scene.entities
    points = [(p.x, p.y, p.z) for p in entity.lines[0].points]
    want = [(x * SCENE_M_PER_PX, 0.0, -y * SCENE_M_PER_PX) for m in limbs(pose) for (x, y) in (m.joint, m.end)]
    assert len(points) == len(want) >= 2 * 8 and np.allclose(points, want)


def check_skeleton(ann: ImageAnnotations, pose: BodyPose) -> None:
    lines, joints = ann.points
    assert lines.type == PointsAnnotation.LINE_LIST and joints.type == PointsAnnotation.POINTS
    assert [(p.x, p.y) for p in lines.points] == [p for m in limbs(pose) for p in (m.joint, m.end)]
    assert [(p.x, p.y) for p in joints.points] == [m.joint for m in limbs(pose)]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """The vision chain and the recorder, its camera view lossless (foxglove_image: raw)."""
    out = tmp_path_factory.mktemp("fox")
    f = write(out / "graph.yaml", f"""
        launch:
          - node: {{name: capture, module: nodes.capture, required: true,
                    params: {{source: synthetic, frames: {FRAMES}, motion: jumping_jack}}}}
          - node: {{name: segment, module: nodes.segment}}
          - node: {{name: components, module: nodes.components, params: {{spare: 6}}}}
          - node: {{name: skeleton, module: nodes.skeleton, params: {{out: {out}}}}}
          - node: {{name: record, module: nodes.record,
                    params: {{path: {out}/session.mcap, foxglove_image: raw}}}}
    """)
    r = launch(str(f), "--quiet", timeout=120)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    return out


@pytest.mark.slow
def test_every_view_in_the_log_decodes_to_what_the_graph_produced(session):
    ours = {(m.topic, m.message.header.stamp_ns): m.message for m in read_log(session / "session.mcap")}
    seen: dict[str, int] = {}
    with open(session / "session.mcap", "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            if "view_of" not in channel.metadata:
                continue
            assert schema.encoding == ("protobuf" if schema.name.startswith("foxglove.") else "jsonschema")
            view = decode(schema.name, message.data)
            source = ours.get((channel.metadata["view_of"], message.log_time))
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == "/foxglove/camera/image":
                assert ns(view.timestamp) == message.log_time and view.encoding == "bgr8"
                pixels = np.frombuffer(view.data, np.uint8).reshape(view.height, view.step // 3, 3)
                assert np.array_equal(pixels, source.data)
            elif channel.topic == "/foxglove/segment/labels":
                assert view.format == "png"
                shown = cv2.imdecode(np.frombuffer(view.data, np.uint8), cv2.IMREAD_COLOR)
                want = np.zeros((*source.data.shape, 3), np.uint8)
                for i, colour in enumerate(source.colours, start=1):
                    want[source.data == i] = DISPLAY_BGR[colour]
                assert np.array_equal(shown, want)
            elif channel.topic == "/foxglove/markers":
                assert len(view.points) == len(source.boxes) >= 9
                for ann, box in zip(view.points, source.boxes, strict=True):
                    check_box_loop(ann, box)
            elif channel.topic == "/foxglove/body/pose/annotations":
                check_skeleton(view, source)
            elif channel.topic == "/foxglove/body/pose/scene":
                check_scene(view, source)
            elif channel.topic == "/foxglove/body/pose/angles":
                for m in source.members:
                    assert view[f"abs_{m.name}"] == m.abs_deg and view[f"conf_{m.name}"] == m.conf
            elif channel.topic.startswith("/foxglove/stats/"):
                assert view["rate_hz"] is None or view["rate_hz"] >= 0
            else:
                pytest.fail(f"an unexpected view {channel.topic}")
    per_frame = ["/foxglove/camera/image", "/foxglove/segment/labels", "/foxglove/markers",
                 "/foxglove/body/pose/annotations", "/foxglove/body/pose/scene", "/foxglove/body/pose/angles"]
    assert {t: seen.get(t) for t in per_frame} == dict.fromkeys(per_frame, FRAMES)


@pytest.mark.slow
def test_a_log_without_the_views_replays_as_one_with_them(session, tmp_path):
    """An old log (our channels only, as every log before the views) replays into the skeleton exactly as the
    new one does, and `launch.replay info` reads both."""
    old = tmp_path / "old.mcap"
    w = LogWriter(old)
    for m in read_log(session / "session.mcap"):
        w.write(m.topic, m.message)
    w.close()
    outs = {}
    for name, log in (("old", old), ("new", session / "session.mcap")):
        info = subprocess.run([sys.executable, "-m", "launch.replay", "info", str(log)], cwd=ROOT,
                              capture_output=True, text=True, timeout=60)
        assert info.returncode == 0 and "/camera/image" in info.stdout, info.stderr
        assert ("Foxglove view" in info.stdout) == (name == "new")
        outs[name] = tmp_path / name
        r = subprocess.run([sys.executable, "-m", "launch.replay", "play", str(log), "--topics", "/markers",
                            "full_body.yaml", f"out:={outs[name]}", "render:=false", "evaluate:=false", "--quiet"],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr
    csv = (outs["new"] / "motion.csv").read_bytes()
    assert csv == (outs["old"] / "motion.csv").read_bytes() and csv.count(b"\n") == FRAMES + 1


def test_the_camera_view_is_a_close_jpeg_by_default_and_raw_is_exact():
    rng = np.random.default_rng(1)
    frame = cv2.GaussianBlur(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), (9, 9), 3)
    msg = Image(header=Header(seq=3, stamp_ns=4_000_000_123), data=frame)
    jpeg = CompressedImage.FromString(image_view("/foxglove/camera/image", msg).data)
    assert jpeg.format == "jpeg" and ns(jpeg.timestamp) == 4_000_000_123
    shown = cv2.imdecode(np.frombuffer(jpeg.data, np.uint8), cv2.IMREAD_COLOR).astype(float)
    assert 10 * np.log10(255**2 / np.mean((shown - frame) ** 2)) > 35  # PSNR, dB
    raw = RawImage.FromString(image_view("/foxglove/camera/image", msg, "raw").data)
    assert np.array_equal(np.frombuffer(raw.data, np.uint8).reshape(frame.shape), frame)


def test_views_of_every_message_type_and_none_of_the_truth():
    header = Header(seq=0, stamp_ns=0)
    labels = LabelImage(header=header, colours=["blue", "red"], data=np.array([[0, 1], [2, 0]], np.uint8))
    box = MarkerBox(colour="red", rank=0, area=20, centroid=(5, 5), center=(5, 5), size=(4, 10), angle_deg=30,
                    axis=(0, 1), length=10, width=4)
    marks = MarkerSet(header=header, width=64, height=48, boxes=[box])
    (ann,) = views("/markers", marks)
    check_box_loop(ImageAnnotations.FromString(ann.data).points[0], box)
    (png,) = views("/segment/labels", labels)
    shown = cv2.imdecode(np.frombuffer(CompressedImage.FromString(png.data).data, np.uint8), cv2.IMREAD_COLOR)
    assert [tuple(shown[1, 0]), tuple(shown[0, 1]), tuple(shown[0, 0])] == [DISPLAY_BGR["red"], DISPLAY_BGR["blue"],
                                                                             (0, 0, 0)]
    pose = BodyPose(header=header, root=(1, 2), members=[
        MemberPose(name="torso", abs_deg=3.5, rel_deg=3.5, conf=0.9, joint=(10, 20), end=(10, 5)),
        MemberPose(name="head", abs_deg=None, rel_deg=None, conf=0.0)])
    by_topic = {v.topic: v for v in views("/body/pose", pose)}
    assert set(by_topic) == {"/foxglove/body/pose/annotations", "/foxglove/body/pose/scene",
                             "/foxglove/body/pose/angles"}
    assert json.loads(by_topic["/foxglove/body/pose/angles"].data) == {
        "abs_torso": 3.5, "rel_torso": 3.5, "conf_torso": 0.9, "abs_head": None, "rel_head": None, "conf_head": 0.0}
    points = [(p.x, p.y, p.z) for p in SceneUpdate.FromString(by_topic["/foxglove/body/pose/scene"].data)
              .entities[0].lines[0].points]
    assert np.allclose(points, [(10 * SCENE_M_PER_PX, 0, -20 * SCENE_M_PER_PX), (10 * SCENE_M_PER_PX, 0,
                                                                                  -5 * SCENE_M_PER_PX)])
    from messages import GroundTruth, InputStats, NodeStats

    assert views("/camera/truth", GroundTruth(header=header, root=(1, 2), members=pose.members)) == []
    stats = NodeStats(header=header, node="skeleton", rate_hz=29.5, latency_ms_p50=4.25,
                      inputs={"markers": InputStats(received=10, dropped=3)})
    (plot,) = views("/stats", stats)
    assert plot.topic == "/foxglove/stats/skeleton" and json.loads(plot.data) == {
        "rate_hz": 29.5, "latency_ms_p50": 4.25, "latency_ms_p99": None, "cpu_ms_per_msg": None, "handled": 0,
        "dropped": 3, "pss_mb": 0.0}


def test_the_layout_shows_only_topics_the_graph_writes():
    layout = json.loads((ROOT / "launch" / "foxglove_layout.json").read_text())
    text = json.dumps(layout["configById"])
    topics = set(re.findall(r'"(/foxglove/[A-Za-z0-9_/]+?)(?:[."{]|$)', text))
    member_fields = set(re.findall(r"angles\.((?:abs|rel|conf)_\w+)", text))
    from body.model import load_body

    members = load_body("full_body").members
    assert member_fields and all(f.split("_", 1)[1] in members for f in member_fields)
    known = {"/foxglove/camera/image", "/foxglove/segment/labels", "/foxglove/markers",
             "/foxglove/body/pose/annotations", "/foxglove/body/pose/scene", "/foxglove/body/pose/angles"}
    nodes = {"capture", "segment", "components", "skeleton", "render", "record", "evaluate", "foxglove"}
    assert topics and all(t in known or t.removeprefix("/foxglove/stats/") in nodes for t in topics), topics
    kinds = {panel.split("!")[0] for panel in layout["configById"]}
    assert {"Image", "3D", "Plot"} <= kinds


@pytest.mark.slow
def test_a_foxglove_client_sees_the_live_graph(tmp_path):
    """A client of the Foxglove protocol joins a live graph on 127.0.0.1, subscribes to the image and pose
    channels, and what it decodes is what the graph produced (the same run's log)."""
    proc = subprocess.Popen([sys.executable, "-m", "launch", "full_body.yaml", f"out:={tmp_path}", "realtime:=true",
                             "frames:=90", "render:=false", "record:=true", "foxglove:=0"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    got = []
    try:
        deadline, url = time.monotonic() + 60, None
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line, "the launcher ended before the bridge said where it listens"
            found = re.search(r"foxglove bridge on (ws://127\.0\.0\.1:\d+)", line)
            url = found and found.group(1)
        assert url, "no bridge address within 60 s"
        wanted = {"/foxglove/camera/image", "/foxglove/body/pose/scene", "/foxglove/body/pose/annotations",
                  "/body/pose"}
        client = FoxgloveClient(url, wanted)
        got = list(client.messages(seconds=8))
        client.close()
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out[-3000:]
    assert client.server_info.get("name") == "easymocap"
    recorded = {(m.topic, m.message.header.stamp_ns): m.message for m in read_log(tmp_path / "session.mcap")}
    checked: dict[str, int] = {}
    for r in got:
        msg = json.loads(r.data) if r.topic == "/body/pose" else decode(r.schema_name, r.data)
        source_topic = "/camera/image" if r.topic == "/foxglove/camera/image" else "/body/pose"
        source = recorded[(source_topic, r.log_time)]
        if r.topic == "/foxglove/camera/image":  # the bridge's default: lossless
            assert r.schema_name == "foxglove.RawImage"
            assert np.array_equal(np.frombuffer(msg.data, np.uint8).reshape(source.data.shape), source.data)
        elif r.topic == "/foxglove/body/pose/scene":
            check_scene(msg, source)
        elif r.topic == "/foxglove/body/pose/annotations":
            check_skeleton(msg, source)
        else:
            assert BodyPose.model_validate(msg) == source
        checked[r.topic] = checked.get(r.topic, 0) + 1
    assert set(checked) == wanted and min(checked.values()) >= 10, checked
