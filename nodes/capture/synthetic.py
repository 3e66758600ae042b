"""The fake camera's drawing: an actor in dark clothes wearing the fabric markers.

Pure functions of (body, pose, realism settings, frame index): deterministic
for a given seed. Fabric colours sit well inside the `seed` filter ranges
(their seed-HSV: hue at least 10 degrees inside each range, S and V with
margin) so mild noise, lighting and colour cast never push them out.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from body.model import BodyModel, Segment, forward_kinematics
from nodes.capture.motions import Pose

# BGR fabric colours; seed-HSV in the comment
FABRIC_BGR: dict[str, tuple[int, int, int]] = {
    "blue": (195, 210, 30),   # H 175 S 218 V 210 (filter 150-200)
    "red": (30, 46, 220),     # H 5   S 220 V 220 (filter 358-15)
    "pink": (100, 44, 150),   # H 328 S 180 V 150 (filter 300-357, V <= 200)
    "yellow": (39, 175, 220), # H 45  S 209 V 220 (filter 20-60)
    "green": (39, 180, 62),   # H 110 S 199 V 180 (filter 60-150)
}
CLOTH_BGR = (48, 40, 38)
SKIN_BGR = (150, 180, 215)
BACKGROUND_BGR = (112, 112, 112)


class Realism(BaseModel):
    """Each knob off (0) by default; the `hard` preset turns them all on."""

    model_config = ConfigDict(extra="forbid")
    noise: float = Field(0.0, ge=0, description="sensor noise sigma, grey levels")
    blur: float = Field(0.0, ge=0, description="Gaussian blur sigma, pixels")
    lighting: float = Field(0.0, ge=0, le=0.5, description="brightness swing over time (fraction)")
    cast: float = Field(0.0, ge=0, le=0.3, description="colour cast strength (fraction per channel)")
    background: str = Field("plain", description="plain, clutter, or an image file")
    texture: float = Field(0.0, ge=0, le=0.3, description="fabric texture contrast (fraction)")
    ragged: float = Field(0.0, ge=0, description="ragged fabric edges, pixels")
    occlusion: float = Field(0.0, ge=0, le=1, description="fraction of a marker hidden by an object, for a few frames")
    foreshorten: float = Field(0.0, ge=0, le=0.6, description="max length loss of a member turned to the camera")
    spurious: int = Field(0, ge=0, description="coloured objects in the background")


PRESETS = {
    "plain": Realism(),
    "mild": Realism(noise=2.0, blur=0.6, lighting=0.05),
    "hard": Realism(noise=6.0, blur=1.0, lighting=0.15, cast=0.06, background="clutter", texture=0.12,
                    ragged=2.0, occlusion=0.5, foreshorten=0.35, spurious=2),
}

MARKER_SPAN = (0.14, 0.86)  # the fabric covers this part of a member's length
OCCLUDED_MEMBER = "forearm_left"
OCCLUSION_FRAMES = (40, 48)  # [first, last] frame of each 90-frame cycle with the occluder in front
FORESHORTENED_MEMBER = "forearm_right"


def _background(width: int, height: int, realism: Realism, seed: int) -> np.ndarray:
    if realism.background == "plain":
        return np.full((height, width, 3), BACKGROUND_BGR, np.uint8)
    if realism.background == "clutter":
        rng = np.random.default_rng(seed + 7)
        img = np.full((height, width, 3), BACKGROUND_BGR, np.uint8)
        for _ in range(40):
            grey = int(rng.integers(60, 180))
            tint = rng.integers(-12, 12, 3)  # low saturation: no filter takes it
            colour = tuple(int(np.clip(grey + t, 0, 255)) for t in tint)
            x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
            w, h = int(rng.integers(20, 160)), int(rng.integers(20, 120))
            cv2.rectangle(img, (x, y), (x + w, y + h), colour, -1)
        return cv2.GaussianBlur(img, (0, 0), 1.5)
    picture = cv2.imread(realism.background, cv2.IMREAD_COLOR) if Path(realism.background).is_file() else None
    if picture is None:
        raise ValueError(f"background {realism.background!r}: use plain, clutter, or a readable image file")
    return cv2.resize(picture, (width, height), interpolation=cv2.INTER_AREA)


def _quad(seg: Segment, t0: float, t1: float, width: float) -> np.ndarray:
    (jx, jy), (ex, ey) = seg.joint, seg.end
    dx, dy = ex - jx, ey - jy
    n = math.hypot(dx, dy) or 1.0
    px, py = -dy / n * width / 2, dx / n * width / 2
    a = (jx + dx * t0, jy + dy * t0)
    b = (jx + dx * t1, jy + dy * t1)
    return np.array([(a[0] + px, a[1] + py), (b[0] + px, b[1] + py), (b[0] - px, b[1] - py), (a[0] - px, a[1] - py)])


def _ragged(poly: np.ndarray, amount: float, rng: np.random.Generator) -> np.ndarray:
    """Subdivide the edges and jitter the points: frayed fabric."""
    if amount <= 0:
        return poly
    pts = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        steps = max(2, int(np.linalg.norm(b - a) / 6))
        for k in range(steps):
            pts.append(a + (b - a) * k / steps + rng.normal(0, amount, 2))
    return np.array(pts)


class ActorRenderer:
    """Draws frames of the actor; `draw(pose, frame_index)` returns (BGR image, occluded members)."""

    def __init__(self, body: BodyModel, width: int = 640, height: int = 480,
                 realism: Realism | None = None, seed: int = 0) -> None:
        self.body = body
        self.width, self.height = width, height
        self.realism = realism or Realism()
        self.seed = seed
        self.scale = min(width / 640, height / 480)
        self.background = _background(width, height, self.realism, seed)
        self._spurious = self._spurious_objects()

    def _spurious_objects(self) -> list[tuple[tuple[int, int], int, tuple[int, int, int]]]:
        rng = np.random.default_rng(self.seed + 11)
        colours = [c for c in FABRIC_BGR if c != "green"]
        out = []
        for i in range(self.realism.spurious):
            side = 0.08 if i % 2 == 0 else 0.92  # near the frame edges, away from the actor
            centre = (int(self.width * side), int(self.height * rng.uniform(0.12, 0.3)))
            out.append((centre, int(9 * self.scale), FABRIC_BGR[colours[i % len(colours)]]))
        return out

    def segments(self, pose: Pose, frame: int) -> dict[str, Segment]:
        rel = {}
        for name, m in self.body.members.items():
            a = pose.abs_deg.get(name, m.angle)
            rel[name] = a if m.father is None else a - pose.abs_deg.get(m.father, 0.0)
        factor = dict(pose.length_factor)
        if self.realism.foreshorten and FORESHORTENED_MEMBER in self.body.members:
            factor[FORESHORTENED_MEMBER] = 1 - self.realism.foreshorten * (0.5 - 0.5 * math.cos(2 * math.pi * frame / 75))
        x0, y0 = self.body.position
        root = ((pose.root[0] - x0) * self.scale + self.width / 2, (pose.root[1] - y0) * self.scale + y0 * self.scale)
        return forward_kinematics(self.body, rel, root, self.scale, factor)

    def draw(self, pose: Pose, frame: int) -> tuple[np.ndarray, list[str], dict[str, Segment]]:
        r = self.realism
        rng = np.random.default_rng((self.seed, frame))
        img = self.background.copy()
        for centre, radius, colour in self._spurious:
            cv2.circle(img, centre, radius, colour, -1, cv2.LINE_AA)
        segs = self.segments(pose, frame)
        squeeze = math.cos(math.radians(pose.turn))
        order = ["thigh_left", "thigh_right", "shin_left", "shin_right", "torso", "head",
                 "upper_arm_right", "upper_arm_left", "forearm_right", "forearm_left"]
        order = [n for n in order if n in segs] + [n for n in segs if n not in order]
        for name in order:
            m = self.body.members[name]
            seg = segs[name]
            width = m.width * self.scale * (squeeze if name == "torso" else 1.0)
            if name == "head":
                cx = (seg.joint[0] + seg.end[0]) / 2
                cy = (seg.joint[1] + seg.end[1]) / 2
                cv2.ellipse(img, (int(cx), int(cy)), (int(width / 2), int(seg.length / 2)),
                            -seg.abs_deg, 0, 360, SKIN_BGR, -1, cv2.LINE_AA)
                continue
            body_poly = _quad(seg, -0.04, 1.04, width * 1.12)
            cv2.fillConvexPoly(img, np.round(body_poly * 16).astype(np.int32), CLOTH_BGR, cv2.LINE_AA, 4)
            if m.colour:
                fabric = _ragged(_quad(seg, *MARKER_SPAN, width * 0.92), r.ragged * self.scale, rng)
                self._fabric(img, fabric, FABRIC_BGR[m.colour], rng)
        occluded = []
        if r.occlusion and OCCLUDED_MEMBER in segs and OCCLUSION_FRAMES[0] <= frame % 90 <= OCCLUSION_FRAMES[1]:
            seg = segs[OCCLUDED_MEMBER]
            # a grey object in front of the outer part of the marker
            start = MARKER_SPAN[1] - r.occlusion * (MARKER_SPAN[1] - MARKER_SPAN[0]) - (0.05 if r.occlusion >= 1 else 0)
            cv2.fillConvexPoly(img, np.round(_quad(seg, start, 1.1, 60 * self.scale)).astype(np.int32), (90, 96, 100))
            occluded.append(OCCLUDED_MEMBER)
        img = self._camera(img, frame, rng)
        return img, occluded, segs

    def _fabric(self, img: np.ndarray, poly: np.ndarray, bgr: tuple[int, int, int], rng: np.random.Generator) -> None:
        pts = np.round(poly * 16).astype(np.int32)
        if self.realism.texture <= 0:
            cv2.fillPoly(img, [pts], bgr, cv2.LINE_AA, 4)
            return
        x, y, w, h = cv2.boundingRect(np.round(poly).astype(np.int32))
        x, y = max(x, 0), max(y, 0)
        w, h = min(w, img.shape[1] - x), min(h, img.shape[0] - y)
        if w <= 0 or h <= 0:
            return
        mask = np.zeros(img.shape[:2], np.uint8)
        cv2.fillPoly(mask, [pts], 255, cv2.LINE_AA, 4)
        weave = 1 + self.realism.texture * np.sin(np.arange(w)[None, :] * 1.3 + np.arange(h)[:, None] * 0.9)
        weave = weave * (1 + rng.normal(0, self.realism.texture / 3, (h, w)))
        patch = np.clip(np.array(bgr, np.float32)[None, None, :] * weave[..., None], 0, 255)
        alpha = mask[y:y + h, x:x + w, None].astype(np.float32) / 255
        roi = img[y:y + h, x:x + w].astype(np.float32)
        img[y:y + h, x:x + w] = (roi * (1 - alpha) + patch * alpha).astype(np.uint8)

    def _camera(self, img: np.ndarray, frame: int, rng: np.random.Generator) -> np.ndarray:
        r = self.realism
        if r.blur:
            img = cv2.GaussianBlur(img, (0, 0), r.blur * self.scale)
        if r.lighting or r.cast or r.noise:
            gain = 1 + r.lighting * math.sin(2 * math.pi * frame / 120)
            cast = np.array([1 - r.cast, 1.0, 1 + r.cast * 0.5], np.float32) if r.cast else np.ones(3, np.float32)
            out = img.astype(np.float32) * (gain * cast)
            if r.noise:
                out += rng.normal(0, r.noise, img.shape).astype(np.float32)
            img = np.clip(out, 0, 255).astype(np.uint8)
        return img
