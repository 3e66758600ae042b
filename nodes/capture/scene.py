"""The fake camera's room: what makes its pictures as hard as a user's, not our easy generator.

Real photographs behind the actor (the images bundled with scikit-image), things
of the marker colours in the room (still: a poster, a sofa, a mug, a golden
fringe; moving: a passer-by's shirt, a bouncing ball, a swinging lamp), fabric
shades as shops sell them under each colour's name (not chosen to fit any
filter), uneven and drifting light with a webcam's auto-exposure, sensor noise
and the camera's JPEG. `ActorRenderer` (synthetic.py) uses these when the
matching `Realism` knob is on; everything is a pure function of the seed and
the frame index (plus, for auto-exposure, the previous frame).
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

FPS = 30.0  # the movers' and the light's clock: frame index / FPS seconds


def _bgr(hex_rgb: str) -> tuple[int, int, int]:
    v = int(hex_rgb, 16)
    return v & 255, (v >> 8) & 255, v >> 16


# What shops sell under each marker colour's name (standard colour names, RGB hex), as BGR. Deliberately
# not fitted to any filter: a user buys "red" or "blue" fabric, not "hue 5 degrees".
SHOP_SHADES: dict[str, dict[str, tuple[int, int, int]]] = {
    "red": {n: _bgr(h) for n, h in (("scarlet", "FF2400"), ("crimson", "DC143C"), ("tomato", "FF6347"),
                                    ("cherry", "D2042D"), ("fire engine", "CE2029"), ("poppy", "E35335"),
                                    ("candy apple", "FF0800"), ("brick", "B22222"))},
    "blue": {n: _bgr(h) for n, h in (("royal", "4169E1"), ("cobalt", "0047AB"), ("azure", "007FFF"),
                                     ("cerulean", "007BA7"), ("turquoise", "40E0D0"), ("cyan", "00B7EB"),
                                     ("sapphire", "0F52BA"), ("teal", "008080"))},
    "pink": {n: _bgr(h) for n, h in (("hot pink", "FF69B4"), ("fuchsia", "FF00FF"), ("magenta", "CA1F7B"),
                                     ("rose", "FF007F"), ("deep pink", "FF1493"), ("raspberry", "E30B5C"),
                                     ("cerise", "DE3163"), ("flamingo", "FC8EAC"))},
    "yellow": {n: _bgr(h) for n, h in (("lemon", "FFF44F"), ("gold", "FFD700"), ("sunflower", "FFDA03"),
                                       ("mustard", "E1AD01"), ("canary", "FFEF00"), ("amber", "FFBF00"),
                                       ("daffodil", "FFFF31"), ("saffron", "F4C430"))},
    "green": {n: _bgr(h) for n, h in (("lime", "32CD32"), ("kelly", "4CBB17"), ("emerald", "50C878"),
                                      ("forest", "228B22"), ("neon", "39FF14"), ("shamrock", "009E60"),
                                      ("mint", "3EB489"), ("lawn", "7CFC00"))},
}
SKIN_TONES = ((150, 180, 215), (95, 130, 175), (60, 85, 120), (170, 195, 230))


def shop_shade(colour: str, rng: np.random.Generator) -> tuple[str, tuple[int, int, int]]:
    """One shade a shop sells as `colour`: (its name, BGR)."""
    names = list(SHOP_SHADES[colour])
    name = names[int(rng.integers(len(names)))]
    return name, SHOP_SHADES[colour][name]


# -- photographs --------------------------------------------------------------------
# scikit-image's bundled pictures (installed --no-deps for its files only). Room-like colour photos first:
# `photo:any` draws one of these per seed.
ROOM_PHOTOS = ("astronaut", "chelsea", "coffee", "rocket", "motorcycle_left", "motorcycle_right", "hubble_deep_field")
OTHER_PHOTOS = ("retina", "ihc", "color", "camera", "brick", "grass", "gravel", "moon", "coins", "page", "text",
                "clock_motion", "cell")


def photo_dir() -> Path | None:
    """scikit-image's data folder, found without importing skimage (it needs packages we don't install)."""
    spec = importlib.util.find_spec("skimage")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))) / "data"
    return path if path.is_dir() else None


@lru_cache(maxsize=1)
def photos() -> dict[str, Path]:
    """Name -> file of every known photo that is present."""
    folder = photo_dir()
    out: dict[str, Path] = {}
    if folder is None:
        return out
    for name in ROOM_PHOTOS + OTHER_PHOTOS:
        for ext in (".png", ".jpg"):
            if (folder / f"{name}{ext}").is_file():
                out[name] = folder / f"{name}{ext}"
    return out


@lru_cache(maxsize=8)
def _decoded(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)  # grey photos come back as three equal channels
    if img is None:
        raise ValueError(f"photo {path}: unreadable")
    img.setflags(write=False)
    return img


def photo_background(name: str, width: int, height: int, seed: int) -> np.ndarray:
    """`name` (or `any`: one room photo per seed) scaled and cropped at random to the frame, lit unevenly."""
    known = photos()
    rng = np.random.default_rng(seed + 101)
    if name == "any":
        rooms = [n for n in ROOM_PHOTOS if n in known]
        if not rooms:
            raise ValueError("background photo:any: scikit-image's photos are not installed "
                             "(pip install --no-deps scikit-image)")
        name = rooms[int(rng.integers(len(rooms)))]
    if name not in known:
        choices = ", ".join(["any", *known]) or "none installed (pip install --no-deps scikit-image)"
        raise ValueError(f"background photo:{name}: no such photo; choices: {choices}")
    pic = _decoded(known[name])
    ph, pw = pic.shape[:2]
    s = max(width / pw, height / ph) * rng.uniform(1.0, 1.6)
    w, h = max(width, math.ceil(pw * s)), max(height, math.ceil(ph * s))
    big = cv2.resize(pic, (w, h), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    x, y = int(rng.integers(0, w - width + 1)), int(rng.integers(0, h - height + 1))
    img = big[y:y + height, x:x + width]
    if rng.random() < 0.5:
        img = img[:, ::-1]
    sigma = rng.uniform(0.0, 1.2) * min(width / 640, height / 480)  # the wall is out of focus, a little
    img = cv2.GaussianBlur(img, (0, 0), sigma) if sigma > 0.3 else np.ascontiguousarray(img)
    # the room's own light over the photo: a gentle gradient in a random direction
    a = rng.uniform(0, 2 * math.pi)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    ramp = ((xx / width - 0.5) * math.cos(a) + (yy / height - 0.5) * math.sin(a))
    gain = 1.0 + rng.uniform(0.1, 0.3) * ramp
    return np.clip(img.astype(np.float32) * gain[..., None], 0, 255).astype(np.uint8)


# -- drawing helpers ------------------------------------------------------------------
def _shaded(h: int, w: int, bgr: tuple[int, int, int], rng: np.random.Generator, amount: float = 0.25) -> np.ndarray:
    """A patch of `bgr` with a soft light gradient and cloth/paint grain: nothing real is flat."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    a = rng.uniform(0, 2 * math.pi)
    ramp = 1 + amount * ((xx / max(w, 1) - 0.5) * math.cos(a) + (yy / max(h, 1) - 0.5) * math.sin(a))
    grain = 1 + rng.normal(0, amount / 6, (h, w)).astype(np.float32)
    return np.clip(np.array(bgr, np.float32) * (ramp * grain)[..., None], 0, 255)


