"""Learn a colour table from the actor: `python -m nodes.segment.calibrate FRAME|VIDEO|FOLDER ... [--out table.yaml]`.

A room is full of things of the markers' colours (a red flag, an orange cat, a
golden fringe, a green sofa), and shops sell very different shades under one
colour's name, so neither "the biggest blobs" nor fixed hues find the fabrics.
What does is the body model: it says how many fabrics of each colour there are
(full_body: red, blue, pink, yellow 2 each, green 1), how big each is against
the torso's, and which fabric hangs next to which (a chain: torso, upper arm,
forearm; torso, thigh, shin). So:

1. Saturated pixels are clustered (k-means on seed hue as a circle, S, V);
   touching clusters of like hue join (one fabric in light and shade), giving
   candidate blobs with their colour, size, shape and, from several frames,
   how much they move against the clip's still background.
2. Per frame, every solid blob may be the torso; around it the search picks,
   per colour, as many blobs of one colour as the body has fabrics of it, each
   of its member's size (against the torso's), within its reach, and close to
   the fabric its member hangs from. Colours are named by hue order (green,
   blue, pink, red, yellow around the hue circle), so a crimson red and a
   cerise pink are told apart by which is nearer the yellow, whatever the shop
   shades. A thing that is not on the body, the wrong size, or (in a clip in
   which the actor moves) still, loses to the fabric.
3. Over several frames the colours found must agree; the fabrics' pixels of
   every frame then give each colour the H, S and V bounds that best separate
   it (F1) from everything else in those frames, the other fabrics counting
   extra, so no filter takes another fabric's colour.

Without a body in view (fabrics laid out, one of each colour: the seed's own
real frame) it falls back to one solid blob per colour. When a colour is not
found it says so in one line (exit 2) and writes nothing.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from body.model import BodyError, BodyModel, load_body, wrap, wrap_array
from nodes.segment.core import ColourTable, Filter, LabelLut, label_counts, method2, seed_hsv

# A colour's name is its place on the hue circle: these centres (seed hue, degrees) fix the cyclic order,
# and, softly, the half-widths say where a shop's shade of that name can sit.
NAME_HUE = {"red": (0.0, 24.0), "yellow": (50.0, 20.0), "green": (122.0, 50.0), "blue": (210.0, 42.0),
            "pink": (318.0, 34.0)}
DRAW = {"blue": 200, "red": 160, "pink": 120, "yellow": 80, "green": 40}
# The README's layout: each fabric covers the middle of its member (not the joints), nearly its full width.
FABRIC_SPAN = (0.14, 0.86)
FABRIC_WIDTH = 0.92
IMAGE_EXTENSIONS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm"}
PART = 1.0  # penalty for taking a part of a blob rather than the whole: only where the whole does not fit
MISSING = 9.0  # penalty per fabric not found: a candidate must fit the body better than this to be taken


class CalibrationError(ValueError):
    """Calibration failed: one line saying which fabric was not found and what to do."""


# -- what the body model says ------------------------------------------------------------
@dataclass
class Piece:
    """One fabric the body model puts on a member, in body pixels (scale 1)."""

    member: str
    colour: str
    area: float
    aspect: float
    reach: float  # farthest its centre gets from the torso fabric's centre
    father: str | None  # the nearest marked member it hangs from
    gap: float  # the largest gap between it and its father's fabric
    anchor: tuple[float, float] = (0.0, 0.0)  # where its limb joins the torso (along, across the torso's axis,
    # from the torso fabric's centre; across > 0 on the actor's left)
    radius: float = 0.0  # the farthest its centre gets from that joint


@dataclass
class Layout:
    root: Piece
    pieces: dict[str, list[Piece]]  # colour -> its pieces, root's colour excluded

    @property
    def colours(self) -> list[str]:
        return [self.root.colour, *self.pieces]


def body_layout(body: BodyModel) -> Layout:
    """Expected fabric sizes, reaches and gaps from the body model's members."""
    members = body.members
    a, b = FABRIC_SPAN

    def fabric(name: str) -> tuple[float, float]:
        m = members[name]
        return m.length * (b - a), m.width * FABRIC_WIDTH

    root_name = body.root
    root = members[root_name]
    if root.colour is None:
        raise CalibrationError(f"body {body.name}: its root member {root_name} has no fabric colour; calibration "
                               "needs the torso's fabric")
    pieces: dict[str, list[Piece]] = {}
    root_piece = None
    for name, m in members.items():
        if m.colour is None:
            continue
        length, width = fabric(name)
        reach, chain, n = 0.0, [], name
        while members[n].father is not None:
            chain.append(n)
            n = members[n].father  # type: ignore[assignment]
        # from the torso fabric's centre out along the chain, each joint as far as it goes
        anchor, radius = (0.0, 0.0), 0.0
        for i, c in enumerate(reversed(chain)):
            mc = members[c]
            if i == 0:
                anchor = (mc.fixation - root.length * (a + b) / 2, mc.offset)
                reach += math.hypot(*anchor)
            else:
                reach += math.hypot(mc.fixation, mc.offset)
                radius += math.hypot(mc.fixation, mc.offset)
        centre = members[name].length * (a + b) / 2 if chain else 0.0
        reach += centre
        radius += centre
        father = members[name].father
        while father is not None and members[father].colour is None:
            father = members[father].father
        gap = 0.0
        if father is not None and father == members[name].father:
            f = members[father]
            along = max(0.0, m.fixation - f.length * b, f.length * a - m.fixation)
            across = max(0.0, abs(m.offset) - f.width * FABRIC_WIDTH / 2)
            gap = math.hypot(along, across) + m.length * a
        elif father is not None:
            gap = reach  # an unmarked member between: only the reach bounds it
        piece = Piece(name, m.colour, length * width, length / max(width, 1.0), reach, father, gap, anchor, radius)
        if name == root_name:
            root_piece = piece
        else:
            pieces.setdefault(m.colour, []).append(piece)
    assert root_piece is not None
    if root_piece.colour in pieces:
        raise CalibrationError(f"body {body.name}: the torso's colour {root_piece.colour} is used again; "
                               "calibration needs it on the torso alone")
    return Layout(root_piece, pieces)


