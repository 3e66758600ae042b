"""Our messages in Foxglove's well-known schemas: what Foxglove shows with no custom work.

The recorder writes these views beside our own channels (which replay reads, and which stay the truth), and
the live bridge (`nodes/foxglove`) serves the same views, so a log and a running graph look alike:

| view topic | schema | from |
|---|---|---|
| `/foxglove/camera/image` | `foxglove.CompressedImage` (JPEG q 90), or `foxglove.RawImage` (`image="raw"`) | `Image` |
| `/foxglove/segment/labels` | `foxglove.CompressedImage`: palette PNG, labels in their markers' colours | `LabelImage` |
| `/foxglove/markers` | `foxglove.ImageAnnotations`: each oriented box a closed line in its colour | `MarkerSet` |
| `/foxglove/body/pose/annotations` | `foxglove.ImageAnnotations`: members (brighter = surer), joints as dots | `BodyPose` |
| `/foxglove/body/pose/scene` | `foxglove.SceneUpdate`: the same stick figure in 3-D (`scene_point`) | `BodyPose` |
| `/foxglove/body/pose/angles` | JSON: `abs_<m>`, `rel_<m>`, `conf_<m>` (motion.csv's columns) for the plot panel | `BodyPose` |
| `/foxglove/body/pose3d/scene` | `foxglove.SceneUpdate`: the 3-D stick figure, frame `world`, metres | `BodyPose3d` |
| `/foxglove/body/pose3d/tf` | `foxglove.FrameTransform`: `world` (Y up) in `world_z_up` (Z up) | `BodyPose3d` |
| `/foxglove/body/pose3d/directions` | JSON: `root_<x,y,z>`, `d<x,y,z>_<m>`, `conf_<m>` (motion3d.csv's) | `BodyPose3d` |
| `/foxglove/stats/<node>` | JSON: rate, latency p50/p99, CPU per message, drops, memory | `NodeStats` |

View topics are `/foxglove` + the source topic (so `/cam1/camera/image` gives `/foxglove/cam1/camera/image`).
JPEG by default because a lossless copy is as big as the frame: 921 KB for a VGA frame where our own
channel's zstd takes 12 KB of the fake camera's frame (a real room's: 800 KB); JPEG costs 1.4 ms and 15-60 KB.
The PNG is written here (palette + one zlib pass at level 1: 0.8 ms a VGA label image) since OpenCV writes no
palette PNGs and colouring first, then PNG, took 17 ms. The ground truth gets no views (the evaluator's).

The 3-D figure's points are the pose's joints as they are, in our world frame (Y up); Foxglove's 3-D panel has Z
up, so each pose comes with the transform that stands `world` up in `world_z_up` (a quarter turn about X), the
frame the layout's 3-D panel displays (launch/foxglove_layout_3d.json).
"""

from __future__ import annotations

import functools
import json
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from foxglove import Schema
from foxglove import messages as fm

from body.model import DISPLAY_BGR
from messages.schemas import (
    BodyPose,
    BodyPose3d,
    GroundTruth,
    GroundTruth3d,
    Image,
    LabelImage,
    MarkerSet,
    Message,
    NodeStats,
)

PREFIX = "/foxglove"
SCENE_M_PER_PX = 0.005  # the 3-D figure's scale: the fake camera's 1.75 m actor (about 350 px) near life-size
SCENE_FRAME = "image"  # the 3-D view's frame: the image's top-left corner, X right, Z up, Y into the picture
WORLD_FRAME = "world"  # the 3-D pose's frame (DESIGN.md): metres, Y up, X right from the first camera, Z towards it
WORLD_Z_UP = "world_z_up"  # the same origin and scale with Z up: what Foxglove's 3-D panel expects
JPEG_QUALITY = 90
ImageFormat = Literal["jpeg", "raw"]
_UNSEEN_BGR = (255, 255, 255)


@dataclass(frozen=True)
class View:
    """One message of a Foxglove channel: `data` encoded as `encoding` with `schema`."""

    topic: str
    schema: Schema
    encoding: str  # "protobuf" or "json"
    data: bytes


def view_topic(topic: str, suffix: str = "") -> str:
    return f"{PREFIX}{topic}{suffix}"