def _composite(img: np.ndarray, patch: np.ndarray, alpha: np.ndarray, x: int, y: int) -> None:
    """Blend a float patch with alpha (0-1) into img at (x, y), clipped to the frame."""
    h, w = alpha.shape
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, img.shape[1]), min(y + h, img.shape[0])
    if x1 <= x0 or y1 <= y0:
        return
    p = patch[y0 - y:y1 - y, x0 - x:x1 - x]
    a = alpha[y0 - y:y1 - y, x0 - x:x1 - x, None]
    roi = img[y0:y1, x0:x1].astype(np.float32)
    img[y0:y1, x0:x1] = np.clip(roi * (1 - a) + p * a, 0, 255).astype(np.uint8)


def _mask(h: int, w: int, draw: Callable[[np.ndarray], None]) -> np.ndarray:
    m = np.zeros((h, w), np.uint8)
    draw(m)
    return m.astype(np.float32) / 255


def _any_shade(rng: np.random.Generator, colours: tuple[str, ...] = tuple(SHOP_SHADES)) -> tuple[int, int, int]:
    return shop_shade(colours[int(rng.integers(len(colours)))], rng)[1]


# -- still things ---------------------------------------------------------------------
def _poster(rng: np.random.Generator, s: float) -> tuple[np.ndarray, np.ndarray]:
    w, h = int(rng.uniform(70, 230) * s), int(rng.uniform(90, 290) * s)
    patch = _shaded(h, w, _any_shade(rng), rng, 0.2)
    for _ in range(int(rng.integers(1, 4))):  # blocks and discs of other shades, a few dark text lines
        c = np.array(_any_shade(rng), np.float32)
        bx, by = int(rng.uniform(0, w * 0.7)), int(rng.uniform(0, h * 0.7))
        if rng.random() < 0.5:
            cv2.rectangle(patch, (bx, by), (bx + int(w * rng.uniform(0.2, 0.5)), by + int(h * rng.uniform(0.1, 0.4))),
                          c.tolist(), -1)
        else:
            cv2.circle(patch, (bx, by), int(min(w, h) * rng.uniform(0.1, 0.3)), c.tolist(), -1, cv2.LINE_AA)
    for k in range(int(rng.integers(2, 6))):
        ty = int(h * (0.7 + 0.05 * k))
        cv2.line(patch, (int(w * 0.1), ty), (int(w * rng.uniform(0.4, 0.9)), ty), (30, 30, 30), max(1, int(2 * s)))
    cv2.rectangle(patch, (0, 0), (w - 1, h - 1), (235, 235, 235), max(1, int(3 * s)))
    return patch, np.ones((h, w), np.float32)


