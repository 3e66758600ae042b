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
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from body.model import DISPLAY_BGR
from messages import BodyPose, BodyPose3d, Header, Image, LabelImage, MarkerBox, MarkerSet, MemberPose
from messages.foxglove import SCENE_M_PER_PX, WORLD_FRAME, WORLD_Z_UP, image_view, views
from messages.schemas import GroundTruth3d, MemberPose3d
from nodes.foxglove.node import FoxgloveBridge, FoxgloveParams
from nodes.record.mcap_io import LogWriter, read_log
from tests.conftest import ROOT, launch, write
from tests.foxglove_client import FoxgloveClient

DECODERS = {"foxglove.RawImage": RawImage, "foxglove.CompressedImage": CompressedImage,
            "foxglove.ImageAnnotations": ImageAnnotations, "foxglove.SceneUpdate": SceneUpdate,
            "foxglove.FrameTransform": FrameTransform}
FRAMES = 20
LAYOUTS = {"one camera": ROOT / "launch" / "foxglove_layout.json", "two cameras": ROOT / "launch" / "foxglove_layout_3d.json"}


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


def check_scene3d(scene, pose: BodyPose3d) -> None:
    """The stick figure's lines are the pose's joint -> end of every member it placed, in world metres."""
    (entity,) = scene.entities
    assert entity.frame_id == WORLD_FRAME
    points = [(p.x, p.y, p.z) for p in entity.lines[0].points]
    want = [p for m in pose.members if m.joint is not None and m.end is not None for p in (m.joint, m.end)]
    assert len(points) == len(want) >= 2 * 6 and points == want


def check_world_tf(tf) -> None:
    """`world` (Y up) stands in `world_z_up` with its Y axis along Z: the transform's rotation maps (0, 1, 0)
    to (0, 0, 1) and keeps the origin."""
    assert (tf.parent_frame_id, tf.child_frame_id) == (WORLD_Z_UP, WORLD_FRAME)
    q = tf.rotation
    rot = np.array([[1 - 2 * (q.y**2 + q.z**2), 2 * (q.x * q.y - q.z * q.w), 2 * (q.x * q.z + q.y * q.w)],
                    [2 * (q.x * q.y + q.z * q.w), 1 - 2 * (q.x**2 + q.z**2), 2 * (q.y * q.z - q.x * q.w)],
                    [2 * (q.x * q.z - q.y * q.w), 2 * (q.y * q.z + q.x * q.w), 1 - 2 * (q.x**2 + q.y**2)]])
    assert np.allclose(rot @ [0, 1, 0], [0, 0, 1]) and np.allclose(rot @ [1, 0, 0], [1, 0, 0])
    assert (tf.translation.x, tf.translation.y, tf.translation.z) == (0, 0, 0)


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


def test_the_3d_pose_views_are_its_joints_in_the_world_and_none_of_its_truth():
    header = Header(seq=4, stamp_ns=7_000_000_001)
    members = [MemberPose3d(name="torso", direction=(0.0, 1.0, 0.0), conf=0.75, joint=(0.1, 0.9, -0.2),
                            end=(0.1, 1.45, -0.2), views=2),
               MemberPose3d(name="head", direction=None, conf=0.0)]
    pose = BodyPose3d(header=header, root=(0.1, 0.9, -0.2), members=members)
    by_topic = {v.topic: v for v in views("/body/pose3d", pose)}
    assert set(by_topic) == {"/foxglove/body/pose3d/scene", "/foxglove/body/pose3d/tf",
                             "/foxglove/body/pose3d/directions"}
    scene = SceneUpdate.FromString(by_topic["/foxglove/body/pose3d/scene"].data)
    assert ns(scene.entities[0].timestamp) == 7_000_000_001
    (entity,) = scene.entities
    assert entity.frame_id == WORLD_FRAME
    assert [(p.x, p.y, p.z) for p in entity.lines[0].points] == [(0.1, 0.9, -0.2), (0.1, 1.45, -0.2)]
    check_world_tf(FrameTransform.FromString(by_topic["/foxglove/body/pose3d/tf"].data))
    assert json.loads(by_topic["/foxglove/body/pose3d/directions"].data) == {
        "root_x": 0.1, "root_y": 0.9, "root_z": -0.2, "dx_torso": 0.0, "dy_torso": 1.0, "dz_torso": 0.0,
        "conf_torso": 0.75, "dx_head": None, "dy_head": None, "dz_head": None, "conf_head": 0.0}
    assert views("/cam0/camera/truth3d", GroundTruth3d(header=header, root=None, members=members)) == []


def test_the_bridge_serves_each_camera_of_a_rig_and_the_3d_pose():
    ins, outs = FoxgloveBridge.ports(FoxgloveParams(port=0, views=["cam0", "cam1"]))
    assert outs == {} and {p.topic for p in ins.values()} == {
        f"/{v}{t}" for v in ("cam0", "cam1") for t in ("/camera/image", "/segment/labels", "/markers", "/body/pose")
    } | {"/body/pose3d", "/stats"}
    ins, _ = FoxgloveBridge.ports(FoxgloveParams(port=0))
    assert {p.topic for p in ins.values()} >= {"/camera/image", "/body/pose", "/body/pose3d", "/stats"}