def views(topic: str, msg: Message, image: ImageFormat = "jpeg",
          wanted: Callable[[str], bool] = lambda _: True) -> list[View]:
    """The Foxglove views of one message of ours (none for a type Foxglove has no better view of); only
    those whose topic is `wanted` are built (the live bridge encodes no JPEG that nobody watches)."""
    if isinstance(msg, NodeStats):
        to = view_topic(f"/stats/{msg.node}")
        return [stats_view(to, msg)] if wanted(to) else []
    out = []
    for suffix, build in _builders(type(msg)):
        to = view_topic(topic, suffix)
        if wanted(to):
            out.append(image_view(to, msg, image) if build is image_view else build(to, msg))
    return out


def view_topics(topic: str, cls: type[Message]) -> list[str]:
    """The view topics a message of type `cls` on `topic` gets (NodeStats': one per node, known from the message)."""
    return [view_topic(topic, suffix) for suffix, _ in _builders(cls)]


def _builders(cls: type[Message]) -> list[tuple[str, Callable[..., View]]]:
    """(topic suffix, builder) of each view of a message type; the ground truths get none (the evaluator's)."""
    if issubclass(cls, (GroundTruth, GroundTruth3d)):
        return []
    if issubclass(cls, Image):
        return [("", image_view)]
    if issubclass(cls, LabelImage):
        return [("", labels_view)]
    if issubclass(cls, MarkerSet):
        return [("", markers_view)]
    if issubclass(cls, BodyPose):
        return [("/annotations", skeleton_view), ("/scene", scene_view), ("/angles", angles_view)]
    if issubclass(cls, BodyPose3d):
        return [("/scene", scene3d_view), ("/tf", world_tf_view), ("/directions", directions_view)]
    return []


def own_json(topic: str, msg: Message) -> View | None:
    """A message of ours without arrays as the JSON channel the recorder writes (raw-message panels read it)."""
    if msg.array_fields():
        return None
    return View(topic, _own_schema(type(msg)), "json", msg.model_dump_json().encode())


@functools.cache
def _own_schema(cls: type[Message]) -> Schema:
    return Schema(name=f"easymocap.{cls.__name__}", encoding="jsonschema",
                  data=json.dumps(cls.model_json_schema()).encode())


# -- images ------------------------------------------------------------------------------
def _stamp(msg: Message) -> fm.Timestamp:
    return fm.Timestamp(msg.header.stamp_ns // 1_000_000_000, msg.header.stamp_ns % 1_000_000_000)


def image_view(to: str, msg: Image, image: ImageFormat = "jpeg") -> View:
    frame = msg.data
    if image == "raw":
        return View(to, fm.RawImage.get_schema(), "protobuf", raw_image(msg))
    bgr = frame if msg.encoding == "bgr8" else cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)
    ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError(f"{to}: JPEG encoding failed for a {frame.shape} frame")
    out = fm.CompressedImage(timestamp=_stamp(msg), frame_id=msg.header.frame_id, data=jpeg.tobytes(), format="jpeg")
    return View(to, fm.CompressedImage.get_schema(), "protobuf", out.encode())


def _varint(n: int) -> bytes:
    out = bytearray()
    while n > 0x7F:
        out.append(n & 0x7F | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


_RAW_DATA_TAG = b"\x32"  # foxglove.RawImage's field 6 (data), length-delimited


def raw_image(msg: Image) -> bytes:
    """A `foxglove.RawImage` of the frame, its pixels copied once: the small fields encoded by the schema's
    own class, then the data field appended (a protobuf message may carry its fields in any order), where
    building it with `data=` copied the 921 KB twice more (0.13 -> 0.04 ms a VGA frame, 1 ms under load)."""
    frame = np.ascontiguousarray(msg.data)
    h, w = frame.shape[:2]
    head = fm.RawImage(timestamp=_stamp(msg), frame_id=msg.header.frame_id, width=w, height=h,
                       encoding=msg.encoding, step=frame.strides[0]).encode()
    return b"".join((head, _RAW_DATA_TAG, _varint(frame.nbytes), frame.data))


def label_palette(colours: list[str]) -> np.ndarray:
    """RGB per label value: 0 black, label i the display colour of colours[i-1]."""
    pal = np.zeros((len(colours) + 1, 3), np.uint8)
    for i, c in enumerate(colours, start=1):
        pal[i] = DISPLAY_BGR.get(c, _UNSEEN_BGR)[::-1]
    return pal


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def indexed_png(labels: np.ndarray, palette_rgb: np.ndarray) -> bytes:
    """An 8-bit palette PNG of a label image (every row filter 0: the labels themselves)."""
    h, w = labels.shape
    if labels.size and int(labels.max()) >= len(palette_rgb):
        raise ValueError(f"label {int(labels.max())} has no palette entry ({len(palette_rgb)} entries)")
    rows = np.zeros((h, w + 1), np.uint8)
    rows[:, 1:] = labels
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 3, 0, 0, 0))
            + _png_chunk(b"PLTE", palette_rgb.tobytes()) + _png_chunk(b"IDAT", zlib.compress(rows.data, 1))
            + _png_chunk(b"IEND", b""))


