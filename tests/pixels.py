"""Where a rendered character's members are: points along a direction or a solved member, and whether the
character covers them. Shared by the renderer's tests and the end-to-end ones (render.mp4)."""

from __future__ import annotations

import math

import numpy as np

from body.model import BodyModel, relative_from_absolute
from messages import BodyPose, Header, MemberPose

Point = tuple[float, float]


def along(start: Point, abs_deg: float, d0: float, d1: float, step: float = 3.0) -> list[Point]:
    """Image points from `d0` to `d1` pixels from `start` in the direction `abs_deg` (DESIGN.md: 0 = up,
    90 = the image's left; dx, dy = -sin, -cos)."""
    dx, dy = -math.sin(math.radians(abs_deg)), -math.cos(math.radians(abs_deg))
    return [(start[0] + d * dx, start[1] + d * dy) for d in np.arange(d0, d1, step)]


def on_member(pose: BodyPose, names: list[str], lo: float = 0.3, hi: float = 0.9, step: float = 3.0) -> list[Point]:
    """Points on the solved members' centre lines, from `lo` to `hi` of the way from joint to end."""
    points = []
    for m in pose.members:
        if m.name in names and m.joint is not None and m.end is not None:
            length = math.dist(m.joint, m.end)
            for f in np.arange(lo, hi, step / max(length, 1.0)):
                points.append((m.joint[0] + f * (m.end[0] - m.joint[0]), m.joint[1] + f * (m.end[1] - m.joint[1])))
    return points


def _to_segment(p: Point, a: Point, b: Point) -> float:
    ax, ay, bx, by = *a, *b
    vx, vy = bx - ax, by - ay
    t = max(0.0, min(1.0, ((p[0] - ax) * vx + (p[1] - ay) * vy) / max(vx * vx + vy * vy, 1e-9)))
    return math.hypot(p[0] - ax - t * vx, p[1] - ay - t * vy)


def clear_of(points: list[Point], pose: BodyPose, body: BodyModel, margin: float = 14.0) -> list[Point]:
    """The points no member of `pose` can cover: farther from each member's centre line than half its
    width (scaled like the pose's torso) plus `margin`, and farther from each joint than that too."""
    torso = next(m for m in pose.members if m.name == body.root)
    scale = math.dist(torso.joint, torso.end) / body.members[body.root].length
    keep = []
    for p in points:
        if all(_to_segment(p, m.joint, m.end) > body.members[m.name].width * scale / 2 + margin
               for m in pose.members if m.joint is not None and m.end is not None):
            keep.append(p)
    return keep


def drawn(image: np.ndarray, points: list[Point], background_bgr) -> float:
    """Share of `points` where the image is not the background colour (a video's compression included)."""
    assert points, "no points to look at"
    h, w = image.shape[:2]
    bg = np.asarray(background_bgr, int)
    hits = [np.abs(image[round(y), round(x)].astype(int) - bg).sum() > 40
            for x, y in points if 0 <= round(x) < w and 0 <= round(y) < h]
    assert len(hits) == len(points), "points outside the image"
    return float(np.mean(hits))


def pose_message(body: BodyModel, segments: dict, seq: int = 0) -> BodyPose:
    """A `/body/pose` message of members at these forward-kinematics segments, as the skeleton node sends."""
    rel = relative_from_absolute(body, {n: s.abs_deg for n, s in segments.items()})
    return BodyPose(header=Header(seq=seq, stamp_ns=0), root=segments[body.root].joint, members=[
        MemberPose(name=n, abs_deg=s.abs_deg, rel_deg=rel[n], conf=1.0, joint=s.joint, end=s.end)
        for n, s in segments.items()])