def panel_refs(layout: dict) -> list[tuple[str, str, str, str | None]]:
    """(panel, what it expects: image | annotations | scene | plot, topic, field) of every topic a panel names."""
    refs: list[tuple[str, str, str, str | None]] = []
    for pid, cfg in layout["configById"].items():
        kind = pid.split("!")[0]
        if kind == "Image":
            refs.append((pid, "image", cfg["imageMode"]["imageTopic"], None))
            refs += [(pid, "annotations", t, None) for t in cfg["imageMode"].get("annotations", {})]
        elif kind == "3D":
            refs += [(pid, "scene", t, None) for t in cfg["topics"]]
        elif kind == "Plot":
            for path in cfg["paths"]:
                topic, field = path["value"].split(".", 1)
                refs.append((pid, "plot", topic, field))
        else:
            pytest.fail(f"{pid}: a panel type the layouts do not use")
    return refs


@pytest.mark.parametrize("name", LAYOUTS)
def test_each_layout_is_one_foxglove_imports(name):
    """Foxglove's layout JSON (what its Layouts > Import from file takes, and its export writes): panels by id
    `Type!id` in configById, every one placed once in the mosaic tree `layout`, titles under its own key."""
    layout = json.loads(LAYOUTS[name].read_text())
    assert set(layout) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}

    def leaves(node) -> list[str]:
        if isinstance(node, str):
            return [node]
        assert node["direction"] in ("row", "column") and 0 < node.get("splitPercentage", 50) < 100
        return leaves(node["first"]) + leaves(node["second"])

    placed = leaves(layout["layout"])
    assert sorted(placed) == sorted(layout["configById"]) and len(set(placed)) == len(placed)
    for pid, cfg in layout["configById"].items():
        assert re.fullmatch(r"(Image|3D|Plot)![A-Za-z0-9]+", pid) and cfg.get("foxglovePanelTitle"), pid
        if pid.startswith("Plot!"):
            assert cfg["xAxisVal"] == "timestamp" and all(p["timestampMethod"] == "receiveTime" for p in cfg["paths"])
    assert {kind for _, kind, _, _ in panel_refs(layout)} == {"image", "annotations", "scene", "plot"}