def labels_view(to: str, msg: LabelImage) -> View:
    png = indexed_png(msg.data, label_palette(msg.colours))
    out = fm.CompressedImage(timestamp=_stamp(msg), frame_id=msg.header.frame_id, data=png, format="png")
    return View(to, fm.CompressedImage.get_schema(), "protobuf", out.encode())


# -- annotations over the image ------------------------------------------------------------
def _colour(bgr: tuple[int, int, int], alpha: float = 1.0) -> fm.Color:
    return fm.Color(r=bgr[2] / 255, g=bgr[1] / 255, b=bgr[0] / 255, a=alpha)


def box_corners(box) -> np.ndarray:
    """The oriented box's four corners, as overlay.mp4 draws them (OpenCV's minAreaRect convention)."""
    return cv2.boxPoints((box.center, box.size, box.angle_deg))


def markers_view(to: str, msg: MarkerSet) -> View:
    stamp = _stamp(msg)
    points = [fm.PointsAnnotation(timestamp=stamp, type=fm.PointsAnnotationType.LineLoop, thickness=2.0,
                                  outline_color=_colour(DISPLAY_BGR.get(b.colour, _UNSEEN_BGR)),
                                  points=[fm.Point2(x=float(x), y=float(y)) for x, y in box_corners(b)])
              for b in msg.boxes]
    return View(to, fm.ImageAnnotations.get_schema(), "protobuf",
                fm.ImageAnnotations(points=points).encode())


def _limbs(msg: BodyPose) -> list:
    return [m for m in msg.members if m.joint is not None and m.end is not None]


def _conf_grey(conf: float) -> tuple[int, int, int]:
    shade = int(80 + 175 * conf)  # overlay.mp4's shading: a sure member bright, an unsure one dim
    return (shade, shade, shade)


def skeleton_view(to: str, msg: BodyPose) -> View:
    stamp, limbs = _stamp(msg), _limbs(msg)
    line_colours = [c for m in limbs for c in (_colour(_conf_grey(m.conf)),) * 2]
    lines = fm.PointsAnnotation(timestamp=stamp, type=fm.PointsAnnotationType.LineList, thickness=3.0,
                                points=[fm.Point2(x=p[0], y=p[1]) for m in limbs for p in (m.joint, m.end)],
                                outline_color=_colour((200, 200, 200)), outline_colors=line_colours)
    joints = fm.PointsAnnotation(timestamp=stamp, type=fm.PointsAnnotationType.Points, thickness=8.0,
                                 points=[fm.Point2(x=m.joint[0], y=m.joint[1]) for m in limbs],
                                 outline_color=_colour((40, 40, 255)))
    return View(to, fm.ImageAnnotations.get_schema(), "protobuf",
                fm.ImageAnnotations(points=[lines, joints]).encode())


# -- the 3-D stick figure -----------------------------------------------------------------
def scene_point(xy: tuple[float, float]) -> tuple[float, float, float]:
    """An image point in the 3-D view: metres, X right, Z up (the image's y runs down), in the image plane."""
    return (xy[0] * SCENE_M_PER_PX, 0.0, -xy[1] * SCENE_M_PER_PX)


_IDENTITY = fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=0.0), orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def scene_view(to: str, msg: BodyPose) -> View:
    limbs = _limbs(msg)
    pts = [fm.Point3(x=x, y=y, z=z) for m in limbs for (x, y, z) in (scene_point(m.joint), scene_point(m.end))]
    colours = [c for m in limbs for c in (_colour(_conf_grey(m.conf)),) * 2]
    line = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, pose=_IDENTITY, thickness=0.04,
                            points=pts, color=_colour((200, 200, 200)), colors=colours)
    entity = fm.SceneEntity(timestamp=_stamp(msg), frame_id=SCENE_FRAME, id="skeleton", frame_locked=True,
                            lines=[line])  # no lifetime: it stays until the next pose replaces it
    return View(to, fm.SceneUpdate.get_schema(), "protobuf",
                fm.SceneUpdate(entities=[entity]).encode())