# -- candidate blobs -----------------------------------------------------------------------
@dataclass
class Blob:
    index: np.ndarray  # flat pixel indices (the closed blob: folds and creases inside included)
    area: int
    centre: tuple[float, float]
    hue: float
    sat: float
    val: float
    length: float
    width: float
    solidity: float
    edge: bool
    moving: float = 0.0  # share of its pixels unlike the clip's still background
    box: tuple[int, int, int, int] = (0, 0, 0, 0)  # x0, y0, x1, y1 (exclusive)
    family: int = 0  # blobs cut from one piece share it: a part conflicts with the whole
    split: int = 0  # 0 for the whole piece
    outline: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))  # points on its edge
    axis: tuple[float, float] = (0.0, 1.0)  # its long axis (a unit vector, either way)

    def conflicts(self, other: Blob) -> bool:
        return self.family == other.family and (self.split == 0 or other.split == 0 or self.split != other.split)

    @property
    def aspect(self) -> float:
        return self.length / max(self.width, 1.0)


@dataclass
class Frame:
    """One analysed frame: its HSV planes, its candidate blobs and (after the search) what was found."""

    h: np.ndarray
    s: np.ndarray
    v: np.ndarray
    blobs: list[Blob]
    found: dict[str, list[int]] = field(default_factory=dict)  # colour -> blob numbers
    score: float = math.inf


def _colour_of(h: np.ndarray, s: np.ndarray, v: np.ndarray, idx: np.ndarray) -> tuple[float, float, float]:
    hh = np.radians(h.ravel()[idx].astype(np.float64))
    ss = s.ravel()[idx].astype(np.float64)
    w = ss + 1.0  # saturated pixels say more about the hue
    hue = math.degrees(math.atan2((np.sin(hh) * w).sum(), (np.cos(hh) * w).sum())) % 360
    return hue, float(np.median(ss)), float(np.median(v.ravel()[idx]))


