"""The fake camera's drawing: an actor in dark clothes wearing the fabric markers.

Deterministic for a given seed: a pure function of (body, pose, realism
settings, frame index), except that motion blur and auto-exposure look at the
previous frame when frames come in order (as the fake camera draws them). The
`seed` fabric colours sit well inside the `seed` filter ranges (their seed-HSV:
hue at least 10 degrees inside each range, S and V with margin) so mild noise,
lighting and colour cast never push them out; the `room` preset's knobs
(scene.py: photographs, marker-coloured things, shop fabric shades, room light,
motion blur, webcam noise and JPEG) make pictures as hard as a user's room.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from body.model import COLOURS, MARKER_SPAN, MARKER_WIDTH, BodyModel, Segment, forward_kinematics, wrap
from nodes.capture import scene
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
    """Each knob off (0) by default; `hard` turns the first ten on, `room` most of them."""

    model_config = ConfigDict(extra="forbid")
    noise: float = Field(0.0, ge=0, description="sensor noise sigma, grey levels")
    blur: float = Field(0.0, ge=0, description="Gaussian blur sigma, pixels")
    lighting: float = Field(0.0, ge=0, le=0.5, description="brightness swing over time (fraction)")
    cast: float = Field(0.0, ge=0, le=0.3, description="colour cast strength (fraction per channel)")
    background: str = Field("plain", description="plain, clutter, photo:NAME (scikit-image's photos; photo:any "
                            "picks a room photo per seed), or an image file")
    texture: float = Field(0.0, ge=0, le=0.3, description="fabric texture contrast (fraction)")
    ragged: float = Field(0.0, ge=0, description="ragged fabric edges, pixels")
    occlusion: float = Field(0.0, ge=0, le=1, description="fraction of a marker hidden by an object, for a few frames")
    foreshorten: float = Field(0.0, ge=0, le=0.6, description="max length loss of a member turned to the camera")
    spurious: int = Field(0, ge=0, description="coloured objects in the background")
    fabrics: Literal["seed", "shop"] = Field("seed", description="fabric shades: seed (inside the seed filters) or "
                                             "shop (per seed, one of what shops sell under each colour's name)")
    folds: float = Field(0.0, ge=0, le=1, description="fabric folds, limb shading and sheen strength")
    distractors: int = Field(0, ge=0, le=40, description="still marker-coloured things in the room (poster, sofa, "
                             "mug, golden fringe, plant, flag, books, cushion)")
    moving: int = Field(0, ge=0, le=10, description="moving marker-coloured things behind the actor (passer-by, "
                        "bouncing ball, swinging lamp)")
    light: float = Field(0.0, ge=0, le=1, description="room light strength: uneven (window, gradient, vignette), "
                         "drifting brightness and white balance, mains flicker, webcam auto-exposure")
    motion_blur: float = Field(0.0, ge=0, le=1, description="shutter share of the frame time (moving members smear)")
    sensor_noise: float = Field(0.0, ge=0, le=20, description="webcam luma+chroma noise sigma at mid grey, grey "
                                "levels (stronger in the dark and with auto-exposure gain)")
    jpeg: int = Field(0, ge=0, le=100, description="JPEG round trip per frame (an MJPG webcam, 4:2:0): quality, "
                      "0 = off")


PRESETS = {
    "plain": Realism(),
    "mild": Realism(noise=2.0, blur=0.6, lighting=0.05),
    # a studio: grey clutter (no filter takes it), texture, ragged fabric, a hidden forearm, foreshortening
    "studio": Realism(noise=6.0, blur=1.0, lighting=0.15, cast=0.06, background="clutter", texture=0.12,
                      ragged=2.0, occlusion=0.5, foreshorten=0.35, spurious=2),
    # a user's room: a photo behind, marker-coloured things still and moving, shop fabrics, room light, webcam
    "hard": Realism(blur=0.7, background="photo:any", texture=0.1, ragged=1.5, occlusion=0.5, foreshorten=0.35,
                    fabrics="shop", folds=0.5, distractors=6, moving=2, light=0.5, motion_blur=0.5,
                    sensor_noise=3.0, jpeg=70),
}

OCCLUDED_MEMBER = "forearm_left"
OCCLUSION_FRAMES = (40, 48)  # [first, last] frame of each 90-frame cycle with the occluder in front
FORESHORTENED_MEMBER = "forearm_right"
FLAT_PX = 8.0  # motion blur: a member smeared by more than this is drawn in its fabric's mean colour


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
    if realism.background.startswith("photo:"):
        return scene.photo_background(realism.background[len("photo:"):], width, height, seed)
    picture = cv2.imread(realism.background, cv2.IMREAD_COLOR) if Path(realism.background).is_file() else None
    if picture is None:
        raise ValueError(f"background {realism.background!r}: use plain, clutter, photo:NAME, or a readable "
                         "image file")
    return cv2.resize(picture, (width, height), interpolation=cv2.INTER_AREA)


def _quad(seg: Segment, t0: float, t1: float, width: float) -> np.ndarray:
    (jx, jy), (ex, ey) = seg.joint, seg.end
    dx, dy = ex - jx, ey - jy
    n = math.hypot(dx, dy) or 1.0
    px, py = -dy / n * width / 2, dx / n * width / 2
    a = (jx + dx * t0, jy + dy * t0)
    b = (jx + dx * t1, jy + dy * t1)
    return np.array([(a[0] + px, a[1] + py), (b[0] + px, b[1] + py), (b[0] - px, b[1] - py), (a[0] - px, a[1] - py)])


def _quad16(seg: Segment, t0: float, t1: float, width: float, ox: float = 0.0, oy: float = 0.0) -> np.ndarray:
    """`_quad` of the segment moved by (-ox, -oy), in cv2's 4-bit fixed point: the same numbers, without
    numpy's per-call overhead (drawn tens of times a frame with motion blur)."""
    jx, jy, ex, ey = seg.joint[0] - ox, seg.joint[1] - oy, seg.end[0] - ox, seg.end[1] - oy
    dx, dy = ex - jx, ey - jy
    n = math.hypot(dx, dy) or 1.0
    px, py = -dy / n * width / 2, dx / n * width / 2
    ax, ay = jx + dx * t0, jy + dy * t0
    bx, by = jx + dx * t1, jy + dy * t1
    return np.array([[round((ax + px) * 16), round((ay + py) * 16)], [round((bx + px) * 16), round((by + py) * 16)],
                     [round((bx - px) * 16), round((by - py) * 16)], [round((ax - px) * 16), round((ay - py) * 16)]],
                    np.int32)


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