def _cushion(rng: np.random.Generator, s: float) -> tuple[np.ndarray, np.ndarray]:
    w, h = int(rng.uniform(60, 150) * s), int(rng.uniform(45, 100) * s)
    patch = _shaded(h, w, _any_shade(rng), rng, 0.35)
    r = int(min(w, h) * 0.3)
    alpha = _mask(h, w, lambda m: (cv2.rectangle(m, (r, 0), (w - r, h), 255, -1),
                                   cv2.rectangle(m, (0, r), (w, h - r), 255, -1),
                                   [cv2.circle(m, c, r, 255, -1, cv2.LINE_AA)
                                    for c in ((r, r), (w - r, r), (r, h - r), (w - r, h - r))]))
    cv2.line(patch, (r, h // 2), (w - r, h // 2), (patch[h // 2, w // 2] * 0.7).tolist(), max(1, int(2 * s)))
    return patch, alpha


def _sofa(rng: np.random.Generator, s: float) -> tuple[np.ndarray, np.ndarray]:
    w, h = int(rng.uniform(250, 520) * s), int(rng.uniform(90, 170) * s)
    patch = _shaded(h, w, _any_shade(rng), rng, 0.3)
    back = int(h * 0.45)
    patch[:back] *= 0.8  # the back rest, in the shade of the seat
    arm = int(w * 0.08)
    patch[:, :arm] *= 0.88
    patch[:, w - arm:] *= 0.88
    alpha = np.ones((h, w), np.float32)
    return patch, alpha


def _mug(rng: np.random.Generator, s: float) -> tuple[np.ndarray, np.ndarray]:
    w, h = int(rng.uniform(18, 36) * s), int(rng.uniform(22, 40) * s)
    handle = max(4, w // 3)
    full = w + handle
    patch = _shaded(h, full, _any_shade(rng), rng, 0.3)
    alpha = _mask(h, full, lambda m: (cv2.rectangle(m, (0, 0), (w, h), 255, -1),
                                      cv2.ellipse(m, (w, h // 2), (handle, h // 4), 0, -90, 90, 255,
                                                  max(2, handle // 2), cv2.LINE_AA)))
    patch[:, : max(1, w // 5)] = np.minimum(patch[:, : max(1, w // 5)] * 1.3 + 20, 255)  # glaze highlight
    return patch, alpha


def _fringe(rng: np.random.Generator, s: float) -> tuple[np.ndarray, np.ndarray]:
    """A golden curtain fringe: many thin threads hanging from a band."""
    w, h = int(rng.uniform(60, 220) * s), int(rng.uniform(40, 180) * s)
    patch = _shaded(h, w, shop_shade("yellow", rng)[1], rng, 0.2)
    alpha = np.zeros((h, w), np.float32)
    band = max(3, h // 6)
    alpha[:band] = 1
    x = 0
    while x < w:
        length = int(h * rng.uniform(0.7, 1.0))
        alpha[band:length, x:x + max(1, int(2 * s))] = 1
        patch[:, x:x + max(1, int(2 * s))] *= rng.uniform(0.65, 1.1)
        x += max(2, int(rng.uniform(2, 4) * s))
    return np.clip(patch, 0, 255), cv2.GaussianBlur(alpha, (0, 0), 0.6)


def _plant(rng: np.random.Generator, s: float) -> tuple[np.ndarray, np.ndarray]:
    w, h = int(rng.uniform(60, 160) * s), int(rng.uniform(90, 220) * s)
    patch = np.zeros((h, w, 3), np.float32)
    alpha = np.zeros((h, w), np.float32)
    pot_h = int(h * 0.25)
    cv2.rectangle(patch, (int(w * 0.3), h - pot_h), (int(w * 0.7), h), (40, 75, 160), -1)  # terracotta
    cv2.rectangle(alpha, (int(w * 0.3), h - pot_h), (int(w * 0.7), h), 1.0, -1)
    for _ in range(int(rng.integers(10, 24))):
        c = np.array(shop_shade("green", rng)[1], np.float32) * rng.uniform(0.55, 1.0)
        centre = (int(w * rng.uniform(0.15, 0.85)), int((h - pot_h) * rng.uniform(0.1, 0.95)))
        axes = (int(rng.uniform(6, 18) * s), int(rng.uniform(3, 7) * s))
        ang = float(rng.uniform(0, 180))
        cv2.ellipse(patch, centre, axes, ang, 0, 360, c.tolist(), -1, cv2.LINE_AA)
        cv2.ellipse(alpha, centre, axes, ang, 0, 360, 1.0, -1, cv2.LINE_AA)
    return patch, alpha


def _flag(rng: np.random.Generator, s: float) -> tuple[np.ndarray, np.ndarray]:
    w, h = int(rng.uniform(80, 200) * s), int(rng.uniform(50, 120) * s)
    red = shop_shade("red", rng)[1]
    patch = _shaded(h, w, (235, 235, 235), rng, 0.15)
    stripes = int(rng.integers(5, 14))
    for k in range(0, stripes, 2):
        y0, y1 = int(h * k / stripes), int(h * (k + 1) / stripes)
        patch[y0:y1] = _shaded(y1 - y0, w, red, rng, 0.15)
    if rng.random() < 0.6:
        patch[: h // 2, : w * 2 // 5] = _shaded(h // 2, w * 2 // 5, shop_shade("blue", rng)[1], rng, 0.1)
    return patch, np.ones((h, w), np.float32)


def _books(rng: np.random.Generator, s: float) -> tuple[np.ndarray, np.ndarray]:
    """A shelf of book spines: many small things of every shade, each smaller than a fabric."""
    n = int(rng.integers(6, 16))
    widths = [int(rng.uniform(6, 16) * s) for _ in range(n)]
    h = int(rng.uniform(40, 70) * s)
    w = sum(widths)
    patch = np.zeros((h, w, 3), np.float32)
    alpha = np.zeros((h, w), np.float32)
    x = 0
    for bw in widths:
        bh = int(h * rng.uniform(0.7, 1.0))
        patch[h - bh:, x:x + bw] = _shaded(bh, bw, _any_shade(rng), rng, 0.2)
        alpha[h - bh:, x:x + bw] = 1
        x += bw
    return patch, alpha


STILL_KINDS: dict[str, Callable[[np.random.Generator, float], tuple[np.ndarray, np.ndarray]]] = {
    "poster": _poster, "cushion": _cushion, "mug": _mug, "fringe": _fringe, "sofa": _sofa, "plant": _plant,
    "flag": _flag, "books": _books,
}


def draw_still_things(img: np.ndarray, count: int, seed: int) -> list[str]:
    """Paint `count` marker-coloured things into the (static) background; returns their kinds."""
    rng = np.random.default_rng(seed + 131)
    height, width = img.shape[:2]
    s = min(width / 640, height / 480)
    kinds = list(STILL_KINDS)
    order = [kinds[i] for i in rng.permutation(len(kinds))]
    out = []
    for i in range(count):
        kind = order[i % len(order)]
        patch, alpha = STILL_KINDS[kind](rng, s)
        h, w = alpha.shape
        if kind == "sofa":
            x, y = int(rng.uniform(-0.2, 0.8) * width), int(height - h * rng.uniform(0.7, 1.0))
        elif kind == "fringe":
            x, y = int(rng.uniform(-0.1, 0.9) * width), int(rng.uniform(-0.1, 0.15) * height)
        elif kind in ("mug", "cushion", "plant", "books"):
            x, y = int(rng.uniform(0, 1) * width - w / 2), int(rng.uniform(0.45, 0.95) * height - h)
        else:
            x, y = int(rng.uniform(0, 1) * width - w / 2), int(rng.uniform(0.05, 0.55) * height)
        _composite(img, patch, alpha, x, y)
        out.append(kind)
    return out


# -- moving things -----------------------------------------------------------------------
Paint = Callable[[tuple[int, int, int]], tuple[int, int, int]]  # a colour as drawn (the room light on it)


def _same(bgr: tuple[int, int, int]) -> tuple[int, int, int]:
    return bgr


class Mover:
    """Something that moves behind the actor: `draw(canvas, t, origin)` and `box(t)`, pure functions of t."""

    kind = "mover"

    def centre(self, t: float) -> tuple[float, float]:
        raise NotImplementedError

    def radius(self) -> float:
        raise NotImplementedError

    def box(self, t: float) -> tuple[float, float, float, float]:
        (x, y), r = self.centre(t), self.radius()
        return x - r, y - r, x + r, y + r

    def draw(self, canvas: np.ndarray, t: float, origin: tuple[int, int], paint: Paint = _same) -> None:
        """Draw at time t onto canvas, whose pixel (0, 0) is the frame's `origin`; `paint` maps each colour
        (the room light where the mover is)."""
        raise NotImplementedError


def _pt(x: float, y: float, origin: tuple[int, int]) -> tuple[int, int]:
    return round(x - origin[0]), round(y - origin[1])


class Walker(Mover):
    """A passer-by crossing the room behind the actor, in a marker-coloured shirt."""

    kind = "passer-by"

    def __init__(self, rng: np.random.Generator, width: int, height: int) -> None:
        self.w = width
        self.size = rng.uniform(0.45, 0.9) * min(width / 640, height / 480)  # further away than the actor
        self.speed = rng.uniform(50, 130) * min(width / 640, height / 480)  # pixels per second
        self.dir = 1 if rng.random() < 0.5 else -1
        self.hips = height * rng.uniform(0.5, 0.72)
        self.shift = rng.uniform(0, 1)
        self.period = (width + 300 * self.size) / self.speed + rng.uniform(0.5, 3.0)
        self.shirt = _any_shade(rng)
        self.trousers = tuple(int(c) for c in rng.integers(20, 90, 3))
        self.skin = SKIN_TONES[int(rng.integers(len(SKIN_TONES)))]

    def centre(self, t: float) -> tuple[float, float]:
        u = (t / self.period + self.shift) % 1.0
        x = -150 * self.size + u * self.period * self.speed
        x = x if self.dir > 0 else self.w - x
        step = math.sin(2 * math.pi * 1.8 * t)
        return x, self.hips - 60 * self.size - 3 * self.size * abs(step)

    def radius(self) -> float:
        return 150 * self.size

    def box(self, t: float) -> tuple[float, float, float, float]:
        (x, y), z = self.centre(t), self.size
        return x - 76 * z - 2, y - 100 * z - 2, x + 76 * z + 2, y + 156 * z + 2  # head top to feet, hand to hand

    def draw(self, canvas: np.ndarray, t: float, origin: tuple[int, int], paint: Paint = _same) -> None:
        x, y = self.centre(t)
        z = self.size
        shirt, trousers, skin = paint(self.shirt), paint(self.trousers), paint(self.skin)
        swing = 0.45 * math.sin(2 * math.pi * 0.9 * t)
        hip = (x, y + 60 * z)
        for sgn in (1, -1):  # legs, then the shirt, the arms and the head
            foot = (hip[0] + sgn * math.sin(swing) * 80 * z, hip[1] + math.cos(swing) * 80 * z)
            cv2.line(canvas, _pt(*hip, origin), _pt(*foot, origin), trousers, max(2, int(18 * z)), cv2.LINE_AA)
        top, bottom = y - 50 * z, y + 62 * z
        half = 28 * z
        poly = np.array([_pt(x - half, top, origin), _pt(x + half, top, origin),
                         _pt(x + half * 0.9, bottom, origin), _pt(x - half * 0.9, bottom, origin)], np.int32)
        cv2.fillConvexPoly(canvas, poly, shirt, cv2.LINE_AA)
        fold = paint(tuple(int(c * 0.75) for c in self.shirt))
        cv2.line(canvas, _pt(x - half * 0.4, top + 20 * z, origin), _pt(x - half * 0.2, bottom, origin), fold,
                 max(1, int(3 * z)), cv2.LINE_AA)
        for sgn in (1, -1):
            sh = (x + sgn * half, top + 6 * z)
            hand = (sh[0] + sgn * 6 * z - sgn * math.sin(swing) * 70 * z, sh[1] + math.cos(swing) * 70 * z)
            elbow = ((sh[0] + hand[0]) / 2, (sh[1] + hand[1]) / 2)
            cv2.line(canvas, _pt(*sh, origin), _pt(*elbow, origin), shirt, max(2, int(15 * z)), cv2.LINE_AA)
            cv2.line(canvas, _pt(*elbow, origin), _pt(*hand, origin), skin, max(2, int(11 * z)), cv2.LINE_AA)
        cv2.ellipse(canvas, _pt(x, top - 24 * z, origin), (int(17 * z), int(22 * z)), 0, 0, 360, skin, -1,
                    cv2.LINE_AA)


class Ball(Mover):
    """A ball bouncing across the floor."""

    kind = "ball"

    def __init__(self, rng: np.random.Generator, width: int, height: int) -> None:
        s = min(width / 640, height / 480)
        self.r = rng.uniform(8, 38) * s
        self.w, self.floor = width, height * rng.uniform(0.8, 0.97)
        self.vx = rng.uniform(60, 220) * s * (1 if rng.random() < 0.5 else -1)
        self.x0 = rng.uniform(0, width)
        self.hop = rng.uniform(0.5, 1.2)  # seconds per bounce
        self.high = rng.uniform(60, 220) * s
        self.colour = _any_shade(rng)
        self.phase = rng.uniform(0, 1)

    def centre(self, t: float) -> tuple[float, float]:
        span = self.w - 2 * self.r
        u = (self.x0 + self.vx * t) % (2 * span)
        x = self.r + (u if u < span else 2 * span - u)
        k = (t / self.hop + self.phase) % 1.0
        return x, self.floor - self.r - self.high * 4 * k * (1 - k)

    def radius(self) -> float:
        return self.r + 2

    def draw(self, canvas: np.ndarray, t: float, origin: tuple[int, int], paint: Paint = _same) -> None:
        x, y = self.centre(t)
        dark = paint(tuple(int(c * 0.6) for c in self.colour))
        cv2.circle(canvas, _pt(x, y, origin), int(self.r), dark, -1, cv2.LINE_AA)
        cv2.circle(canvas, _pt(x - self.r * 0.15, y - self.r * 0.15, origin), int(self.r * 0.8), paint(self.colour),
                   -1, cv2.LINE_AA)
        light = paint(tuple(min(255, int(c * 0.5 + 128)) for c in self.colour))
        cv2.circle(canvas, _pt(x - self.r * 0.35, y - self.r * 0.35, origin), max(1, int(self.r * 0.22)), light, -1,
                   cv2.LINE_AA)


class Swing(Mover):
    """A lamp shade or a sign swinging on a string from the ceiling."""

    kind = "swinging lamp"

    def __init__(self, rng: np.random.Generator, width: int, height: int) -> None:
        s = min(width / 640, height / 480)
        self.anchor = (rng.uniform(0.05, 0.95) * width, -10.0)
        self.length = rng.uniform(80, 220) * s
        self.amp = math.radians(rng.uniform(10, 40))
        self.period = rng.uniform(1.2, 3.0)
        self.size = (rng.uniform(20, 70) * s, rng.uniform(15, 50) * s)
        self.colour = _any_shade(rng)
        self.phase = rng.uniform(0, 2 * math.pi)

    def angle(self, t: float) -> float:
        return self.amp * math.sin(2 * math.pi * t / self.period + self.phase)

    def centre(self, t: float) -> tuple[float, float]:
        """The middle of the hanging thing: below the string's end, along the string."""
        a, reach = self.angle(t), self.length + self.size[1] / 2
        return self.anchor[0] + reach * math.sin(a), self.anchor[1] + reach * math.cos(a)

    def radius(self) -> float:
        return math.hypot(*self.size) / 2 + 2

    def box(self, t: float) -> tuple[float, float, float, float]:
        x0, y0, x1, y1 = super().box(t)
        return min(x0, self.anchor[0] - 2), min(y0, self.anchor[1] - 2), max(x1, self.anchor[0] + 2), y1

    def draw(self, canvas: np.ndarray, t: float, origin: tuple[int, int], paint: Paint = _same) -> None:
        a = self.angle(t)
        x, y = self.centre(t)
        w, h = self.size
        knot = (x - h / 2 * math.sin(a), y - h / 2 * math.cos(a))
        cv2.line(canvas, _pt(*self.anchor, origin), _pt(*knot, origin), paint((40, 40, 40)), 1, cv2.LINE_AA)
        box = cv2.boxPoints(((x - origin[0], y - origin[1]), (w, h), -math.degrees(a)))
        cv2.fillConvexPoly(canvas, np.round(box * 16).astype(np.int32), paint(self.colour), cv2.LINE_AA, 4)


MOVER_KINDS: tuple[type[Mover], ...] = (Walker, Ball, Swing)


def make_movers(count: int, width: int, height: int, seed: int) -> list[Mover]:
    rng = np.random.default_rng(seed + 151)
    return [MOVER_KINDS[i % len(MOVER_KINDS)](rng, width, height) for i in range(count)]


def time_sampled(img: np.ndarray, box: tuple[float, float, float, float], times: list[float],
                 draw: Callable[[np.ndarray, float, tuple[int, int]], None]) -> None:
    """Draw at each sub-time of the shutter onto copies of img's region and average them: motion blur."""
    h, w = img.shape[:2]
    x0, y0 = max(int(box[0]) - 2, 0), max(int(box[1]) - 2, 0)
    x1, y1 = min(math.ceil(box[2]) + 3, w), min(math.ceil(box[3]) + 3, h)
    if x1 <= x0 or y1 <= y0:
        return
    if len(times) == 1:
        draw(img, times[0], (0, 0))
        return
    base = img[y0:y1, x0:x1].copy()
    canvas = np.empty_like(base)
    acc = np.zeros(base.shape, np.uint16)  # up to 257 sub-times of 8 bits
    for t in times:
        np.copyto(canvas, base)
        draw(canvas, t, (x0, y0))
        np.add(acc, canvas, out=acc)
    img[y0:y1, x0:x1] = cv2.convertScaleAbs(acc, alpha=1 / len(times))


BLUR_STEP_PX = 2.0  # motion blur: sub-times at most this far apart on screen (the lens blur fills in)


def shutter_times(centre: float, shutter: float, moved_px: float, step_px: float = BLUR_STEP_PX,
                  most: int = 10) -> list[float]:
    """Sub-times across an exposure centred on `centre` (frames), dense enough for `moved_px` of motion."""
    k = int(min(most, max(1, math.ceil(moved_px / step_px))))
    if k == 1 or shutter <= 0:
        return [centre]
    return [centre + shutter * (i / (k - 1) - 0.5) for i in range(k)]


# -- light and camera ------------------------------------------------------------------
class Light:
    """Uneven room light (a window on one side, a gradient, a vignette), mains flicker (rolling bands),
    drifting brightness and white balance, and a webcam's auto-exposure that chases a mean brightness with lag.

    Split for speed: what varies over the frame is a full-frame gain (`fields`, x1/100), one per flicker phase
    (100 Hz light seen at 30 frames/s repeats every 3 frames); the renderer bakes it into the background once
    and applies it per frame only where something moved. What varies in time is global per channel: one lookup
    table per frame (`table`)."""

    PHASES = 3

    def __init__(self, width: int, height: int, strength: float, seed: int) -> None:
        rng = np.random.default_rng(seed + 171)
        self.k = strength
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        u, v = (xx + 0.5) / width, (yy + 0.5) / height
        self.side = -1.0 if rng.random() < 0.5 else 1.0  # window on the image's left or right
        wx = 0.0 if self.side < 0 else 1.0
        window = np.exp(-((u - wx) / rng.uniform(0.25, 0.5)) ** 2) * (1 - 0.4 * v)
        a = rng.uniform(0, 2 * math.pi)
        ramp = (u - 0.5) * math.cos(a) + (v - 0.5) * math.sin(a)
        vignette = (u - 0.5) ** 2 + (v - 0.5) ** 2
        field = np.clip(1 + strength * (0.6 * window - 0.2 + 0.3 * ramp - 0.8 * vignette), 0.2, 2.4)
        bands, phase = rng.uniform(1.5, 3.0), rng.uniform(0, 2 * math.pi)  # dark bands per frame height
        self.fields = []
        for i in range(self.PHASES):
            flicker = 1 + strength * 0.06 * np.sin(2 * math.pi * (v[:, :1] * bands + i / self.PHASES) + phase)
            self.fields.append(cv2.merge([np.round(field * flicker * 100).astype(np.uint8)] * 3))
        self.phase = rng.uniform(0, 2 * math.pi, 4)
        self.drift_s = rng.uniform(5, 12), rng.uniform(2, 4), rng.uniform(8, 16)
        # where the light comes from, for shading the fabrics (x right, y down, z towards the camera)
        d = np.array([self.side * rng.uniform(0.3, 0.8), -rng.uniform(0.2, 0.6), rng.uniform(0.6, 1.0)])
        self.direction = tuple(float(x) for x in d / np.linalg.norm(d))
        self.ae = 1.0
        self.ae_frame: int | None = None
        self._v = np.arange(256, dtype=np.float32)[:, None]

    def field(self, frame: int) -> np.ndarray:
        return self.fields[frame % self.PHASES]

    def gain_at(self, frame: int, x: float, y: float) -> float:
        f = self.field(frame)
        return float(f[min(max(int(y), 0), f.shape[0] - 1), min(max(int(x), 0), f.shape[1] - 1), 0]) / 100

    def gains(self, frame: int) -> np.ndarray:
        """Gain per channel (B, G, R) at this frame, before auto-exposure."""
        t, k, p = frame / FPS, self.k, self.phase
        d1, d2, d3 = self.drift_s
        gain = 1 + k * (0.18 * math.sin(2 * math.pi * t / d1 + p[0]) + 0.06 * math.sin(2 * math.pi * t / d2 + p[1]))
        warm = k * 0.10 * math.sin(2 * math.pi * t / d3 + p[2])  # white balance: warm <-> cool
        tint = k * 0.04 * math.sin(2 * math.pi * t / (d3 * 0.7) + p[3])  # green <-> magenta
        return gain * np.array([1 - warm, 1 + tint, 1 + warm], np.float32)

    def table(self, img: np.ndarray, frame: int, inverse: np.ndarray | None = None) -> np.ndarray:
        """(256, 1, 3) uint8 lookup table for this frame, auto-exposure included; img: lit by `field`, in the
        sensor's noise domain when `inverse` (256 floats) maps that back."""
        g = self.gains(frame)
        sample = img[8::16, 8::16]
        sample = inverse[sample] if inverse is not None else sample.astype(np.float32)
        lit = float((sample * g).mean()) + 1.0
        target = float(np.clip((110.0 / lit) ** 0.7, 0.6, 2.5))  # a webcam only half-corrects, and lags
        if self.ae_frame is not None and self.ae_frame == frame - 1:
            self.ae += 0.3 * (target - self.ae)
        else:
            self.ae = target
        self.ae_frame = frame
        v = inverse[:, None] if inverse is not None else self._v
        return np.round(np.clip(v * (g * self.ae), 0, 255)).astype(np.uint8).reshape(256, 1, 3)


class Sensor:
    """A webcam's noise: luma grain plus blotchy chroma noise, stronger in the dark (and, with the room
    light, amplified by the auto-exposure gain, which comes after it).

    Speed: the noise comes from a bank of precomputed fields cut at a random offset per frame (fresh normal
    noise costs ~10 ms a frame), and it is added with a saturating add and subtract in a domain that squeezes
    the darks (`curve`; `inverse` maps back), so the same noise there is ~2.7x stronger in black than in white."""

    PAD, BANKS = 32, 3
    C = 0.6  # curve(v) ~ (v/255 + C)^2: slope 0.55 in black, 1 at mid grey, 1.45 in white

    def __init__(self, width: int, height: int, sigma: float, seed: int) -> None:
        rng = np.random.default_rng(seed + 191)
        self.size = (width, height)
        h, w = height + self.PAD, width + self.PAD
        self.banks: list[tuple[np.ndarray, np.ndarray]] = []
        for _ in range(self.BANKS):
            luma = rng.standard_normal((h, w), np.float32)
            small = rng.standard_normal((h // 3 + 1, w // 3 + 1, 2), np.float32)
            chroma = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR) * 1.6  # ~unit std after smoothing
            cb, cr = chroma[..., 0], chroma[..., 1]
            n = np.stack([luma + 0.9 * cb, luma - 0.45 * (cb + cr), luma + 0.9 * cr], -1) * sigma
            self.banks.append((np.clip(np.round(n), 0, 255).astype(np.uint8),
                               np.clip(np.round(-n), 0, 255).astype(np.uint8)))
        v = np.arange(256, dtype=np.float64) / 255
        c, d = self.C, (1 + self.C) ** 2 - self.C ** 2
        self.curve = np.round(255 * ((v + c) ** 2 - c * c) / d).astype(np.uint8)
        self.inverse = np.clip(255 * (np.sqrt(v * d + c * c) - c), 0, 255).astype(np.float32)  # of the curve's y
        self.inverse_table = np.round(self.inverse).astype(np.uint8)

    def add(self, y: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noise added to an image in the curve's domain."""
        pos, neg = self.banks[int(rng.integers(self.BANKS))]
        dx, dy = (int(v) for v in rng.integers(0, self.PAD, 2))
        w, h = self.size
        return cv2.subtract(cv2.add(y, pos[dy:dy + h, dx:dx + w]), neg[dy:dy + h, dx:dx + w])

    def apply(self, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of an ordinary image."""
        return cv2.LUT(self.add(cv2.LUT(img, self.curve), rng), self.inverse_table)


def jpeg_round_trip(img: np.ndarray, quality: int) -> np.ndarray:
    """What an MJPG webcam sends: a JPEG per frame, chroma subsampled 4:2:0."""
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    if hasattr(cv2, "IMWRITE_JPEG_SAMPLING_FACTOR"):
        params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]
    ok, buf = cv2.imencode(".jpg", img, params)
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)