# -- the 3-D pose (two or more cameras) ----------------------------------------------------
_Y_UP_TO_Z_UP = fm.Quaternion(x=float(np.sqrt(0.5)), y=0.0, z=0.0, w=float(np.sqrt(0.5)))  # +90 deg about X: Y -> Z


def _limbs3d(msg: BodyPose3d) -> list:
    return [m for m in msg.members if m.joint is not None and m.end is not None]


def scene3d_view(to: str, msg: BodyPose3d) -> View:
    """The stick figure of the 3-D pose: a line from each member's joint to its free end, world metres."""
    limbs = _limbs3d(msg)
    pts = [fm.Point3(x=p[0], y=p[1], z=p[2]) for m in limbs for p in (m.joint, m.end)]
    colours = [c for m in limbs for c in (_colour(_conf_grey(m.conf)),) * 2]
    line = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, pose=_IDENTITY, thickness=0.03,
                            points=pts, color=_colour((200, 200, 200)), colors=colours)
    entity = fm.SceneEntity(timestamp=_stamp(msg), frame_id=WORLD_FRAME, id="skeleton3d", frame_locked=True,
                            lines=[line])
    return View(to, fm.SceneUpdate.get_schema(), "protobuf", fm.SceneUpdate(entities=[entity]).encode())


def world_tf_view(to: str, msg: BodyPose3d) -> View:
    """Our world (Y up) within a Z-up frame of the same origin, at the pose's stamp (a client that joins late
    gets it with the next pose)."""
    tf = fm.FrameTransform(timestamp=_stamp(msg), parent_frame_id=WORLD_Z_UP, child_frame_id=WORLD_FRAME,
                           translation=fm.Vector3(x=0.0, y=0.0, z=0.0), rotation=_Y_UP_TO_Z_UP)
    return View(to, fm.FrameTransform.get_schema(), "protobuf", tf.encode())


def directions_view(to: str, msg: BodyPose3d) -> View:
    root = msg.root or (None, None, None)
    values: dict[str, float | int | str | None] = {f"root_{a}": _finite(v) for a, v in zip("xyz", root, strict=True)}
    for m in msg.members:
        d = m.direction or (None, None, None)
        values |= {f"d{a}_{m.name}": _finite(v) for a, v in zip("xyz", d, strict=True)}
        values[f"conf_{m.name}"] = m.conf
    return _json_view(to, "easymocap.view.Directions3d", values)


# -- scalars for the plot panel --------------------------------------------------------------
def _json_view(topic: str, name: str, values: dict[str, float | int | str | None]) -> View:
    kinds = {k: (["string"] if isinstance(v, str) else ["number", "null"]) for k, v in values.items()}
    schema = {"title": name, "type": "object", "properties": {k: {"type": t} for k, t in kinds.items()}}
    return View(topic, Schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode()), "json",
                json.dumps(values, allow_nan=False).encode())


def _finite(v: float | None) -> float | None:
    return v if v is not None and np.isfinite(v) else None


def angles_view(to: str, msg: BodyPose) -> View:
    values: dict[str, float | int | str | None] = {}
    for m in msg.members:
        values |= {f"abs_{m.name}": _finite(m.abs_deg), f"rel_{m.name}": _finite(m.rel_deg), f"conf_{m.name}": m.conf}
    return _json_view(to, "easymocap.view.Angles", values)


def stats_view(to: str, msg: NodeStats) -> View:
    values: dict[str, float | int | str | None] = {
        "rate_hz": _finite(msg.rate_hz), "latency_ms_p50": _finite(msg.latency_ms_p50),
        "latency_ms_p99": _finite(msg.latency_ms_p99), "cpu_ms_per_msg": _finite(msg.cpu_ms_per_msg),
        "handled": msg.handled, "dropped": sum(i.dropped for i in msg.inputs.values()), "pss_mb": _finite(msg.pss_mb)}
    return _json_view(to, "easymocap.view.NodeStats", values)