class _Lit:
    """A swatch lit for a frame: premultiplied BGRA, and its mean colour (what a fast smear shows)."""

    __slots__ = ("bgra", "mean")

    def __init__(self, bgra: np.ndarray | None, mean: tuple[int, int, int]) -> None:
        self.bgra, self.mean = bgra, mean


class _Swatch:
    """One member's fabric in its own coordinates (columns along the member, rows across), made once: its
    ragged outline, weave and creases belong to the cloth and move with the limb; `lit()` shades it per frame
    as a lit cylinder with a sheen, the creases deepening as the joint bends."""

    def __init__(self, bgr: tuple[int, int, int], length: float, width: float, realism: Realism,
                 rng: np.random.Generator, scale: float) -> None:
        self.pad = math.ceil(3 * realism.ragged * scale) + 2
        self.length, self.width = max(4, math.ceil(length)), max(3, math.ceil(width))
        rows, cols = self.width + 2 * self.pad, self.length + 2 * self.pad
        p, L, W = self.pad, self.length, self.width
        outline = _ragged(np.array([(p, p), (p + L, p), (p + L, p + W), (p, p + W)], np.float64),
                          realism.ragged * scale, rng)
        alpha = np.zeros((rows, cols), np.uint8)
        cv2.fillPoly(alpha, [np.round(outline * 16).astype(np.int32)], 255, cv2.LINE_AA, 4)
        self.alpha = alpha.astype(np.float32) / 255
        yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float32)
        tex = realism.texture
        weave = 1 + tex * np.sin(xx * 1.3 + yy * 0.9) + rng.normal(0, tex / 3 + 1e-9, (rows, cols)).astype(np.float32)
        self.base = np.array(bgr, np.float32)[None, None, :] * weave[..., None]
        v = (yy - p - W / 2) / (W / 2)
        crease = np.zeros((rows, cols), np.float32)
        for _ in range(int(rng.integers(2, 5))):  # slanted creases across the fabric
            x0, slant = p + L * rng.uniform(0.1, 0.9), rng.uniform(-0.6, 0.6) * W
            w = rng.uniform(1.5, 4.0) * max(scale, 0.5)
            x = xx - x0 - slant * v / 2
            crease += rng.uniform(0.4, 0.9) * np.exp(-(x / w) ** 2) - 0.3 * np.exp(-((x - 1.8 * w) / w) ** 2)
        self.crease = crease
        self.v = np.clip(v[:, 0], -1, 1)
        self.depth = np.sqrt(np.maximum(0, 1 - self.v ** 2))
        self.alpha3 = self.alpha[..., None]
        self.alpha_u8 = np.round(self.alpha * 255).astype(np.uint8)
        weight = max(float(self.alpha.sum()), 1e-6)  # for the mean colour of a smear
        self.alpha_rows = self.alpha.sum(1)
        self.base_mean = (self.base * self.alpha3).reshape(-1, 3).sum(0) / weight
        self.crease_mean = float((self.crease * self.alpha).sum() / weight)
        self._cache: dict[tuple[int, int, int], _Lit] = {}
        self._placed: list[tuple] = []  # the last few warps (one per flicker phase of a still member)

    def lit(self, abs_deg: float, bend: float, light: tuple[float, float, float], folds: float,
            gain: float = 1.0, curve: np.ndarray | None = None, smear: bool = False) -> _Lit:
        """The fabric lit, times the room light's `gain` and through the sensor's `curve` (both the
        renderer's); a function of the angle in 2-degree steps, the bend in 0.05 and the gain in 0.01 steps
        (cached: a still member costs nothing). `smear`: only the mean colour (from the mean weave and
        creases: a fast smear shows no more)."""
        key = (round(abs_deg / 2), round(bend * 20), round(gain * 100))
        hit = self._cache.get(key)
        if hit is not None and (smear or hit.bgra is not None):
            return hit
        rad, bend, gain = math.radians(key[0] * 2), key[1] / 20, key[2] / 100
        dx, dy = -math.sin(rad), -math.cos(rad)
        nx, ny = -dy, dx  # the image direction of the rows' axis (as _quad's)
        lx, ly, lz = light
        diffuse = np.maximum(0, self.v * (nx * lx + ny * ly) + self.depth * lz)
        hx, hy, hz = lx, ly, lz + 1
        hn = math.sqrt(hx * hx + hy * hy + hz * hz)
        sheen = folds * 0.6 * np.maximum(0, (self.v * (nx * hx + ny * hy) + self.depth * hz) / hn) ** 24
        across = ((1 - folds) + folds * (0.4 + 0.75 * diffuse)) * (1 - sheen) * gain
        # the mean colour, from the mean weave and creases (so the same whether or not the image is made)
        rows = self.alpha_rows
        m = self.base_mean * float((across * rows).sum() / rows.sum()) * (1 - folds * (0.6 + 0.4 * bend)
                                                                           * self.crease_mean)
        m = np.clip(m + 255 * gain * float((sheen * rows).sum() / rows.sum()), 0, 255).astype(np.uint8)
        mean = (int(m[0]), int(m[1]), int(m[2])) if curve is None else \
            (int(curve[m[0]]), int(curve[m[1]]), int(curve[m[2]]))
        if len(self._cache) > 512:
            self._cache.clear()
        if smear:
            self._cache[key] = _Lit(None, mean)
            return self._cache[key]
        g = (1 - folds * (0.6 + 0.4 * bend) * self.crease) * across[:, None]
        col = self.base * g[..., None]
        col += (sheen * (255 * gain))[:, None, None]  # the sheen: towards white
        np.clip(col, 0, 255, out=col)
        if curve is not None:
            col = curve[col.astype(np.uint8)].astype(np.float32)
        col *= self.alpha3
        bgra = np.empty((*self.alpha.shape, 4), np.uint8)
        bgra[..., :3] = col
        bgra[..., 3] = self.alpha_u8
        out = _Lit(bgra, mean)
        self._cache[key] = out
        return out

    def place(self, img: np.ndarray, lit: _Lit, seg: Segment, width: float, fine: bool = True) -> None:
        """Warp the lit fabric onto the member's marker span, `width` wide, and blend it in (a member that
        has not moved since one of the last few calls reuses that warp). `fine=False`: nearest-pixel
        sampling, for the sub-times of motion blur, whose average smooths it (at half the cost)."""
        where = (seg.joint, seg.end, width, img.shape)
        for done in self._placed:
            if done[0] is lit and done[1] == where:
                x0, y0, x1, y1, a3, colour = done[2]
                self._blend(img[y0:y1, x0:x1], a3, colour)
                return
        (jx, jy), (ex, ey) = seg.joint, seg.end
        dx, dy = ex - jx, ey - jy
        n = math.hypot(dx, dy) or 1.0
        ux, uy = dx / n, dy / n
        t0, t1 = MARKER_SPAN
        ax, ay = ux * n * (t1 - t0) / self.length, uy * n * (t1 - t0) / self.length
        bx, by = -uy * width / self.width, ux * width / self.width
        cx = jx + ux * n * t0 - ax * self.pad - bx * (self.pad + self.width / 2)
        cy = jy + uy * n * t0 - ay * self.pad - by * (self.pad + self.width / 2)
        rows, cols = self.alpha.shape
        xs = [cx + ax * c + bx * r for c, r in ((0, 0), (cols, 0), (cols, rows), (0, rows))]
        ys = [cy + ay * c + by * r for c, r in ((0, 0), (cols, 0), (cols, rows), (0, rows))]
        x0, y0 = max(int(min(xs)) - 1, 0), max(int(min(ys)) - 1, 0)
        x1, y1 = min(int(max(xs)) + 2, img.shape[1]), min(int(max(ys)) + 2, img.shape[0])
        if x1 <= x0 or y1 <= y0:
            return
        m = np.array([[ax, bx, cx - x0], [ay, by, cy - y0]])
        assert lit.bgra is not None
        warped = cv2.warpAffine(lit.bgra, m, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR if fine else cv2.INTER_NEAREST,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        a3 = np.empty((y1 - y0, x1 - x0, 3), np.uint8)
        cv2.mixChannels([warped], [a3], [3, 0, 3, 1, 3, 2])
        colour = cv2.cvtColor(warped, cv2.COLOR_BGRA2BGR)
        self._placed = [(lit, where, (x0, y0, x1, y1, a3, colour)), *self._placed[:3]]
        self._blend(img[y0:y1, x0:x1], a3, colour)

    @staticmethod
    def _blend(roi: np.ndarray, a3: np.ndarray, colour: np.ndarray) -> None:
        roi[:] = cv2.add(cv2.subtract(roi, cv2.multiply(roi, a3, scale=1 / 255)), colour)


class ActorRenderer:
    """Draws frames of the actor; `draw(pose, frame_index)` returns (BGR image, occluded members, segments).

    Call it with consecutive frame indices (as the fake camera does): motion blur and auto-exposure use the
    previous frame's segments and gain; any other order restarts them, so results stay deterministic."""

    def __init__(self, body: BodyModel, width: int = 640, height: int = 480,
                 realism: Realism | None = None, seed: int = 0) -> None:
        self.body = body
        self.width, self.height = width, height
        self.realism = realism or Realism()
        self.seed = seed
        self.scale = min(width / 640, height / 480)
        self.background = _background(width, height, self.realism, seed)
        self._spurious = self._spurious_objects()
        r = self.realism
        self.still_things = scene.draw_still_things(self.background, r.distractors, seed) if r.distractors else []
        self.movers = scene.make_movers(r.moving, width, height, seed)
        # the fabric each marker colour is cut from: shop shades are drawn per seed, one per colour (both
        # markers of a colour come from the same cloth)
        shade_rng = np.random.default_rng(seed + 211)
        self.fabric_names = {c: "seed" for c in COLOURS}
        self.fabric_bgr = dict(FABRIC_BGR)
        if r.fabrics == "shop":
            for c in COLOURS:
                self.fabric_names[c], self.fabric_bgr[c] = scene.shop_shade(c, shade_rng)
        self._light = scene.Light(width, height, r.light, seed) if r.light else None
        self._sensor = scene.Sensor(width, height, r.sensor_noise, seed) if r.sensor_noise else None
        self._swatches: dict[str, _Swatch] = {}
        if r.fabrics == "shop" or r.folds > 0 or self._light is not None:
            swatch_rng = np.random.default_rng(seed + 223)
            for name, m in body.members.items():
                if m.colour:
                    self._swatches[name] = _Swatch(self.fabric_bgr[m.colour],
                                                   m.length * self.scale * (MARKER_SPAN[1] - MARKER_SPAN[0]),
                                                   m.width * self.scale * MARKER_WIDTH, r, swatch_rng, self.scale)
        self._prev: tuple[int, dict[str, Segment]] | None = None
        self._blur_k = 0
        self._paints: dict[tuple[float, tuple[int, int, int]], tuple[int, int, int]] = {}
        self._canvases: list[np.ndarray] = []  # with the room light: the lit background per flicker phase
        self._blurred: list[np.ndarray] = []  # the same through the lens blur
        if self._light is not None:
            # The room light's static field is done once for the background; what is drawn over it comes lit
            # already (each member, mover, at the light where it is) and in the sensor's noise domain, so per
            # frame only the lens blur is redone, and only around what was drawn (exactly the same pixels as
            # blurring the whole frame). A 3- or 5-tap kernel: a 0.7 px sigma's outer taps weigh 2 %.
            self._blur_k = 2 * max(1, round(1.5 * r.blur * self.scale)) + 1 if r.blur else 0
            for centre, radius, colour in self._spurious:
                cv2.circle(self.background, centre, radius, colour, -1, cv2.LINE_AA)
            self._spurious = []
            for field in self._light.fields:
                lit = cv2.multiply(self.background, field, scale=1 / 100)
                self._canvases.append(cv2.LUT(lit, self._sensor.curve) if self._sensor is not None else lit)
                self._blurred.append(self._lens(self._canvases[-1]))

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
        if pose.segments is not None and pose.frame_px:  # filmed by a calibrated camera: its own pixels
            return {n: g for n, g in pose.segments.items() if n in self.body.members}
        if pose.segments is not None:  # projected 3-D motion capture, in 640x480 pixels: scaled and centred
            s, ox, oy = self.scale, (self.width - 640 * self.scale) / 2, (self.height - 480 * self.scale) / 2
            return {n: Segment((g.joint[0] * s + ox, g.joint[1] * s + oy), (g.end[0] * s + ox, g.end[1] * s + oy),
                               g.abs_deg, g.length * s) for n, g in pose.segments.items() if n in self.body.members}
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

    def draw(self, pose: Pose, frame: int, actor: bool = True) -> tuple[np.ndarray, list[str], dict[str, Segment]]:
        """One frame; `actor=False` draws the room alone (same light and camera)."""
        r = self.realism
        rng = np.random.default_rng((self.seed, frame))
        img = (self._canvases[frame % len(self._canvases)] if self._canvases else self.background).copy()
        for centre, radius, colour in self._spurious:
            cv2.circle(img, centre, radius, colour, -1, cv2.LINE_AA)
        dirty = [self._draw_mover(img, mover, frame) for mover in self.movers]  # where the background changed
        segs = self.segments(pose, frame)
        prev = self._prev[1] if self._prev is not None and self._prev[0] == frame - 1 else None
        self._prev = (frame, segs)
        occluded = []
        if actor and segs:
            dirty += self._draw_actor(img, pose, frame, segs, prev, rng)
            if r.occlusion and OCCLUDED_MEMBER in segs and OCCLUSION_FRAMES[0] <= frame % 90 <= OCCLUSION_FRAMES[1]:
                seg = segs[OCCLUDED_MEMBER]
                # a grey object in front of the outer part of the marker
                start = MARKER_SPAN[1] - r.occlusion * (MARKER_SPAN[1] - MARKER_SPAN[0]) - (0.05 if r.occlusion >= 1 else 0)
                quad = np.round(_quad(seg, start, 1.1, 60 * self.scale)).astype(np.int32)
                cv2.fillConvexPoly(img, quad, self._painter(frame, *quad.mean(0))((90, 96, 100)))
                occluded.append(OCCLUDED_MEMBER)
                dirty.append((*quad.min(0), *quad.max(0)))
        img = self._camera(img, frame, rng, dirty)
        return img, occluded, segs

    def _order(self, pose: Pose, segs: dict[str, Segment]) -> list[str]:
        """Painter's order: far members first when the pose knows depths, else a fixed order (arms in front)."""
        if pose.depth:
            known = [d for n, d in pose.depth.items() if n in segs]
            fallback = sum(known) / len(known) if known else 0.0

            def depth(name: str) -> float:
                n: str | None = name
                while n is not None:  # a member without a depth sits at its father's
                    if n in pose.depth:
                        return pose.depth[n]
                    n = self.body.members[n].father
                return fallback

            return sorted(segs, key=lambda n: -depth(n))
        order = ["thigh_left", "thigh_right", "shin_left", "shin_right", "torso", "head",
                 "upper_arm_right", "upper_arm_left", "forearm_right", "forearm_left"]
        return [n for n in order if n in segs] + [n for n in segs if n not in order]

    def _draw_actor(self, img: np.ndarray, pose: Pose, frame: int, segs: dict[str, Segment],
                    prev: dict[str, Segment] | None, rng: np.random.Generator) -> list[tuple[float, float, float, float]]:
        """Paint the actor; returns the boxes its members cover when the room light needs them (else none).
        With motion blur, the members from the first fast one in painter's order on are drawn at sub-times of
        the shutter and averaged; those before it only once."""
        r = self.realism
        order = self._order(pose, segs)
        squeeze = math.cos(math.radians(pose.turn))
        widths = {n: self.body.members[n].width * self.scale * (squeeze if n == "torso" else 1.0)
                  * pose.width_factor.get(n, 1.0) for n in segs}
        paints: dict[str, Paint] = {}
        if self._light is not None:
            paints = {n: self._painter(frame, (s.joint[0] + s.end[0]) / 2, (s.joint[1] + s.end[1]) / 2)
                      for n, s in segs.items()}
        times, first = [1.0], len(order)
        moved: dict[str, float] = {}
        if r.motion_blur > 0 and prev is not None:
            moved = {n: max(math.dist(s.joint, prev[n].joint), math.dist(s.end, prev[n].end)) * r.motion_blur
                     for n, s in segs.items() if n in prev}
            fast = [i for i, n in enumerate(order) if moved.get(n, 0.0) >= scene.BLUR_STEP_PX]
            if fast:
                first = fast[0]
                times = scene.shutter_times(1.0, r.motion_blur, max(moved.values()))
        flat = {n for n in order[first:] if moved.get(n, 0.0) >= FLAT_PX}
        lit = self._lit_swatches(segs, paints, flat) if self._swatches else {}
        self._paint_actor(img, segs, order[:first], widths, lit, rng, (0, 0), paints)
        want = self._light is not None
        boxes = [self._box([segs], [n], widths) for n in order[:first]] if want else []
        if first == len(order) or prev is None:
            return boxes
        # from the first fast member on, all are drawn at each sub-time; a slow one where it is now (the
        # same each time, so its warp is reused), a fast one where it was then, one that smears by more than
        # FLAT_PX in its mean colour (a smear shows no weave, and it costs a tenth of a warp)
        moving = order[first:]
        slow = {n for n in moving if moved.get(n, 0.0) < scene.BLUR_STEP_PX}
        sub = [{n: segs[n] if n in slow else s for n, s in _lerp_segments(prev, segs, a).items()} for a in times]
        scene.time_sampled(img, self._box(sub, moving, widths), list(range(len(sub))), lambda canvas, k, origin:
                           self._paint_actor(canvas, sub[int(k)], moving, widths, lit, rng, origin, paints,
                                             slow, flat))
        return boxes + [self._box(sub, [n], widths) for n in moving] if want else []

    def _box(self, poses: list[dict[str, Segment]], names: list[str],
             widths: dict[str, float]) -> tuple[float, float, float, float]:
        margin = max((widths[n] for n in names), default=0.0) * 0.62 + 3 * self.realism.ragged * self.scale + 3
        xs = [p[0] for segs in poses for n in names for p in (segs[n].joint, segs[n].end)]
        ys = [p[1] for segs in poses for n in names for p in (segs[n].joint, segs[n].end)]
        return min(xs) - margin, min(ys) - margin, max(xs) + margin, max(ys) + margin

    def _lit_swatches(self, segs: dict[str, Segment], paints: dict[str, Paint], smear: set[str]) -> dict[str, _Lit]:
        light = self._light.direction if self._light is not None else (-0.45, -0.45, 0.77)
        curve = self._sensor.curve if self._sensor is not None and self._light is not None else None
        out = {}
        for name, sw in self._swatches.items():
            if name not in segs:
                continue
            father = self.body.members[name].father
            bend = 0.3 if father is None or father not in segs else \
                min(1.0, abs(wrap(segs[name].abs_deg - segs[father].abs_deg)) / 150)
            gain = paints[name].gain if name in paints else 1.0
            out[name] = sw.lit(segs[name].abs_deg, bend, light, self.realism.folds, gain, curve, name in smear)
        return out

    def _painter(self, frame: int, x: float, y: float) -> Paint:
        """How a colour drawn at (x, y) looks on the lit canvas."""
        if self._light is None:
            return Paint(1.0, None, {})
        return Paint(self._light.gain_at(frame, x, y), self._sensor.curve if self._sensor is not None else None,
                     self._paints)

    def _paint_actor(self, img: np.ndarray, segs: dict[str, Segment], order: list[str], widths: dict[str, float],
                     lit: dict[str, _Lit], rng: np.random.Generator, origin: tuple[int, int],
                     paints: dict[str, Paint], fine: set[str] | None = None, flat: set[str] | None = None) -> None:
        """Draw the members in `order` onto img, whose pixel (0, 0) is the frame's `origin`; `paints`: the
        room light's colour per member (none without the room light). Motion blur's sub-times: members not
        in `fine` get a nearest-pixel warp (the average smooths it), those in `flat` their mean colour."""
        r = self.realism
        ox, oy = origin
        for name in order:
            m = self.body.members[name]
            seg = segs[name]
            width = widths[name]
            if name == "head":
                cx = ((seg.joint[0] - ox) + (seg.end[0] - ox)) / 2
                cy = ((seg.joint[1] - oy) + (seg.end[1] - oy)) / 2
                cv2.ellipse(img, (int(cx), int(cy)), (int(width / 2), int(seg.length / 2)),
                            -seg.abs_deg, 0, 360, paints[name](SKIN_BGR) if paints else SKIN_BGR, -1, cv2.LINE_AA)
                continue
            cv2.fillConvexPoly(img, _quad16(seg, -0.04, 1.04, width * 1.12, ox, oy),
                               paints[name](CLOTH_BGR) if paints else CLOTH_BGR, cv2.LINE_AA, 4)
            if not m.colour:
                continue
            if name in lit and flat and name in flat:
                cv2.fillConvexPoly(img, _quad16(seg, *MARKER_SPAN, width * MARKER_WIDTH, ox, oy), lit[name].mean, cv2.LINE_AA, 4)
                continue
            if ox or oy:
                seg = Segment((seg.joint[0] - ox, seg.joint[1] - oy), (seg.end[0] - ox, seg.end[1] - oy),
                              seg.abs_deg, seg.length)
            if name in lit:
                self._swatches[name].place(img, lit[name], seg, width * MARKER_WIDTH, fine is None or name in fine)
            else:
                fabric = _ragged(_quad(seg, *MARKER_SPAN, width * MARKER_WIDTH), r.ragged * self.scale, rng)
                self._fabric(img, fabric, FABRIC_BGR[m.colour], rng)

    def _draw_mover(self, img: np.ndarray, mover: scene.Mover, frame: int) -> tuple[float, float, float, float]:
        t = frame / scene.FPS
        shutter = self.realism.motion_blur / scene.FPS
        times = [t]
        if shutter > 0:
            times = scene.shutter_times(t, shutter, math.dist(mover.centre(t - shutter / 2),
                                                              mover.centre(t + shutter / 2)))
        boxes = [mover.box(at) for at in times]  # every sub-time's: a ball may bounce within the shutter
        box = (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes))
        paint = self._painter(frame, *mover.centre(t))
        scene.time_sampled(img, box, times, lambda canvas, at, origin: mover.draw(canvas, at, origin, paint))
        return box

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

    def _lens(self, img: np.ndarray) -> np.ndarray:
        k = self._blur_k
        return cv2.GaussianBlur(img, (k, k), self.realism.blur * self.scale) if k else img

    def _camera(self, img: np.ndarray, frame: int, rng: np.random.Generator,
                dirty: list[tuple[float, float, float, float]]) -> np.ndarray:
        """What the camera makes of the drawn scene; `dirty`: boxes drawn over the background this frame."""
        r = self.realism
        sensor = self._sensor
        noise_rng = np.random.default_rng((self.seed, frame, 1)) if sensor is not None else None
        if self._light is not None:
            img = self._room_light(img, frame, dirty, noise_rng)
        elif r.blur:
            img = cv2.GaussianBlur(img, (0, 0), r.blur * self.scale)
        if r.lighting or r.cast or r.noise:
            gain = 1 + r.lighting * math.sin(2 * math.pi * frame / 120)
            cast = np.array([1 - r.cast, 1.0, 1 + r.cast * 0.5], np.float32) if r.cast else np.ones(3, np.float32)
            out = img.astype(np.float32) * (gain * cast)
            if r.noise:
                out += rng.normal(0, r.noise, img.shape).astype(np.float32)
            img = np.clip(out, 0, 255).astype(np.uint8)
        if sensor is not None and noise_rng is not None and self._light is None:
            img = sensor.apply(img, noise_rng)
        if r.jpeg:
            img = scene.jpeg_round_trip(img, r.jpeg)
        return img

    def _room_light(self, img: np.ndarray, frame: int, dirty: list[tuple[float, float, float, float]],
                    noise_rng: np.random.Generator | None) -> np.ndarray:
        """img: drawn lit, in the sensor's domain. The lens blur (precomputed for the background, redone only
        around what was drawn), sensor noise, then one lookup table for the light's drift, white balance and
        auto-exposure (which so amplifies the noise, as a webcam's gain does)."""
        assert self._light is not None
        out = img
        if self._blur_k:
            out = self._blurred[frame % len(self._blurred)].copy()
            rad = self._blur_k // 2
            for box in dirty:
                # the pixels that a changed pixel reaches through the blur, from a margin around them
                ix0, iy0 = max(int(box[0]) - 1 - rad, 0), max(int(box[1]) - 1 - rad, 0)
                ix1 = min(math.ceil(box[2]) + 2 + rad, self.width)
                iy1 = min(math.ceil(box[3]) + 2 + rad, self.height)
                if ix1 <= ix0 or iy1 <= iy0:
                    continue
                ox0, oy0 = max(ix0 - rad, 0), max(iy0 - rad, 0)
                ox1, oy1 = min(ix1 + rad, self.width), min(iy1 + rad, self.height)
                out[iy0:iy1, ix0:ix1] = self._lens(img[oy0:oy1, ox0:ox1])[iy0 - oy0:iy1 - oy0, ix0 - ox0:ix1 - ox0]
        inverse = None
        if self._sensor is not None and noise_rng is not None:
            out = self._sensor.add(out, noise_rng)
            inverse = self._sensor.inverse
        return cv2.LUT(out, self._light.table(out, frame, inverse))