def _blob(crop: np.ndarray, origin: tuple[int, int], hsv: tuple[np.ndarray, np.ndarray, np.ndarray],
          still: np.ndarray | None, family: int, split: int = 0) -> Blob:
    """A blob from its mask in a crop at `origin`: colour from its pixels, shape from its closed outline."""
    h, s, v = hsv
    height, width = h.shape
    x0, y0 = origin
    ys, xs = np.nonzero(crop)
    gy, gx = ys + y0, xs + x0
    idx = gy * width + gx
    closed = cv2.morphologyEx(crop, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    cy, cx = np.nonzero(closed)
    cy, cx = cy + y0, cx + x0
    inside = (cy >= 0) & (cx >= 0) & (cy < height) & (cx < width)
    cy, cx = cy[inside], cx[inside]
    full = cy * width + cx
    contours, _ = cv2.findContours(closed, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = np.concatenate(contours)[:, 0, :] + np.array([x0, y0])
    (_, _), (rw, rh), _ = cv2.minAreaRect(outline)
    hull = cv2.contourArea(cv2.convexHull(outline)) + 1.0
    step = max(1, len(outline) // 160)
    hue, sat, val = _colour_of(h, s, v, idx)
    moving = float(np.mean(still.ravel()[full] == 0)) if still is not None else 0.0
    edge = bool(gx.min() == 0 or gy.min() == 0 or gx.max() == width - 1 or gy.max() == height - 1)
    mx, my = float(cx.mean()), float(cy.mean())
    cov = np.cov(np.stack([cx - mx, cy - my]).astype(np.float64)) if len(cx) > 2 else np.eye(2)
    w, vec = np.linalg.eigh(cov)
    axis = (float(vec[0, 1]), float(vec[1, 1]))  # the long axis (largest eigenvalue last)
    return Blob(full, len(full), (mx, my), hue, sat, val, max(rw, rh) + 1, min(rw, rh) + 1,
                min(1.0, len(full) / hull), edge, moving,
                (int(cx.min()), int(cy.min()), int(cx.max()) + 1, int(cy.max()) + 1), family, split,
                outline[::step].astype(np.float32), axis)


def _parts(crop: np.ndarray, origin: tuple[int, int], hsv: tuple[np.ndarray, np.ndarray, np.ndarray],
           still: np.ndarray | None, whole: Blob, min_px: int, seed: int) -> list[Blob]:
    """A fabric in front of a thing of a like colour joins it: the blob's parts are candidates too (each in
    conflict with the whole). Two ways apart: its two main colours, if they fall into solid pieces (a scarlet
    forearm on a candy-apple cushion), and where it falls apart when thinned (a blurred edge, a thread)."""
    out: list[Blob] = []
    x0, y0 = origin
    ys, xs = np.nonzero(crop)
    h, s, _ = hsv
    width = h.shape[1]
    idx = (ys + y0) * width + xs + x0
    hh = np.radians(h.ravel()[idx].astype(np.float32))
    feats = np.stack([np.cos(hh) * 255 / 10, np.sin(hh) * 255 / 10, s.ravel()[idx] / 40], 1).astype(np.float32)
    rng = np.random.default_rng(seed)
    sample = feats[rng.choice(len(feats), min(len(feats), 2500), replace=False)]
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 1e-2)
    _, _, centres = cv2.kmeans(sample, 2, None, criteria, 1, cv2.KMEANS_PP_CENTERS)
    if np.linalg.norm(centres[0] - centres[1]) * 10 / 255 * 255 / 10 >= 1.0:  # ~6 degrees or 40 in S apart
        side = (((feats - centres[0]) ** 2).sum(1) > ((feats - centres[1]) ** 2).sum(1)).astype(np.uint8)
        for k in (0, 1):
            sel = np.zeros_like(crop)
            sel[ys[side == k], xs[side == k]] = 1
            sel = cv2.morphologyEx(sel, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
            n, cc, st, _ = cv2.connectedComponentsWithStats(sel, connectivity=8)
            for i in range(1, n):
                if st[i, cv2.CC_STAT_AREA] >= min_px and st[i, cv2.CC_STAT_AREA] <= 0.9 * whole.area:
                    out.append(_blob((cc == i).astype(np.uint8), origin, hsv, still, whole.family, 1))
    for r in (2, 3, 4):
        ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        n, cc, st, _ = cv2.connectedComponentsWithStats(cv2.erode(crop, ker), connectivity=8)
        big = [i for i in range(1, n) if st[i, cv2.CC_STAT_AREA] >= min_px / 3]
        if len(big) < 2:
            continue
        grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 3, 2 * r + 3))
        for i in big:
            part = cv2.dilate((cc == i).astype(np.uint8), grow) & crop
            if np.count_nonzero(part) >= min_px:
                out.append(_blob(part, origin, hsv, still, whole.family, 2))
        break
    return out


def _saturated(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    chroma = v.astype(np.uint16) * s // 255
    return (s >= 60) & (chroma >= 22)


def candidates(bgr: np.ndarray, hsv: tuple[np.ndarray, np.ndarray, np.ndarray], clusters: int = 16,
               min_px: int = 150, still: np.ndarray | None = None, seed: int = 0) -> list[Blob]:
    """Blobs of one colour: k-means clusters' connected pieces, like-hued touching pieces joined."""
    h, s, v = hsv
    height, width = h.shape
    mask = _saturated(h, s, v)
    n_sat = int(np.count_nonzero(mask))
    if n_sat < min_px:
        return []
    hh = np.radians(h[mask].astype(np.float32))
    feats = np.stack([2 * np.cos(hh), 2 * np.sin(hh), s[mask] / 255 * 1.5, v[mask] / 255], axis=1)
    feats = feats.astype(np.float32)
    rng = np.random.default_rng(seed)
    sample = feats[rng.choice(n_sat, min(n_sat, 12000), replace=False)]
    k = min(clusters, len(sample))
    cv2.setRNGSeed(seed)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    _, _, centres = cv2.kmeans(sample, k, None, criteria, 2, cv2.KMEANS_PP_CENTERS)
    # nearest centre of every saturated pixel: |f|^2 - 2 f.c + |c|^2, the first term is the same for all
    d = centres @ feats.T * -2 + (centres ** 2).sum(1)[:, None]
    cluster = np.zeros((height, width), np.uint8)
    cluster[mask] = np.argmin(d, axis=0).astype(np.uint8) + 1
    # connected pieces of each cluster, numbered across clusters
    comp = np.zeros((height, width), np.int32)
    n_comp = 0
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    for c in range(1, k + 1):
        member = (cluster == c).astype(np.uint8)
        # pieces are cut where they hang together by a thread (a fabric's blurred edge meeting a wall of its
        # colour), then the cut pixels go back to the piece beside them
        core = cv2.erode(member, cross)
        n, cc = cv2.connectedComponents(core, connectivity=4, ltype=cv2.CV_32S)
        if n > 1:
            grown = cv2.dilate(cc.astype(np.float32), cross).astype(np.int32)
            cc = np.where(core > 0, cc, np.where(member > 0, grown, 0))
            sel = cc > 0
            comp[sel] = cc[sel] + n_comp
            n_comp += n - 1
    if n_comp == 0:
        return []
    flat = comp.ravel()
    counts = np.bincount(flat, minlength=n_comp + 1)
    hs = np.radians(h.ravel().astype(np.float64))
    cs = np.bincount(flat, np.cos(hs), n_comp + 1)
    sn = np.bincount(flat, np.sin(hs), n_comp + 1)
    smean = np.bincount(flat, s.ravel().astype(np.float64), n_comp + 1) / np.maximum(counts, 1)
    hmean = np.degrees(np.arctan2(sn, cs)) % 360
    # pieces that touch (or nearly: a crease between) and look alike join
    parent = np.arange(n_comp + 1)

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    pairs = set()
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = comp[: height - dy, max(0, -dx): width - max(0, dx)]
        b = comp[dy:, max(0, dx): width - max(0, -dx)]
        sel = (a != b) & (a > 0) & (b > 0)
        if sel.any():
            code = np.unique(a[sel].astype(np.int64) * (n_comp + 1) + b[sel])
            pairs.update(zip((code // (n_comp + 1)).tolist(), (code % (n_comp + 1)).tolist(), strict=True))
    # joined by their groups' mean colours, most alike first, so a blend along an edge cannot chain an
    # orange wall to a yellow fabric
    gsum = {i: (cs[i], sn[i], counts[i] * smean[i], float(counts[i])) for i in range(n_comp + 1)}

    def stats(r: int) -> tuple[float, float]:
        c, sn_, ss, n = gsum[r]
        return math.degrees(math.atan2(sn_, c)) % 360, ss / max(n, 1.0)

    def dist(i: int, j: int) -> float:
        return math.hypot(wrap(hmean[i] - hmean[j]) / 14, (smean[i] - smean[j]) / 70)

    for i, j in sorted(pairs, key=lambda p: dist(*p)):
        if dist(i, j) >= 1.0:
            break
        ri, rj = find(i), find(j)
        if ri == rj:
            continue
        (hi_, si_), (hj_, sj_) = stats(ri), stats(rj)
        if math.hypot(wrap(hi_ - hj_) / 12, (si_ - sj_) / 60) >= 1.0:
            continue
        lo, hi = min(ri, rj), max(ri, rj)
        parent[hi] = lo
        gsum[lo] = tuple(a + b for a, b in zip(gsum[lo], gsum[hi], strict=True))  # type: ignore[assignment]
    roots = np.array([find(i) for i in range(n_comp + 1)])
    group = roots[flat]
    gcount = np.bincount(group, minlength=n_comp + 1)
    gcount[0] = 0
    keep = np.flatnonzero(gcount >= min_px)
    blobs: list[Blob] = []
    if not len(keep):
        return blobs
    order = np.argsort(group, kind="stable")
    starts = np.searchsorted(group[order], keep)
    for g, st in zip(keep.tolist(), starts.tolist(), strict=True):
        idx = order[st: st + gcount[g]]
        ys, xs = np.divmod(idx, width)
        x0, y0 = int(xs.min()) - 3, int(ys.min()) - 3
        crop = np.zeros((int(ys.max()) - y0 + 4, int(xs.max()) - x0 + 4), np.uint8)
        crop[ys - y0, xs - x0] = 1
        whole = _blob(crop, (x0, y0), hsv, still, len(blobs))
        blobs.append(whole)
        if whole.area < 3 * min_px:
            continue
        blobs.extend(_parts(crop, (x0, y0), hsv, still, whole, min_px, seed))
    return blobs


# -- the body search -------------------------------------------------------------------------
def _hue_prior(colour: str, hue: float) -> float:
    centre, half = NAME_HUE.get(colour, (hue, 180.0))
    out = max(0.0, abs(wrap(hue - centre)) - half)
    return (out / 8) ** 2


def _alike(a: Blob, b: Blob) -> float:
    """How far apart two blobs are in colour (0 = the same cloth); > 1: not one cloth."""
    return math.hypot(wrap(a.hue - b.hue) / 10, (a.sat - b.sat) / 60)


def _distinct(a: Blob, b: Blob) -> bool:
    return math.hypot(wrap(a.hue - b.hue) / 7, (a.sat - b.sat) / 55) >= 1.0


def _size_pen(blob: Blob, piece: Piece, scale: float) -> float:
    e = math.log(blob.area / (piece.area * scale * scale))
    # smaller than the model: turned away, foreshortened, folded; larger: only a little (merged edges)
    return 3 * max(0.0, e - math.log(1.9)) ** 2 + 3 * max(0.0, math.log(0.22) - e) ** 2


def _shape_pen(blob: Blob, piece: Piece) -> float:
    # a limb's fabric is long (unless pointed at the camera) and solid; a ball, a fringe or a plant are not
    p = 4 * max(0.0, 0.72 - blob.solidity) ** 2 * 10
    p += 0.8 * max(0.0, math.log(min(piece.aspect, 2.0)) - math.log(blob.aspect))
    p += 2.0 if blob.edge else 0.0
    return p


def _blob_pen(blob: Blob, piece: Piece, root: Blob, scale: float, moving_body: float) -> float:
    d = math.dist(blob.centre, root.centre) / (scale * piece.reach + 10)
    p = _size_pen(blob, piece, scale) + _shape_pen(blob, piece) + 8 * max(0.0, d - 1.25) ** 2
    # when the torso moves (a walk, a turn), its limbs move too; a thing that stays put is the room's
    p += 4 * moving_body * max(0.0, 0.5 - blob.moving)
    return p + (PART if blob.split else 0.0)


def _gap_pen(gap: float, piece: Piece, scale: float) -> float:
    allow = 1.5 * piece.gap * scale + 6
    return 3 * max(0.0, (gap - allow) / (20 * scale + 4)) ** 2


def _root_pen(blob: Blob, root: Piece) -> float:
    p = _hue_prior(root.colour, blob.hue) + 30 * max(0.0, 0.75 - blob.solidity) ** 2
    p += 2 * max(0.0, abs(math.log(blob.aspect / root.aspect)) - math.log(1.9)) ** 2
    return p + (3.0 if blob.edge else 0.0) + (PART if blob.split else 0.0)


@dataclass
class Found:
    score: float
    root: int
    groups: dict[str, tuple[int, ...]]  # colour -> blobs, in the order of layout.pieces[colour]


def _gap_matrix(blobs: list[Blob], ids: list[int], cap: float, cache: dict[tuple[int, int], float]) -> np.ndarray:
    """Shortest distance between the outlines of every two of the given blobs, up to `cap`."""
    n = len(ids)
    out = np.full((n, n), float(cap))
    np.fill_diagonal(out, 0.0)
    boxes = np.array([blobs[i].box for i in ids], np.float64)
    for a in range(n):
        x0, y0, x1, y1 = boxes[a]
        dx = np.maximum(0, np.maximum(boxes[:, 0] - x1, x0 - boxes[:, 2]))
        dy = np.maximum(0, np.maximum(boxes[:, 1] - y1, y0 - boxes[:, 3]))
        todo = [b for b in np.flatnonzero(np.hypot(dx, dy) < cap).tolist() if b > a]
        missing = [b for b in todo if (ids[a], ids[b]) not in cache]
        if missing:
            pts = [blobs[ids[b]].outline for b in missing]
            owner = np.repeat(np.arange(len(missing)), [len(p) for p in pts])
            allp = np.concatenate(pts)
            d = np.sqrt(((blobs[ids[a]].outline[:, None, :] - allp[None, :, :]) ** 2).sum(-1)).min(0)
            best = np.full(len(missing), np.inf)
            np.minimum.at(best, owner, d)
            for b, g in zip(missing, best.tolist(), strict=True):
                cache[(ids[a], ids[b])] = cache[(ids[b], ids[a])] = max(0.0, g - 1.0)
        for b in todo:
            out[a, b] = out[b, a] = min(cap, cache[(ids[a], ids[b])])
    return out


class _Pairs:
    """Colour likeness and conflicts of every two blobs, as matrices."""

    def __init__(self, blobs: list[Blob]) -> None:
        hue = np.array([b.hue for b in blobs])
        sat = np.array([b.sat for b in blobs])
        fam = np.array([b.family for b in blobs])
        split = np.array([b.split for b in blobs])
        dh = np.abs((hue[:, None] - hue[None, :] + 180) % 360 - 180)
        ds = np.abs(sat[:, None] - sat[None, :])
        self.alike = np.hypot(dh / 10, ds / 60)  # < 1: may be one cloth
        self.distinct = np.hypot(dh / 7, ds / 55) >= 1.0  # two colours a filter can tell apart
        self.conflict = (fam[:, None] == fam[None, :]) & ((split[:, None] == 0) | (split[None, :] == 0)
                                                          | (split[:, None] != split[None, :]))


def search(blobs: list[Blob], layout: Layout, shape: tuple[int, int], moving_clip: bool = False,
           torsos: int = 5, per_colour: int = 6, pool: int = 12) -> Found | None:
    """The best body made of these blobs: a torso and, per colour, its fabrics (or none: MISSING each)."""
    height, width = shape
    frame_px = height * width
    root = layout.root
    if not blobs:
        return None
    pairs = _Pairs(blobs)
    cands = [i for i, b in enumerate(blobs) if 0.003 * frame_px <= b.area <= 0.3 * frame_px and b.solidity >= 0.55]
    cands.sort(key=lambda i: _root_pen(blobs[i], root) - 0.5 * math.log(blobs[i].area))
    best: Found | None = None
    gap_cache: dict[tuple[int, int], float] = {}
    names = list(layout.pieces)
    name_order = _rotate(sorted(layout.colours, key=lambda c: NAME_HUE.get(c, (0.0, 0.0))[0]), root.colour)
    max_reach = max(p.reach for ps in layout.pieces.values() for p in ps)
    max_gap = max(p.gap for ps in layout.pieces.values() for p in ps)
    for ti in cands[:torsos]:
        torso = blobs[ti]
        t_pen = _root_pen(torso, root)
        if best is not None and t_pen >= best.score:
            continue
        scale = math.sqrt(torso.area / root.area)
        moving_body = min(1.0, 2 * torso.moving) if moving_clip else 0.0
        far = max_reach * scale * 1.4 + 20
        near = [i for i, b in enumerate(blobs) if not pairs.conflict[ti, i] and pairs.distinct[ti, i]
                and 0.03 * torso.area <= b.area <= 1.3 * torso.area and b.solidity >= 0.35
                and math.dist(b.centre, torso.centre) <= far]
        if not near:
            continue
        ids = [ti, *near]
        at = {b: k for k, b in enumerate(ids)}
        gaps = _gap_matrix(blobs, ids, 1.5 * max_gap * scale + 6 + 60 * scale + 12, gap_cache)
        ok = pairs.distinct[np.ix_(ids, ids)].copy()
        ok[:, 0] = True
        np.fill_diagonal(ok, False)
        # the nearest fabric of another colour: the most its father's fabric can be (refined in _chain_pen)
        attached = np.where(ok, gaps, np.inf).min(axis=1)
        options: dict[str, list[tuple[float, tuple[int, ...], float]]] = {}
        for c in names:
            pieces = layout.pieces[c]
            single = {}
            for i in near:
                if _hue_prior(c, blobs[i].hue) < 4:
                    single[i] = min(_blob_pen(blobs[i], p, torso, scale, moving_body)
                                    + _gap_pen(attached[at[i]], p, scale) for p in pieces)
            chosen = sorted(single, key=single.__getitem__)[:pool]
            opts = []
            for combo in itertools.combinations(chosen, len(pieces)):
                if any(pairs.conflict[a, b] or pairs.alike[a, b] > 1.0 for a, b in itertools.combinations(combo, 2)):
                    continue
                bs = [blobs[i] for i in combo]
                like = max((pairs.alike[a, b] for a, b in itertools.combinations(combo, 2)), default=0.0)
                hue = _group_hue(bs)
                base = _hue_prior(c, hue) + 2 * like ** 2
                for perm in itertools.permutations(range(len(pieces))):
                    pen = base + sum(_blob_pen(bs[k], pieces[perm[k]], torso, scale, moving_body)
                                     + _gap_pen(attached[at[combo[k]]], pieces[perm[k]], scale)
                                     for k in range(len(bs)))
                    if pen < MISSING * len(pieces):
                        opts.append((pen, tuple(combo[k] for k in perm), hue))
            opts.sort(key=lambda o: o[0])
            kept, seen = [], set()  # the best few groups, one per set of blobs
            for o in opts:
                key = frozenset(o[1])
                if key not in seen:
                    seen.add(key)
                    kept.append(o)
                    if len(kept) >= per_colour:
                        break
            options[c] = kept
        # every choice of one group (or none) per colour: no blob twice, distinct colours, in hue order
        combos = []
        for choice in itertools.product(*[[None, *options[c]] for c in names]):
            pen = t_pen + sum(MISSING * len(layout.pieces[c]) if o is None else o[0]
                              for c, o in zip(names, choice, strict=True))
            if best is not None and pen >= best.score:
                continue
            groups = {c: o for c, o in zip(names, choice, strict=True) if o is not None}
            members = [i for o in groups.values() for i in o[1]]
            if any(pairs.conflict[a, b] for a, b in itertools.combinations(members, 2)):
                continue
            heads = [o[1][0] for o in groups.values()]
            if any(not pairs.distinct[a, b] for a, b in itertools.combinations(heads, 2)):
                continue
            hues = {c: o[2] for c, o in groups.items()}
            seq = [(hues[c] - torso.hue) % 360 for c in name_order[1:] if c in hues]
            if any(b <= a for a, b in itertools.pairwise(seq)):
                continue
            combos.append((pen, {c: o[1] for c, o in groups.items()}))
        combos.sort(key=lambda x: x[0])
        for pen, groups in combos[:30]:
            exact = pen + _chain_pen(groups, layout, ti, gaps, at, attached, scale)
            if best is None or exact < best.score:
                best = Found(exact, ti, groups)
    return best


def _rotate(order: list[str], first: str) -> list[str]:
    k = order.index(first)
    return order[k:] + order[:k]


def _group_hue(bs: list[Blob]) -> float:
    w = [b.area for b in bs]
    x = sum(wi * math.cos(math.radians(b.hue)) for wi, b in zip(w, bs, strict=True))
    y = sum(wi * math.sin(math.radians(b.hue)) for wi, b in zip(w, bs, strict=True))
    return math.degrees(math.atan2(y, x)) % 360


def _chain_pen(groups: dict[str, tuple[int, ...]], layout: Layout, ti: int, gaps: np.ndarray, at: dict[int, int],
               attached: np.ndarray, scale: float) -> float:
    """The optimistic gaps (to any fabric) replaced by the gaps to each member's own father's fabric."""
    where = {layout.root.member: ti}
    piece_of = {}
    for c, ids in groups.items():
        for p, i in zip(layout.pieces[c], ids, strict=True):
            where[p.member] = i
            piece_of[p.member] = p
    pen = 0.0
    for member, p in piece_of.items():
        i = where[member]
        pen -= _gap_pen(attached[at[i]], p, scale)
        if p.father in where:
            pen += _gap_pen(gaps[at[i], at[where[p.father]]], p, scale)
    return pen


def swatches(blobs: list[Blob], colours: list[str], shape: tuple[int, int]) -> dict[str, int] | None:
    """Fabrics laid out with no body: one solid blob per colour, in hue order, each the only one of its colour."""
    frame_px = shape[0] * shape[1]
    ok = [i for i, b in enumerate(blobs) if not b.edge and b.split == 0 and b.solidity >= 0.6
          and 0.004 * frame_px <= b.area <= 0.2 * frame_px]
    order = sorted(colours, key=lambda c: NAME_HUE.get(c, (0.0, 0.0))[0])
    pools = {c: sorted((i for i in ok if _hue_prior(c, blobs[i].hue) < 4), key=lambda i: -blobs[i].area)[:5]
             for c in order}
    best, best_pen = None, math.inf
    for choice in itertools.product(*[pools[c] for c in order]):
        if len(set(choice)) < len(choice):
            continue
        bs = [blobs[i] for i in choice]
        seq = [(b.hue - bs[0].hue) % 360 for b in bs]
        if any(b <= a for a, b in itertools.pairwise(seq)):
            continue
        if any(not _distinct(a, b) for a, b in itertools.combinations(bs, 2)):
            continue
        areas = [b.area for b in bs]
        if max(areas) > 6 * min(areas):
            continue
        pen = sum(_hue_prior(c, b.hue) for c, b in zip(order, bs, strict=True))
        pen -= 0.5 * sum(math.log(a) for a in areas)
        if pen < best_pen:
            best, best_pen = dict(zip(order, choice, strict=True)), pen
    if best is None:
        return None
    for c, i in best.items():  # a second piece of one colour means a body's pair, not a swatch
        if any(j != i and _alike(blobs[j], blobs[i]) < 0.8 and blobs[j].area >= 0.3 * blobs[i].area for j in ok):
            return None
    return best


# -- several frames -----------------------------------------------------------------------------
def _still_background(frames: list[np.ndarray]) -> np.ndarray | None:
    """Per-pixel median of the clip (at most 15 frames, half size): what does not move."""
    if len(frames) < 5:
        return None
    pick = np.linspace(0, len(frames) - 1, min(15, len(frames))).round().astype(int)
    small = np.stack([cv2.resize(frames[i], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA) for i in pick])
    return np.median(small, axis=0).astype(np.uint8)


def _still_mask(bgr: np.ndarray, background: np.ndarray) -> np.ndarray:
    """1 where the frame looks like the still background, 0 where something moved (full size)."""
    small = cv2.resize(bgr, (background.shape[1], background.shape[0]), interpolation=cv2.INTER_AREA)
    diff = cv2.absdiff(small, background).max(axis=2)
    still = (diff < 28).astype(np.uint8)
    return cv2.resize(still, (bgr.shape[1], bgr.shape[0]), interpolation=cv2.INTER_NEAREST)


def _missing_line(colours: list[str], layout: Layout) -> str:
    parts = []
    for c in colours:
        members = [layout.root.member] if c == layout.root.colour else [p.member for p in layout.pieces[c]]
        parts.append(f"{c} ({', '.join(m.replace('_', ' ') for m in members)})")
    what = " and ".join(parts)
    return (f"no {what} fabric found: have every fabric wholly in view and lit, none touching a thing of its "
            "colour, or calibrate from a few seconds of you moving (calibrate clip.avi --frames 60)")


def calibrate(frames: np.ndarray | Sequence[np.ndarray], body: BodyModel | str = "full_body", *,
              clusters: int = 16, min_fraction: float = 0.0005, analyse: int = 8, seed: int = 0) -> ColourTable:
    """A colour table with exactly the body's colours, from one frame or a clip of the actor (see module doc)."""
    analysed, colours = find_fabrics(frames, body, clusters=clusters, min_fraction=min_fraction, analyse=analyse,
                                     seed=seed)
    return fit_table(analysed, colours)


def find_fabrics(frames: np.ndarray | Sequence[np.ndarray], body: BodyModel | str = "full_body", *,
                 clusters: int = 16, min_fraction: float = 0.0005, analyse: int = 8,
                 seed: int = 0) -> tuple[list[Frame], list[str]]:
    """The analysed frames, each with the blobs found per colour, and the body's colours."""
    if isinstance(frames, np.ndarray) and frames.ndim == 3:
        frames = [frames]
    frames = list(frames)
    if not frames:
        raise CalibrationError("no frames to calibrate from")
    model = load_body(body) if isinstance(body, str) else body
    layout = body_layout(model)
    background = _still_background(frames)
    pick = np.linspace(0, len(frames) - 1, min(analyse, len(frames))).round().astype(int)
    shape = frames[0].shape[:2]
    min_px = max(40, int(min_fraction * shape[0] * shape[1]))
    analysed: list[Frame] = []
    for i in sorted(set(pick.tolist())):
        bgr = frames[i]
        if bgr.shape[:2] != shape:
            raise CalibrationError("the frames differ in size: give frames of one camera")
        hsv = seed_hsv(bgr)
        still = _still_mask(bgr, background) if background is not None else None
        blobs = candidates(bgr, hsv, clusters, min_px, still, seed)
        fr = Frame(*hsv, blobs)
        found = search(blobs, layout, shape, background is not None)
        if found is not None:
            fr.found = {layout.root.colour: [found.root], **{c: list(g) for c, g in found.groups.items()}}
            fr.score = found.score
        analysed.append(fr)
    colours = layout.colours
    _agree(analysed, colours)
    counts = {c: sum(1 for f in analysed if c in f.found) for c in colours}
    need = max(1, math.ceil(0.25 * len(analysed)))
    missing = [c for c in colours if counts[c] < need]
    if missing:
        # no body? fabrics laid out one per colour (the seed's real frame)
        laid = [swatches(f.blobs, colours, shape) for f in analysed]
        if all(x is not None for x in laid):
            for f, x in zip(analysed, laid, strict=True):
                f.found = {c: [i] for c, i in x.items()}  # type: ignore[union-attr]
        else:
            raise CalibrationError(_missing_line(missing, layout))
    return analysed, colours


def _agree(analysed: list[Frame], colours: list[str]) -> None:
    """Drop, per colour, the frames whose find disagrees with the others' (a thing taken for a fabric once)."""
    if len(analysed) < 3:
        return
    for c in colours:
        hues = [(f, _group_hue([f.blobs[i] for i in f.found[c]])) for f in analysed if c in f.found]
        if len(hues) < 3:
            continue
        ref = np.radians([h for _, h in hues])
        centre = math.degrees(math.atan2(np.sin(ref).sum(), np.cos(ref).sum()))
        med = float(np.median(np.abs(wrap_array(np.array([h for _, h in hues]) - centre))))
        for f, h in hues:
            if abs(wrap(h - centre)) > max(12.0, 3 * med):
                del f.found[c]


# -- the filters --------------------------------------------------------------------------------
S_BIN, V_BIN = 4, 4


def _codes(f: Frame) -> np.ndarray:
    return (f.h.astype(np.int32).ravel() * (256 // S_BIN) + (f.s.ravel() >> 2)) * (256 // V_BIN) + (f.v.ravel() >> 2)


def fit_table(analysed: list[Frame], colours: list[str], other_weight: float = 4.0) -> ColourTable:
    """Per colour, the H/S/V box that best separates its fabrics' pixels from the rest of the frames (F1)."""
    used = [f for f in analysed if f.found]
    complete = [f for f in used if all(c in f.found for c in colours)]
    if complete:
        used = complete
    nbins = 360 * (256 // S_BIN) * (256 // V_BIN)
    hist_all = np.zeros(nbins, np.float64)
    hist_pos = {c: np.zeros(nbins, np.float64) for c in colours}
    hist_ring = np.zeros(nbins, np.float64)
    ring_k = np.ones((5, 5), np.uint8)
    for f in used:
        codes = _codes(f)
        hist_all += np.bincount(codes, minlength=nbins)
        fabric = np.zeros(f.h.size, np.uint8)
        for c, ids in f.found.items():
            for i in ids:
                idx = f.blobs[i].index
                fabric[idx] = 1
                hist_pos[c] += np.bincount(codes[idx], minlength=nbins)
        fabric2 = fabric.reshape(f.h.shape)
        ring = (cv2.dilate(fabric2, ring_k) > 0) & (fabric2 == 0)  # fabric edges: neither fabric nor room
        hist_ring += np.bincount(codes[ring.ravel()], minlength=nbins)
    shape3 = (360, 256 // S_BIN, 256 // V_BIN)
    pos_total = sum(hist_pos.values())
    filters = []
    for c in colours:
        pos = hist_pos[c]
        if pos.sum() == 0:
            continue
        neg = hist_all - pos_total - hist_ring + other_weight * (pos_total - pos)
        filters.append(_best_box(c, pos.reshape(shape3), np.maximum(neg, 0).reshape(shape3)))
    taken: set[int] = set()
    for f in filters:
        draw = DRAW.get(f.colour, 250)
        while draw in taken:
            draw -= 1
        taken.add(draw)
        f.draw = draw
    return ColourTable(name="calibrated", filters=filters).by_draw()


def _weighted_percentile(hist: np.ndarray, qs: Sequence[float]) -> list[int]:
    cdf = np.cumsum(hist)
    return [int(np.searchsorted(cdf, q / 100 * cdf[-1])) for q in qs]


def _best_box(colour: str, pos: np.ndarray, neg: np.ndarray) -> Filter:
    """Exhaustive over S/V bounds (from the fabric's percentiles) and every hue interval around its hue."""
    ph = pos.sum(axis=(1, 2))
    hues = np.radians(np.arange(360))
    centre = int(round(math.degrees(math.atan2((ph * np.sin(hues)).sum(), (ph * np.cos(hues)).sum())))) % 360
    ps, pv = pos.sum(axis=(0, 2)), pos.sum(axis=(0, 1))
    s_lo = sorted({max(0, b - 2) for b in _weighted_percentile(ps, (0.5, 2, 5, 10, 20, 30))})
    s_hi = sorted({63, min(63, _weighted_percentile(ps, (99.5,))[0] + 3)})
    v_lo = sorted({max(0, b - 2) for b in _weighted_percentile(pv, (0.5, 2, 5, 10, 20))})
    v_hi = sorted({63, min(63, _weighted_percentile(pv, (99.5,))[0] + 10)})
    # suffix sums over S and V: count(s >= a, v >= b) per hue
    cp = pos[:, ::-1, ::-1].cumsum(1).cumsum(2)[:, ::-1, ::-1]
    cn = neg[:, ::-1, ::-1].cumsum(1).cumsum(2)[:, ::-1, ::-1]
    cp = np.pad(cp, ((0, 0), (0, 1), (0, 1)))
    cn = np.pad(cn, ((0, 0), (0, 1), (0, 1)))
    total = pos.sum()
    span = 70
    rolled = (np.arange(centre - span, centre + span + 1)) % 360
    best = (-1.0, None)
    for a, b, lo_v, hi_v in itertools.product(s_lo, s_hi, v_lo, v_hi):
        if b < a or hi_v < lo_v:
            continue
        tp_h = cp[:, a, lo_v] - cp[:, b + 1, lo_v] - cp[:, a, hi_v + 1] + cp[:, b + 1, hi_v + 1]
        fp_h = cn[:, a, lo_v] - cn[:, b + 1, lo_v] - cn[:, a, hi_v + 1] + cn[:, b + 1, hi_v + 1]
        tp_c = np.concatenate([[0], np.cumsum(tp_h[rolled])])
        fp_c = np.concatenate([[0], np.cumsum(fp_h[rolled])])
        lo = np.arange(0, span + 1)[:, None]  # interval [lo, hi] in rolled positions, around the centre
        hi = np.arange(span, 2 * span + 1)[None, :]
        tp = tp_c[hi + 1] - tp_c[lo]
        fp = fp_c[hi + 1] - fp_c[lo]
        f1 = 2 * tp / (total + tp + fp)
        k = int(np.argmax(f1))
        if f1.flat[k] > best[0] + 1e-4:
            li, hj = divmod(k, f1.shape[1])
            best = (float(f1.flat[k]), (int(rolled[li]), int(rolled[span + hj]), a, b, lo_v, hi_v))
    assert best[1] is not None
    h0, h1, a, b, lo_v, hi_v = best[1]
    return Filter(colour=colour, draw=1, h=(h0, h1), s=(a * S_BIN, min(255, b * S_BIN + S_BIN - 1)),
                  v=(lo_v * V_BIN, min(255, hi_v * V_BIN + V_BIN - 1)))


# -- the command line ---------------------------------------------------------------------------
def read_frames(paths: Sequence[Path], limit: int) -> list[np.ndarray]:
    """Images, image folders and video files, in order; at most `limit` frames from each video or folder."""
    out: list[np.ndarray] = []
    for path in paths:
        if path.is_dir():
            files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS)
            if not files:
                raise CalibrationError(f"{path}: the folder has no images (PNG, JPEG)")
            for p in files[:limit]:
                out.append(_read_image(p))
        elif path.suffix.lower() in IMAGE_EXTENSIONS:
            out.append(_read_image(path))
        else:
            if not path.is_file():
                raise CalibrationError(f"{path}: no such file (give a frame, a folder of frames or a video)")
            cap = cv2.VideoCapture(str(path))
            n = 0
            while n < limit:
                ok, img = cap.read()
                if not ok:
                    break
                out.append(img)
                n += 1
            cap.release()
            if n == 0:
                raise CalibrationError(f"{path}: not an image or a video OpenCV can read (give a PNG or JPEG "
                                       "frame, or an MP4/AVI clip)")
    return out


def _read_image(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR) if path.is_file() else None
    if img is None:
        raise CalibrationError(f"{path}: not a readable image (give a PNG or JPEG frame)")
    return img


def write_atomic(path: Path, text: str) -> None:
    """Whole or not at all: a temporary file beside it, then one rename."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nodes.segment.calibrate", description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", type=Path, nargs="+", metavar="FRAME|VIDEO|FOLDER",
                    help="a frame with the actor and every fabric in view, several frames, a folder of them, or a "
                         "video of the actor moving (better: what moves with the body is fabric)")
    ap.add_argument("--out", type=Path, help="write the table here (YAML), for filters:=FILE")
    ap.add_argument("--frames", type=int, default=60, help="frames read from each video or folder (default 60)")
    ap.add_argument("--body", default="full_body", help="body model (full_body, upper_body or a YAML file): "
                    "how many fabrics of each colour to find")
    ap.add_argument("--min-fraction", type=float, default=0.0005, help="smallest fabric, as a fraction of the frame")
    ap.add_argument("--clusters", type=int, default=16, help="k-means colour clusters (more than the colours)")
    ns = ap.parse_args(argv)
    cv2.setNumThreads(1)
    where = ns.inputs[0] if len(ns.inputs) == 1 else f"{ns.inputs[0]} (+{len(ns.inputs) - 1})"
    try:
        if ns.frames < 1:
            raise CalibrationError("--frames must be at least 1")
        body = load_body(ns.body)
        frames = read_frames(ns.inputs, ns.frames)
        table = calibrate(frames, body, clusters=ns.clusters, min_fraction=ns.min_fraction)
    except (CalibrationError, BodyError) as exc:
        print(f"error: {where}: {exc}", file=sys.stderr)
        return 2
    counts = label_counts(LabelLut(table, cache=False)(frames[0]) if len(frames) > 50 else
                          method2(frames[0], table), table)
    print(f"found {len(table.filters)} fabric colours (from {len(frames)} frame{'s' if len(frames) > 1 else ''}):")
    for f in table.filters:
        print(f"  {f.colour:<8} H {f.h[0]:>3}-{f.h[1]:<3} S {f.s[0]:>3}-{f.s[1]:<3} V {f.v[0]:>3}-{f.v[1]:<3} "
              f"{counts[f.colour]:>7} px in the first frame")
    if ns.out:
        text = yaml.safe_dump(table.model_dump(mode="json"), sort_keys=False)
        try:
            write_atomic(ns.out, f"# learnt by python -m nodes.segment.calibrate from {where}\n{text}")
        except OSError as exc:
            print(f"error: {ns.out}: cannot write the table ({exc.strerror}); check the folder", file=sys.stderr)
            return 2
        print(f"wrote {ns.out} (use filters:={ns.out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