def check_layout_against_log(layout: dict, log) -> None:
    """Every topic a panel of `layout` names is in the log, in a schema that panel shows; each plotted field is
    a property of its channel's JSON schema and a number in its messages; the 3-D panel's display frame is one
    the log's scenes or transforms name."""
    channels: dict[str, tuple[str, dict]] = {}
    numbers: dict[str, set[str]] = {}
    frames: set[str] = set()
    with open(log, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            props = json.loads(schema.data).get("properties", {}) if schema.encoding == "jsonschema" else {}
            channels[channel.topic] = (schema.name, props)
            if schema.name.startswith("easymocap.view."):
                numbers.setdefault(channel.topic, set()).update(
                    k for k, v in json.loads(message.data).items() if isinstance(v, int | float))
            elif schema.name == "foxglove.SceneUpdate":
                frames.update(e.frame_id for e in SceneUpdate.FromString(message.data).entities)
            elif schema.name == "foxglove.FrameTransform":
                frames.add(FrameTransform.FromString(message.data).parent_frame_id)
    shows = {"image": {"foxglove.RawImage", "foxglove.CompressedImage"}, "annotations": {"foxglove.ImageAnnotations"},
             "scene": {"foxglove.SceneUpdate"}}
    for pid, kind, topic, field in panel_refs(layout):
        assert topic in channels, f"{pid}: {topic} is not in the log"
        schema_name, props = channels[topic]
        if kind == "plot":
            assert field in props and field in numbers.get(topic, set()), f"{pid}: {topic}.{field}"
        else:
            assert schema_name in shows[kind], f"{pid}: {topic} is {schema_name}"
    for pid, cfg in layout["configById"].items():
        if pid.startswith("3D!"):
            assert cfg["followTf"] in frames, (pid, cfg["followTf"], frames)


def live_run(out, launch_file: str, args: list[str], wanted: set[str]):
    """Run a launch file live with the bridge on a free port and a client subscribed to `wanted` until the graph
    ends (the bridge's server closes: not a fixed time, which a loaded machine's slow start eats into): what the
    client got, the server's name, and the launcher's output. The bridge at nice 10, not SCHED_IDLE: on a machine
    busy with other work (the suite's neighbours) an idle bridge gets no CPU at all and the client nothing, and
    what is checked here is what it serves, not its priority."""
    proc = subprocess.Popen([sys.executable, "-m", "launch", launch_file, f"out:={out}", "realtime:=true",
                             "record:=true", "foxglove:=0", "foxglove_idle:=false", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    got, name = [], None
    try:
        deadline, url = time.monotonic() + 60, None
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line, "the launcher ended before the bridge said where it listens"
            found = re.search(r"foxglove bridge on (ws://127\.0\.0\.1:\d+)", line)
            url = found and found.group(1)
        assert url, "no bridge address within 60 s"
        client = FoxgloveClient(url, wanted)
        got = list(client.messages(seconds=120))
        name = client.server_info.get("name")
        client.close()
        text, _ = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, text[-3000:]
    return got, name


@pytest.fixture(scope="module")
def one_camera_live(tmp_path_factory):
    """full_body.yaml live (render on: its stats plots), recorded, a client on the image and pose channels."""
    out = tmp_path_factory.mktemp("live")
    wanted = {"/foxglove/camera/image", "/foxglove/body/pose/scene", "/foxglove/body/pose/annotations", "/body/pose"}
    got, name = live_run(out, "full_body.yaml", ["frames:=150"], wanted)
    return out, got, name, wanted


@pytest.fixture(scope="module")
def two_cameras_live(tmp_path_factory):
    """two_cameras.yaml live, recorded, a client on the 3-D pose's channels."""
    out = tmp_path_factory.mktemp("live3d")
    wanted = {"/foxglove/body/pose3d/scene", "/foxglove/body/pose3d/tf", "/body/pose3d"}
    got, _ = live_run(out, "two_cameras.yaml", ["frames:=120", "render:=false", "evaluate:=false"], wanted)
    return out, got


@pytest.mark.slow
def test_the_layout_panels_name_topics_of_a_recorded_log(one_camera_live, two_cameras_live):
    check_layout_against_log(json.loads(LAYOUTS["one camera"].read_text()), one_camera_live[0] / "session.mcap")
    check_layout_against_log(json.loads(LAYOUTS["two cameras"].read_text()), two_cameras_live[0] / "session.mcap")


@pytest.mark.slow
def test_the_3d_pose_in_the_log_is_its_joints_in_the_world(two_cameras_live):
    out, _ = two_cameras_live
    poses = {m.message.header.stamp_ns: m.message for m in read_log(out / "session.mcap") if m.topic == "/body/pose3d"}
    seen = {"scene": 0, "tf": 0}
    with open(out / "session.mcap", "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages(
                topics=["/foxglove/body/pose3d/scene", "/foxglove/body/pose3d/tf"]):
            assert channel.metadata["view_of"] == "/body/pose3d"
            view = DECODERS[schema.name].FromString(message.data)
            if schema.name == "foxglove.SceneUpdate":
                check_scene3d(view, poses[message.log_time])
                seen["scene"] += 1
            else:
                check_world_tf(view)
                seen["tf"] += 1
    assert seen == {"scene": len(poses), "tf": len(poses)} and len(poses) >= 10


@pytest.mark.slow
def test_a_foxglove_client_sees_the_live_3d_pose(two_cameras_live):
    out, got = two_cameras_live
    poses = {m.message.header.stamp_ns: m.message for m in read_log(out / "session.mcap") if m.topic == "/body/pose3d"}
    checked: dict[str, int] = {}
    for r in got:
        if r.topic == "/body/pose3d":
            assert BodyPose3d.model_validate(json.loads(r.data)) == poses[r.log_time]
        elif r.topic == "/foxglove/body/pose3d/scene":
            check_scene3d(decode(r.schema_name, r.data), poses[r.log_time])
        else:
            check_world_tf(decode(r.schema_name, r.data))
        checked[r.topic] = checked.get(r.topic, 0) + 1
    assert set(checked) == {"/foxglove/body/pose3d/scene", "/foxglove/body/pose3d/tf", "/body/pose3d"}, checked
    # live, `latest`: how many reach a client that joins mid-run depends on the machine's load (1 under a load
    # of 6, the graph itself publishing a third of the frames, as before), not on the bridge
    assert min(checked.values()) >= 1, checked


@pytest.mark.slow
def test_a_foxglove_client_sees_the_live_graph(one_camera_live):
    """A client of the Foxglove protocol joins a live graph on 127.0.0.1, subscribes to the image and pose
    channels, and what it decodes is what the graph produced (the same run's log); the bridge read the inputs
    nobody watched (labels, markers) only to advertise their channels."""
    out, got, name, wanted = one_camera_live
    assert name == "easymocap"
    recorded = {(m.topic, m.message.header.stamp_ns): m.message for m in read_log(out / "session.mcap")}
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
    # live, `latest`: how many reach the client depends on the machine's load (5 under a load of 10), not on the
    # bridge
    assert set(checked) == wanted and min(checked.values()) >= 1, checked
    bridge = [m.message for m in read_log(out / "session.mcap") if m.topic == "/stats" and m.message.node == "foxglove"]
    last = max(bridge, key=lambda m: m.handled).inputs
    # the watched input is delivered (read or, live, dropped for a newer one: under load it reads 7 of 27), the
    # unwatched ones only until their channels are advertised
    image = last["image"]
    assert image.received + image.dropped >= 10 and last["labels"].received <= 5 and last["markers"].received <= 5, last