class Paint:
    """A colour as drawn onto the room light's canvas: times the light's gain there, through the sensor's
    noise-domain curve (identity without the room light)."""

    __slots__ = ("cache", "curve", "gain")

    def __init__(self, gain: float, curve: np.ndarray | None, cache: dict) -> None:
        self.gain, self.curve, self.cache = gain, curve, cache

    def __call__(self, bgr: tuple[int, int, int]) -> tuple[int, int, int]:
        if self.gain == 1.0 and self.curve is None:
            return bgr
        key = (self.gain, bgr)
        out = self.cache.get(key)
        if out is None:
            v = [min(255, round(c * self.gain)) for c in bgr]
            out = (v[0], v[1], v[2]) if self.curve is None else \
                (int(self.curve[v[0]]), int(self.curve[v[1]]), int(self.curve[v[2]]))
            if len(self.cache) > 4096:
                self.cache.clear()
            self.cache[key] = out
        return out


def _lerp_segments(a: dict[str, Segment], b: dict[str, Segment], k: float) -> dict[str, Segment]:
    """Segments at time k between frames a (k = 0) and b (k = 1), beyond 1 extrapolated: joints move on
    straight lines, members turn about them (so a swinging forearm sweeps an arc, not a chord)."""
    out = {}
    for n, s in b.items():
        p = a.get(n)
        if p is None:
            out[n] = s
            continue
        jx, jy = p.joint[0] + k * (s.joint[0] - p.joint[0]), p.joint[1] + k * (s.joint[1] - p.joint[1])
        ang = p.abs_deg + k * wrap(s.abs_deg - p.abs_deg)
        length = p.length + k * (s.length - p.length)
        rad = math.radians(ang)
        out[n] = Segment((jx, jy), (jx - math.sin(rad) * length, jy - math.cos(rad) * length), wrap(ang), length)
    return out
