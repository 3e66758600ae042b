"""Colour segmentation core: seed HSV, colour tables, and three equivalent filters.

* `method1`: the seed's scan: each pixel, filters in table order, first match wins.
* `method2`: the seed's OpenCV way: per filter, threshold H, S, V, AND, then
  `max` of draw values: the highest draw value wins where filters overlap.
* `LabelLut` (production): every one of the 2^24 colours classified once with
  the method-2 rule into a 16 MiB table; a frame is then one gather.

Labels are 1-based indices into the table (0 = no colour). The two precedence
rules agree whenever the table lists filters by descending draw value, as the
built-in tables do; `ColourTable.by_draw()` gives that order.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from graph.yamlfile import find_builtin_or_file, load_model

TABLE_DIR = Path(__file__).resolve().parent / "tables"
CACHE_DIR = Path(os.environ.get("EASYMOCAP_CACHE", Path.home() / ".cache" / "easymocap"))


class TableError(ValueError):
    """An invalid colour table: names the file and the filter."""


class Filter(BaseModel):
    model_config = ConfigDict(extra="forbid")
    colour: str
    draw: int = Field(ge=1, le=255)
    h: tuple[int, int]
    s: tuple[int, int] = (0, 255)
    v: tuple[int, int] = (0, 255)

    @field_validator("h")
    @classmethod
    def _hue(cls, h: tuple[int, int]) -> tuple[int, int]:
        if not all(0 <= x <= 360 for x in h):
            raise ValueError(f"hue range {list(h)} is outside 0-360")
        return h

    @field_validator("s", "v")
    @classmethod
    def _sv(cls, r: tuple[int, int]) -> tuple[int, int]:
        if not all(0 <= x <= 255 for x in r) or r[0] > r[1]:
            raise ValueError(f"range {list(r)} must be min <= max within 0-255")
        return r

    def hue_mask(self, h: np.ndarray) -> np.ndarray:
        lo, hi = self.h
        return (h >= lo) & (h <= hi) if lo <= hi else (h >= lo) | (h <= hi)

    def matches(self, h: int, s: int, v: int) -> bool:
        lo, hi = self.h
        hue_ok = lo <= h <= hi if lo <= hi else (h >= lo or h <= hi)
        return hue_ok and self.s[0] <= s <= self.s[1] and self.v[0] <= v <= self.v[1]


class ColourTable(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = "custom"
    filters: list[Filter] = Field(min_length=1, max_length=254)

    @model_validator(mode="after")
    def _unique(self) -> ColourTable:
        for key in ("colour", "draw"):
            vals = [getattr(f, key) for f in self.filters]
            dup = {x for x in vals if vals.count(x) > 1}
            if dup:
                raise ValueError(f"filters repeat {key} {sorted(dup)[0]!r}")
        return self

    @property
    def colours(self) -> list[str]:
        return [f.colour for f in self.filters]

    def by_draw(self) -> ColourTable:
        return ColourTable(name=self.name, filters=sorted(self.filters, key=lambda f: -f.draw))

    def draw_values(self) -> np.ndarray:
        """Label -> seed draw value (the seed's filtered image)."""
        return np.array([0, *[f.draw for f in self.filters]], np.uint8)

    def digest(self) -> str:
        return hashlib.sha1(self.model_dump_json().encode()).hexdigest()[:16]


def load_table(name_or_path: str | Path) -> ColourTable:
    """A built-in colour table (`seed`, `seed-demo`) or a YAML file."""
    path = find_builtin_or_file(name_or_path, TABLE_DIR, "colour table", TableError)
    return load_model(path, ColourTable, TableError)


# -- the seed's integer RGB -> HSV ------------------------------------------------
def _tdiv(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """C integer division (truncates toward zero), b > 0."""
    q = np.abs(a) // b
    return np.where(a < 0, -q, q)


def seed_hsv(bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """H 0-359 (int16), S and V 0-255 (uint8), with the seed's formula exactly."""
    b = bgr[..., 0].astype(np.int32)
    g = bgr[..., 1].astype(np.int32)
    r = bgr[..., 2].astype(np.int32)
    mx = np.maximum(np.maximum(r, g), b)
    mn = np.minimum(np.minimum(r, g), b)
    d = mx - mn
    safe = np.where(d == 0, 1, d)
    h = np.where(
        mx == r,
        (_tdiv(60 * (g - b), safe) + 360) % 360,
        np.where(mx == g, _tdiv(60 * (b - r), safe) + 120, _tdiv(60 * (r - g), safe) + 240),
    )
    h = np.where(d == 0, 0, h).astype(np.int16)
    s = np.where(mx == 0, 0, (255 * d) // np.maximum(mx, 1)).astype(np.uint8)
    return h, s, mx.astype(np.uint8)


def seed_hsv_pixel(r: int, g: int, b: int) -> tuple[int, int, int]:
    """The same formula for one pixel, written as the seed's C (the reference)."""

    def cdiv(a: int, q: int) -> int:
        return int(a / q) if a < 0 else a // q

    mx, mn = max(r, g, b), min(r, g, b)
    if mx == mn:
        h = 0
    elif mx == r:
        h = (cdiv(60 * (g - b), mx - mn) + 360) % 360
    elif mx == g:
        h = cdiv(60 * (b - r), mx - mn) + 120
    else:
        h = cdiv(60 * (r - g), mx - mn) + 240
    s = 0 if mx == 0 else (255 * (mx - mn)) // mx
    return h, s, mx


# -- method 1: scan every pixel, first filter that matches -----------------------
def method1(bgr: np.ndarray, table: ColourTable) -> np.ndarray:
    out = np.zeros(bgr.shape[:2], np.uint8)
    filters = list(enumerate(table.filters, start=1))
    height, width = out.shape
    rows = bgr.tolist()
    for y in range(height):
        row = rows[y]
        for x in range(width):
            b, g, r = row[x]
            h, s, v = seed_hsv_pixel(r, g, b)
            for index, f in filters:
                if f.matches(h, s, v):
                    out[y, x] = index
                    break
    return out


# -- method 2: OpenCV thresholds per layer, AND, max of draw values --------------
def method2_filter(h: np.ndarray, s: np.ndarray, v: np.ndarray, table: ColourTable) -> np.ndarray:
    """The filtering stage alone (HSV already computed): the seed's draw-value image."""
    out = np.zeros(h.shape, np.uint8)
    for f in table.filters:
        lo, hi = f.h
        if lo <= hi:
            hmask = cv2.inRange(h, lo, hi)
        else:
            hmask = cv2.bitwise_or(cv2.inRange(h, lo, 360), cv2.inRange(h, 0, hi))
        mask = cv2.bitwise_and(hmask, cv2.inRange(s, f.s[0], f.s[1]))
        mask = cv2.bitwise_and(mask, cv2.inRange(v, f.v[0], f.v[1]))
        out = cv2.max(out, cv2.bitwise_and(mask, np.full_like(mask, f.draw)))
    return out


def draw_to_labels(drawn: np.ndarray, table: ColourTable) -> np.ndarray:
    inverse = np.zeros(256, np.uint8)
    for i, f in enumerate(table.filters, start=1):
        inverse[f.draw] = i
    return cv2.LUT(drawn, inverse)


def method2(bgr: np.ndarray, table: ColourTable) -> np.ndarray:
    h, s, v = seed_hsv(bgr)
    return draw_to_labels(method2_filter(h, s, v, table), table)


# -- production: one 2^24-entry lookup -------------------------------------------
LUT_BAND_PX = 1 << 16  # pixels per band of rows that LabelLut indexes at a time: its buffers (0.75 MiB) stay in L2


class LabelLut:
    """Label of every 24-bit colour, by the method-2 rule (highest draw value wins)."""

    def __init__(self, table: ColourTable, cache: bool = True) -> None:
        self.table = table
        path = CACHE_DIR / f"lut-{table.digest()}.npy"
        lut = None
        if cache and path.is_file():
            try:
                lut = np.load(path)
                if lut.shape != (1 << 24,) or lut.dtype != np.uint8:
                    lut = None
            except (OSError, ValueError):
                lut = None
        if lut is None:
            lut = self._build(table)
            if cache:
                try:
                    CACHE_DIR.mkdir(parents=True, exist_ok=True)
                    tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
                    np.save(tmp, lut)
                    os.replace(tmp, path)
                except OSError:
                    pass
        self.lut = lut
        self._gather = LutGather()

    @staticmethod
    def _build(table: ColourTable) -> np.ndarray:
        lut = np.empty(1 << 24, np.uint8)
        chunk = 1 << 20
        codes = np.arange(chunk, dtype=np.uint32)
        for start in range(0, 1 << 24, chunk):
            c = codes + start
            # index layout = the BGRA pixel read as little-endian uint32: B | G<<8 | R<<16
            bgr = np.stack([c & 255, (c >> 8) & 255, (c >> 16) & 255], axis=-1).astype(np.uint8)
            lut[start:start + chunk] = method2(bgr[None], table)[0]
        return lut

    def __call__(self, bgr: np.ndarray) -> np.ndarray:
        return self._gather(self.lut, bgr)


class LutGather:
    """Looks every pixel of a BGR image up in a 2^24-entry table (`LabelLut`'s, or a followed copy of it).

    Per band of rows, the BGRA pixel read as little-endian uint32 is A<<24 | the index B|G<<8|R<<16; masked
    in place (uint32, vectorised) and gathered (np.take widens the index itself, in one pass). cvtColor's copy
    is vectorised, mixChannels' (into 8 bytes a pixel) is not; bands of LUT_BAND_PX pixels keep the buffers
    in L2: 0.1-0.2 ms per VGA frame less."""

    def __init__(self) -> None:
        self._bgra = np.empty((0, 0, 4), np.uint8)  # per band of rows: the BGRA pixels, then the index

    def __call__(self, lut: np.ndarray, bgr: np.ndarray) -> np.ndarray:
        height, width = bgr.shape[:2]
        rows = max(1, LUT_BAND_PX // max(width, 1))
        if self._bgra.shape[:2] != (rows, width):
            self._bgra = np.empty((rows, width, 4), np.uint8)
        out = np.empty((height, width), np.uint8)
        for y in range(0, height, rows):
            n = min(rows, height - y)
            index = cv2.cvtColor(bgr[y:y + n], cv2.COLOR_BGR2BGRA, dst=self._bgra[:n]).view(np.uint32)[..., 0]
            np.take(lut, np.bitwise_and(index, 0xFFFFFF, out=index), out=out[y:y + n])
        return out


def label_counts(labels: np.ndarray, table: ColourTable) -> dict[str, int]:
    counts = np.bincount(labels.ravel(), minlength=len(table.filters) + 1)
    return {f.colour: int(counts[i]) for i, f in enumerate(table.filters, start=1)}


# -- the room, learned ------------------------------------------------------------------
STILL_STEP = 2  # the room is learned at half resolution: a quarter of the work, and 2x2 averaging calms noise


# two seconds at 30 fps. 30 was measured on the corpus: better with the built-in filters (30.5 -> 26.2 deg), worse
# calibrated (22.8 -> 25.0), about even over every member-frame of both: not taken
SETTLE_FRAMES = 60


class RoomModel:
    """Which pixels show the room's own colour, unchanged for `settle` frames: a mug, a sofa, a poster.

    Learned on the colour image, not the labels: a red fabric passing over an orange cushion that the red
    filter also takes keeps its label, but not its colour, so the fabric is told from the cushion. Per pixel
    (at half resolution, 2x2 averaged) a background colour and a count: up by one while every channel stays
    within `tolerance` of it, down by two when not (a fabric passing clears it within frames); at zero the
    background is taken anew from the frame, so a changed light is learned again within `settle` frames.
    """

    def __init__(self, settle: int = SETTLE_FRAMES, tolerance: int = 28) -> None:
        self.settle = min(settle, 255)
        self.tolerance = tolerance
        self.background: np.ndarray | None = None
        self.count: np.ndarray | None = None

    def update(self, bgr: np.ndarray) -> np.ndarray:
        """This frame's still pixels, uint8 0/255 at half resolution (H // 2, W // 2); empty while learning
        is off (`settle` 0)."""
        if self.settle <= 0:
            return np.zeros((0, 0), np.uint8)
        h, w = bgr.shape[0] // STILL_STEP, bgr.shape[1] // STILL_STEP
        small = cv2.resize(bgr, (w, h), interpolation=cv2.INTER_AREA)
        if self.background is None or self.background.shape[:2] != (h, w):
            self.background = small
            self.count = np.zeros((h, w), np.uint8)
        # a channel off by more than the tolerance: the 3-channel verdict (a threshold gives compare's at a third
        # of its cost on 3 channels) packed as BGR565 is a nonzero 16-bit word (each 255 keeps its top bits): half
        # the cost of its grey, which said the same
        off = cv2.cvtColor(cv2.threshold(cv2.absdiff(small, self.background), self.tolerance, 255,
                                         cv2.THRESH_BINARY)[1], cv2.COLOR_BGR2BGR565)
        same = cv2.compare(off.view(np.uint16).reshape(h, w), 0, cv2.CMP_EQ)
        # down by two everywhere, then up by one from the old count where the same: no mask of the others
        count = cv2.subtract(self.count, 2)
        cv2.add(self.count, 1, dst=count, mask=same)
        self.count = count
        cv2.copyTo(small, cv2.compare(count, 0, cv2.CMP_EQ), self.background)
        return cv2.bitwise_and(same, cv2.compare(count, self.settle, cv2.CMP_GE))
