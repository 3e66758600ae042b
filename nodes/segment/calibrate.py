"""Learn a colour table from the actor: `python -m nodes.segment.calibrate FRAME|VIDEO|FOLDER ... [--out table.yaml]`.

A room is full of things of the markers' colours (a red flag, an orange cat, a
golden fringe, a green sofa), and shops sell very different shades under one
colour's name, so neither "the biggest blobs" nor fixed hues find the fabrics.
What does is the body model: how many fabrics of each colour there are
(full_body: red, blue, pink, yellow 2 each, green 1), how big each is against
the torso's, where each limb joins the torso and which fabric hangs from which
(torso, upper arm, forearm; torso, thigh, shin). So:

1. Candidates. Saturated pixels are clustered (k-means on seed hue as a
   circle, S, V) on the frame shrunk to ANALYSE_SIDE; each cluster's connected
   pieces (cut where they hang by a thread) join touching pieces of like
   colour (one fabric in light and shade, compared as groups so that a blend
   cannot chain an orange wall to a yellow fabric). A blob that may hide a
   fabric in front of a thing of a like colour also offers its parts (its two
   or three colours, or what is left when it is thinned). Where the body of
   a single frame (not a clip's) lacks a colour or fits poorly, two like
   pieces of the torso's colour an arm's width apart are offered as one torso
   too (an arm across the chest cuts it in two: each piece alone is too small
   a torso for the arms' fabrics); that body is taken if it finds more
   colours, or as many for a fabric's MISSING less.
2. The body. Every solid blob may be the torso, held four ways (up either way
   along its axis, facing the camera or not); per colour the search takes as
   many blobs as the body has fabrics of it, each scored on its size against
   the torso's, its shape, its look (vivid, on dark clothes), where it sits
   (an upper arm's fabric begins at the shoulder, a forearm's where the upper
   arm's ends), and, in a clip in which the torso moves, whether it moves too.
   Names go by hue order (green, blue, pink, red, yellow around the circle),
   so a crimson red and a cerise pink are told apart by which is nearer the
   yellow, whatever the shop shades. A colour nothing fits better than MISSING
   is not found. A fabric may be left out (still MISSING) where a bigger blob
   of its colour reaches where it would be: a pink shin in front of a pink
   sofa is one blob with it, so pink is learnt from the thigh alone (the merged
   blob is no sample, and the sofa stays room for the fit), and the command
   line says so. One fabric of the body may be out of view (a shin behind the
   other leg in a clip's first frame) where all the others are found: its
   colour then comes from its twin alone, at a cost (UNSEEN_PEN), with a warning.
3. Several frames must agree on each colour's hue; the fabrics' pixels of the
   frames that found all of them then give each colour the H, S and V box
   that best separates it (F2: a fabric pixel missed costs four of the
   room's taken) from everything else in those frames, the other fabrics
   counting extra, so no filter takes another fabric's colour.

Without a body in view (fabrics laid out, one of each colour: the seed's own
real frame) it takes one solid blob per colour; never where a body is seen with
some of its fabrics (the room's things would be taken for the rest). A fabric not found is named in
one line (exit 2) and nothing is written; the table is written whole or not.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np
import yaml

from body.model import MARKER_SPAN, MARKER_WIDTH, BodyError, BodyModel, load_body, wrap, wrap_array
from graph.yamlfile import write_atomic
from nodes.segment.core import ColourTable, Filter, label_counts, method2, seed_hsv

# A colour's name is its place on the hue circle: these centres (seed hue, degrees) fix the cyclic order,
# and, softly, the half-widths say where a shop's shade of that name can sit. Red's: the corpus's shop reds lie
# at 342-16; at 0 +- 20 an orange-brown box (hue 26, punch_garage's first frame) and a wooden table (hue 21,
# dance_a_coffee's: a "red" of 44 000 px) were named red where the red fabrics were merged with red things.
# At 2 +- 14: the first frames' tables right on 31 -> 32 clips (dance_a_coffee's now says red is not found),
# calibrated both ways on them 13.89 -> 13.33 deg (punch_garage 29.28 -> 14.59); calibration.png's unchanged
NAME_HUE = {"red": (2.0, 14.0), "yellow": (50.0, 20.0), "green": (122.0, 50.0), "blue": (210.0, 42.0),
            "pink": (318.0, 34.0)}
DRAW = {"blue": 200, "red": 160, "pink": 120, "yellow": 80, "green": 40}
IMAGE_EXTENSIONS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm"}
ANALYSE_SIDE = 400  # blobs are found on the frame shrunk to this (longest side): 4x quicker at VGA; the filters
# are fitted on the full frame
PART = 1.0  # penalty for taking a part of a blob rather than the whole: only where the whole does not fit
HIDDEN = -1  # in a group: this member's fabric is merged with a thing of its colour, left out
UNSEEN = -2  # in a group: this member's fabric is out of view (behind the body, edge-on, too small), left out
UNSEEN_PEN = 3.5  # penalty for that: one frame often hides one fabric of a pair, but a colour taken from one
# blob must fit well (its penalty under 2 * MISSING - UNSEEN_PEN), a pair that fits is preferred, and the rest of
# the body must be whole
HIDE_HUE = 20.0  # how far from a fabric's hue the blob that hides its twin may be
MISSING = 2.5  # penalty per fabric not found: a candidate must fit the body better than this to be taken
ANALYSE = 6  # frames of a clip searched for the body (twice as many on the command line where a fabric is missing:
# the corpus's clips calibrated from 10 frames fit 0.6 deg worse than from 6, over the 41 of 42 that 6 find)
BODY_SEEN = 3  # limb fabrics found around a torso: a body is in view, so no fabrics laid out
LOOSE = 1.8  # a colour's fabrics cost more than this (the right ones rarely do): the command line warns


class CalibrationError(ValueError):
    """Calibration failed: one line saying which fabric was not found and what to do."""


class FabricMissing(CalibrationError):
    """A fabric of the body's was not found in the frames searched (more frames of a clip may find it)."""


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
    start: float = 0.0  # from its own joint to where its fabric begins
    on_root: bool = False  # it hangs from the torso (its joint is where the model puts it)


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
    a, b = MARKER_SPAN

    def fabric(name: str) -> tuple[float, float]:
        m = members[name]
        return m.length * (b - a), m.width * MARKER_WIDTH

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
            across = max(0.0, abs(m.offset) - f.width * MARKER_WIDTH / 2)
            gap = math.hypot(along, across) + m.length * a
        elif father is not None:
            gap = reach  # an unmarked member between: only the reach bounds it
        piece = Piece(name, m.colour, length * width, length / max(width, 1.0), reach, father, gap, anchor, radius,
                      m.length * a, m.father == root_name)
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
    around: float = 0.0  # median V just outside it
    joins: tuple[int, ...] = ()  # a torso seen in two pieces (`crossed_torsos`): the families it is made of

    @cached_property
    def ends(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The two ends of its long axis."""
        (cx, cy), (ax, ay), r = self.centre, self.axis, max(0.0, self.length / 2 - self.width / 4)
        return (cx - ax * r, cy - ay * r), (cx + ax * r, cy + ay * r)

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
    small: tuple[int, int] | None = None  # the size the blobs were found at, when smaller than the frame
    pens: dict[str, float] = field(default_factory=dict)  # colour -> what its find cost (0: a perfect fit)
    hidden: list[str] = field(default_factory=list)  # members left out: merged with a thing of their colour
    unseen: list[str] = field(default_factory=list)  # members left out: their fabric is out of view

    def pixels(self, i: int) -> np.ndarray:
        """Blob i's flat pixel indices in the full frame."""
        idx = self.blobs[i].index
        if self.small is None:
            return idx
        mask = np.zeros(self.small[0] * self.small[1], np.uint8)
        mask[idx] = 1
        full = cv2.resize(mask.reshape(self.small), (self.h.shape[1], self.h.shape[0]),
                          interpolation=cv2.INTER_NEAREST)
        return np.flatnonzero(full)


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
    # what is around it: fabric is pinned on dark clothes, a thing in the room sits on anything
    ring = (cv2.dilate(closed, np.ones((5, 5), np.uint8)) > 0) & (closed == 0)
    ry, rx = np.nonzero(ring)
    ry, rx = ry + y0, rx + x0
    ok = (ry >= 0) & (rx >= 0) & (ry < height) & (rx < width)
    around = float(np.median(v[ry[ok], rx[ok]])) if ok.any() else 0.0
    contours, _ = cv2.findContours(closed, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = np.concatenate(contours)[:, 0, :] + np.array([x0, y0])
    (_, _), (rw, rh), _ = cv2.minAreaRect(outline)
    hull = cv2.contourArea(cv2.convexHull(outline)) + 1.0
    step = max(1, len(outline) // 32)
    hue, sat, val = _colour_of(h, s, v, idx)
    moving = float(np.mean(still.ravel()[full] == 0)) if still is not None else 0.0
    edge = bool(gx.min() == 0 or gy.min() == 0 or gx.max() == width - 1 or gy.max() == height - 1)
    mx, my = float(cx.mean()), float(cy.mean())
    cov = np.cov(np.stack([cx - mx, cy - my]).astype(np.float64)) if len(cx) > 2 else np.eye(2)
    _, vec = np.linalg.eigh(cov)
    axis = (float(vec[0, 1]), float(vec[1, 1]))  # the long axis (largest eigenvalue last)
    return Blob(full, len(full), (mx, my), hue, sat, val, max(rw, rh) + 1, min(rw, rh) + 1,
                min(1.0, len(full) / hull), edge, moving,
                (int(cx.min()), int(cy.min()), int(cx.max()) + 1, int(cy.max()) + 1), family, split,
                outline[::step].astype(np.float32), axis, around)


def _part(cc: np.ndarray, i: int, st: np.ndarray, origin: tuple[int, int],
          hsv: tuple[np.ndarray, np.ndarray, np.ndarray], still: np.ndarray | None, family: int, split: int) -> Blob:
    """Component i of a label crop as a blob, cut to its own box."""
    x, y, w, h, _ = st
    x0, y0 = max(0, x - 3), max(0, y - 3)
    sub = (cc[y0:y + h + 3, x0:x + w + 3] == i).astype(np.uint8)
    return _blob(sub, (origin[0] + x0, origin[1] + y0), hsv, still, family, split)


def _parts(crop: np.ndarray, origin: tuple[int, int], hsv: tuple[np.ndarray, np.ndarray, np.ndarray],
           still: np.ndarray | None, family: int, area: int, min_px: int, seed: int) -> list[Blob]:
    """A fabric in front of a thing of a like colour joins it: the blob's parts are candidates too (each in
    conflict with the whole). Three ways apart: its two main colours, if they fall into solid pieces (a scarlet
    forearm on a candy-apple cushion), in a clip what moved and what did not, and where it falls apart when
    thinned (a blurred edge, a thread)."""
    out: list[Blob] = []
    x0, y0 = origin
    ys, xs = np.nonzero(crop)
    h, s, v = hsv
    width = h.shape[1]
    idx = (ys + y0) * width + xs + x0
    hh = np.radians(h.ravel()[idx].astype(np.float32))
    # units: 1 = 6 degrees of hue, 40 of saturation or 60 of brightness (a lit fabric on a dim wall of its hue)
    feats = np.stack([np.cos(hh) * 9.55, np.sin(hh) * 9.55, s.ravel()[idx] / 40, v.ravel()[idx] / 60],
                     1).astype(np.float32)
    rng = np.random.default_rng(seed)
    sample = feats[rng.choice(len(feats), min(len(feats), 2500), replace=False)]
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 1e-2)
    k = 2 if area < 20 * min_px else 3  # a wall-sized blob may hide a fabric among two shades of its own
    _, _, centres = cv2.kmeans(sample, k, None, criteria, 1, cv2.KMEANS_PP_CENTERS)
    apart = min(np.linalg.norm(a - b) for a, b in itertools.combinations(centres, 2))
    if apart >= 1.0:
        side = np.argmin(((feats[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
        for c in range(k):
            sel = np.zeros_like(crop)
            sel[ys[side == c], xs[side == c]] = 1
            sel = cv2.morphologyEx(sel, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
            n, cc, st, _ = cv2.connectedComponentsWithStats(sel, connectivity=8)
            for i in range(1, n):
                if min_px <= st[i, cv2.CC_STAT_AREA] <= 0.9 * area:
                    out.append(_part(cc, i, st[i], origin, hsv, still, family, 1))
    if still is not None:  # in a clip: what moved against the still room (a limb in front of a sofa of its hue)
        moved = np.zeros_like(crop)
        moved[ys, xs] = still.ravel()[idx] == 0
        moved = cv2.morphologyEx(moved, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        if min_px <= np.count_nonzero(moved) <= 0.8 * area:
            n, cc, st, _ = cv2.connectedComponentsWithStats(moved, connectivity=8)
            for i in range(1, n):
                if st[i, cv2.CC_STAT_AREA] >= min_px:
                    out.append(_part(cc, i, st[i], origin, hsv, still, family, 3))
    for r in (2, 3, 4):
        ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        n, cc, st, _ = cv2.connectedComponentsWithStats(cv2.erode(crop, ker), connectivity=8)
        big = [i for i in range(1, n) if st[i, cv2.CC_STAT_AREA] >= min_px / 3]
        if len(big) < 2:
            continue
        grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 3, 2 * r + 3))
        for i in big:
            x, y, w, hh_, _ = st[i]
            x0_, y0_ = max(0, x - r - 2), max(0, y - r - 2)
            x1_, y1_ = min(crop.shape[1], x + w + r + 2), min(crop.shape[0], y + hh_ + r + 2)
            part = cv2.dilate((cc[y0_:y1_, x0_:x1_] == i).astype(np.uint8), grow) & crop[y0_:y1_, x0_:x1_]
            if np.count_nonzero(part) >= min_px:
                out.append(_blob(part, (origin[0] + x0_, origin[1] + y0_), hsv, still, family, 2))
        break
    return out


def _crop(idx: np.ndarray, width: int) -> tuple[np.ndarray, tuple[int, int]]:
    """Flat pixel indices as a 0/1 mask in their bounding box widened by 3 px each side, and its origin."""
    ys, xs = np.divmod(idx, width)
    x0, y0 = int(xs.min()) - 3, int(ys.min()) - 3
    crop = np.zeros((int(ys.max()) - y0 + 4, int(xs.max()) - x0 + 4), np.uint8)
    crop[ys - y0, xs - x0] = 1
    return crop, (x0, y0)


def _saturated(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    chroma = v.astype(np.uint16) * s // 255
    return (s >= 60) & (chroma >= 22)


def candidates(hsv: tuple[np.ndarray, np.ndarray, np.ndarray], clusters: int = 16,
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
    # twins (more clusters than colours in view) would interleave in one cloth: keep one of each
    keep_c: list[np.ndarray] = []
    for c in centres:
        if all(np.linalg.norm(c - o) >= 0.12 for o in keep_c):
            keep_c.append(c)
    centres = np.array(keep_c, np.float32)
    k = len(centres)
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
        # what no core reached (specks, a cluster interleaved with its twin) keeps its own pieces
        left = ((member > 0) & (cc == 0)).astype(np.uint8)
        n2, cc2 = cv2.connectedComponents(left, connectivity=8, ltype=cv2.CV_32S)
        if n2 > 1:
            cc = np.where(cc2 > 0, cc2 + max(n - 1, 0), cc)
        total = max(n - 1, 0) + max(n2 - 1, 0)
        if total:
            sel = cc > 0
            comp[sel] = cc[sel] + n_comp
            n_comp += total
    if n_comp == 0:
        return []
    counts = np.bincount(comp.ravel(), minlength=n_comp + 1)
    # specks (noise on a dim wall) neither make a fabric nor join two: dropped, the rest renumbered
    alive = counts >= 4
    alive[0] = False
    renum = np.zeros(n_comp + 1, np.int32)
    renum[alive] = np.arange(1, int(alive.sum()) + 1)
    comp = renum[comp]
    n_comp = int(alive.sum())
    if n_comp == 0:
        return []
    flat = comp.ravel()
    counts = np.bincount(flat, minlength=n_comp + 1)
    hs = np.radians(h.ravel().astype(np.float64))
    cs = np.bincount(flat, np.cos(hs), n_comp + 1)
    sn = np.bincount(flat, np.sin(hs), n_comp + 1)
    smean = np.bincount(flat, s.ravel().astype(np.float64), n_comp + 1) / np.maximum(counts, 1)
    hmean = np.degrees(np.arctan2(sn, cs)) % 360
    # pieces that touch and look alike join (one fabric in light and shade)
    parent = np.arange(n_comp + 1)

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    codes = []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = comp[: height - dy, max(0, -dx): width - max(0, dx)]
        b = comp[dy:, max(0, dx): width - max(0, -dx)]
        sel = (a != b) & (a > 0) & (b > 0)
        lo_, hi_ = np.minimum(a[sel], b[sel]).astype(np.int64), np.maximum(a[sel], b[sel]).astype(np.int64)
        codes.append(lo_ * (n_comp + 1) + hi_)
    code = np.unique(np.concatenate(codes))
    pi, pj = code // (n_comp + 1), code % (n_comp + 1)
    dh = np.abs((hmean[pi] - hmean[pj] + 180) % 360 - 180)
    pd = np.hypot(dh / 14, (smean[pi] - smean[pj]) / 70)
    order_p = np.argsort(pd, kind="stable")
    order_p = order_p[pd[order_p] < 1.0]
    # joined by their groups' mean colours, most alike first, so a blend along an edge cannot chain an
    # orange wall to a yellow fabric
    gsum = {}

    def stats(r: int) -> tuple[float, float, float, float]:
        if r not in gsum:
            gsum[r] = (float(cs[r]), float(sn[r]), float(counts[r] * smean[r]), float(counts[r]))
        return gsum[r]

    for i, j in zip(pi[order_p].tolist(), pj[order_p].tolist(), strict=True):
        ri, rj = find(i), find(j)
        if ri == rj:
            continue
        a, b = stats(ri), stats(rj)
        dh_ = math.degrees(math.atan2(a[1], a[0]) - math.atan2(b[1], b[0]))
        if math.hypot(wrap(dh_) / 12, (a[2] / a[3] - b[2] / b[3]) / 60) >= 1.0:
            continue
        lo, hi = min(ri, rj), max(ri, rj)
        parent[hi] = lo
        gsum[lo] = (a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3])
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
        crop, (x0, y0) = _crop(idx, width)
        if len(idx) <= 0.3 * height * width:  # no fabric is a third of the view (only its parts may be)
            blobs.append(_blob(crop, (x0, y0), hsv, still, g))
        if len(idx) >= 3 * min_px:
            blobs.extend(_parts(crop, (x0, y0), hsv, still, g, len(idx), min_px, seed))
    return blobs


CROSSED_RETRY = 2 * MISSING  # a body fitting worse than this is searched again with crossed torsos too
CROSSED_GAP = 1.0  # two pieces of the torso's colour this close (times the narrower's width: an arm's) may be one torso


def crossed_torsos(blobs: list[Blob], colour: str, hsv: tuple[np.ndarray, np.ndarray, np.ndarray],
                   still: np.ndarray | None) -> list[Blob]:
    """Torsos an arm lies across: two whole pieces of the torso's colour, alike and nearly touching, taken as
    one (its pixels theirs, its size and shape their convex hull's: what the arm hides is torso too). Each
    conflicts with both pieces; only ever a torso candidate."""
    width = hsv[0].shape[1]
    whole = [b for b in blobs if not b.split and _hue_prior(colour, b.hue) < 4 and b.solidity >= 0.55]
    out: list[Blob] = []
    family = max((b.family for b in blobs), default=0) + 1
    for a, b in itertools.combinations(whole, 2):
        if _alike(a, b) >= 1.0:
            continue
        gap = float(np.sqrt(((a.outline[:, None] - b.outline[None]) ** 2).sum(-1).min()))
        if gap > CROSSED_GAP * min(a.width, b.width) + 4:
            continue
        idx = np.union1d(a.index, b.index)
        crop, origin = _crop(idx, width)
        cv2.fillConvexPoly(crop, cv2.convexHull(cv2.findNonZero(crop)), 1)
        hull = _blob(crop, origin, hsv, still, family)
        hue, sat, val = _colour_of(*hsv, idx)
        out.append(replace(hull, index=idx, hue=hue, sat=sat, val=val, joins=(a.family, b.family)))
        family += 1
    return out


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


def _width(piece: Piece) -> float:
    return math.sqrt(piece.area / piece.aspect)


def _length(piece: Piece) -> float:
    return math.sqrt(piece.area * piece.aspect)


def _body_scale(torso: Blob, root: Piece) -> float:
    """The body's scale by its torso fabric's area, or its width where that says more (a torso leaning towards
    the camera, or cut by an arm across it, is short but as wide as ever): what a limb fabric's width and length
    are judged against."""
    return max(math.sqrt(torso.area / root.area), torso.width / _width(root))


def _size_pen(blob: Blob, piece: Piece, scale: float) -> float:
    e = math.log(blob.area / (piece.area * scale * scale))
    # smaller than the model: turned away, foreshortened, folded; larger: only a little (merged edges)
    return 3 * max(0.0, e - math.log(1.9)) ** 2 + 3 * max(0.0, math.log(0.22) - e) ** 2


# a fabric narrower than this share of its width at the body's scale (`_body_scale`) costs NARROW_PEN per unit
# short. The corpus's fabrics are 0.97-1.54 of it on their calibration.png; a poster's stripe (spinkick_cat: 0.43
# and 0.66) and a saucer's rim (spin_coffee_shop) had been taken for the red fabrics. Calibration named every
# colour right on 36 -> 38 of the 42 clips, the corpus calibrated both ways 11.98 -> 11.54 deg (spinkick_cat
# 38.39 -> 6.64); NARROW_PEN 6: the same 38, 11.59 deg; NARROW 0.7 and 0.9: the same 38, 11.60 and 11.59
NARROW, NARROW_PEN = 0.8, 3.0


def _narrow_pen(blob: Blob, piece: Piece, body_scale: float) -> float:
    """A fabric wraps its limb: seen from any side it is about as wide as the limb (at `_body_scale`), however
    short it looks. A thin line of its colour (a poster's stripe, a seam) is not one."""
    return NARROW_PEN * max(0.0, NARROW - blob.width / (_width(piece) * body_scale))


def _look_pen(blob: Blob) -> float:
    """Fabric is vivid and pinned on dark clothes: a pale thing, or one on a bright wall, is likely the room's."""
    ratio = blob.around / max(blob.val, 1.0)
    return 1.5 * max(0.0, (100 - blob.sat) / 30) ** 2 + 6 * max(0.0, ratio - 0.55) ** 2


def _shape_pen(blob: Blob, piece: Piece) -> float:
    # a limb's fabric is long (unless pointed at the camera) and solid; a ball, a fringe or a plant are not
    p = _look_pen(blob) + 4 * max(0.0, 0.72 - blob.solidity) ** 2 * 10
    p += 0.8 * max(0.0, math.log(min(piece.aspect, 2.0)) - math.log(blob.aspect))
    p += 2.0 if blob.edge else 0.0
    return p


@dataclass
class TorsoFrame:
    """Where the torso is and which way it points: its centre, its up (hips to neck) and its left."""

    centre: tuple[float, float]
    up: tuple[float, float]
    left: tuple[float, float]
    scale: float
    slack: float  # how far a joint may sit from where the model puts it (pixels)
    pen: float = 0.0  # a head-down or back-to-the-camera torso is less likely

    def joint(self, piece: Piece) -> tuple[float, float]:
        along, across = piece.anchor
        return (self.centre[0] + self.scale * (along * self.up[0] + across * self.left[0]),
                self.centre[1] + self.scale * (along * self.up[1] + across * self.left[1]))


def torso_frames(torso: Blob, root: Piece) -> list[TorsoFrame]:
    """Four ways a torso blob can be held: up either way along its long axis, facing or turned away."""
    scale = math.sqrt(torso.area / root.area)
    length = _length(root)
    ax, ay = torso.axis
    out = []
    for sign in (1.0, -1.0):
        ux, uy = ax * sign, ay * sign
        upright = uy < 0
        for facing in (True, False):
            left = (-uy, ux) if facing else (uy, -ux)  # facing the camera, the actor's left is the image's right
            out.append(TorsoFrame(torso.centre, (ux, uy), left, scale, 0.25 * length * scale + 8,
                                  (0.0 if upright else 1.0) + (0.0 if facing else 0.3)))
    return out


def _static_pen(blob: Blob, piece: Piece, scale: float, moving_body: float, body_scale: float) -> float:
    """What does not depend on which way the torso is held: size, width, shape, look, motion."""
    p = _size_pen(blob, piece, scale) + _narrow_pen(blob, piece, body_scale) + _shape_pen(blob, piece)
    # when the torso moves (a walk, a turn), its limbs move too; a thing that stays put is the room's
    p += 4 * moving_body * max(0.0, 0.5 - blob.moving)
    return p + (PART if blob.split else 0.0)


def _place_pen(blob: Blob, piece: Piece, frame: TorsoFrame) -> float:
    """Where it is against where the torso held this way puts its member."""
    scale = frame.scale
    joint = frame.joint(piece)
    d = math.dist(blob.centre, joint) / (scale * piece.radius + frame.slack)
    p = 6 * max(0.0, d - 1.0) ** 2
    if piece.on_root:  # an upper arm's or a thigh's fabric begins at its shoulder or hip
        near = min(math.dist(e, joint) for e in blob.ends)
        p += 4 * max(0.0, near / (scale * piece.start + frame.slack) - 1.0) ** 2
    return p


Hider = tuple[int, float, np.ndarray]  # a blob that may hide a fabric: its number, its hue, points of it (x, y)


def _hiders(blobs: list[Blob], layout: Layout, frame: TorsoFrame, width: int) -> dict[str, list[Hider]]:
    """Per member, the blobs that may hide its fabric: whole blobs of its colour, too big to be it (a fabric in
    front of a sofa of its colour is one blob with it), that reach where its fabric begins (a thigh's, at the
    hip) or, for a limb's further fabric, where its limb reaches."""
    out: dict[str, list[Hider]] = {}
    scale = frame.scale
    for c, pieces in layout.pieces.items():
        big = [i for i, b in enumerate(blobs) if b.split == 0 and _hue_prior(c, b.hue) < 4]
        for p in pieces:
            joint = np.array(frame.joint(p))
            reach = scale * (p.start if p.on_root else p.radius) + frame.slack
            out[p.member] = []
            for i in big:
                b = blobs[i]
                x0, y0, x1, y1 = b.box
                if b.area < 2 * p.area * scale * scale or math.hypot(max(x0 - joint[0], 0, joint[0] - x1),
                                                                     max(y0 - joint[1], 0, joint[1] - y1)) > reach:
                    continue
                ys, xs = np.divmod(b.index[::4], width)
                pts = np.stack([xs, ys], 1).astype(np.float64)
                if np.hypot(*(pts - joint).T).min() <= reach:
                    out[p.member].append((i, b.hue, pts))
    return out


def _hiding(hiders: list[Hider], group: Sequence[int], hue: float) -> list[np.ndarray]:
    """The points of those of `hiders` that may hide a left-out fabric of a group of this hue: not one of the
    group, of about its hue (the merged blob's hue lies between the fabric's and the thing's)."""
    return [pts for i, h, pts in hiders if i not in group and abs(wrap(h - hue)) <= HIDE_HUE]


def _gap_pen(gap: float, piece: Piece, scale: float) -> float:
    allow = 1.5 * piece.gap * scale + 6
    return 3 * max(0.0, (gap - allow) / (20 * scale + 4)) ** 2


def _root_pen(blob: Blob, root: Piece) -> float:
    p = _hue_prior(root.colour, blob.hue) + 30 * max(0.0, 0.75 - blob.solidity) ** 2 + _look_pen(blob)
    p += 2 * max(0.0, abs(math.log(blob.aspect / root.aspect)) - math.log(1.9)) ** 2
    return p + (3.0 if blob.edge else 0.0) + (PART if blob.split else 0.0)


@dataclass
class Found:
    score: float
    root: int
    groups: dict[str, tuple[int, ...]]  # colour -> blobs, in the order of layout.pieces[colour] (HIDDEN: none)
    pens: dict[str, float] = field(default_factory=dict)  # colour -> what its group cost (torso: the torso)
    hidden: list[str] = field(default_factory=list)  # members whose fabric is merged with a thing of its colour
    unseen: list[str] = field(default_factory=list)  # members whose fabric is out of view


def _gap_matrix(blobs: list[Blob], use: list[int], cap: float) -> np.ndarray:
    """Shortest distance between the outlines of every two of the blobs in `use` (others: cap), up to `cap`."""
    n = len(blobs)
    out = np.full((n, n), float(cap))
    np.fill_diagonal(out, 0.0)
    if len(use) < 2:
        return out
    boxes = np.array([blobs[i].box for i in use], np.float64)
    pts = [blobs[i].outline.astype(np.float32) for i in use]
    lens = np.array([len(p) for p in pts])
    starts = np.concatenate([[0], np.cumsum(lens)])
    allp = np.concatenate(pts)
    sq = (allp ** 2).sum(1)
    dx = np.maximum(0, np.maximum(boxes[None, :, 0] - boxes[:, None, 2], boxes[:, None, 0] - boxes[None, :, 2]))
    dy = np.maximum(0, np.maximum(boxes[None, :, 1] - boxes[:, None, 3], boxes[:, None, 1] - boxes[None, :, 3]))
    close = np.triu(np.hypot(dx, dy) < cap, 1)
    use_arr = np.array(use)
    for k in range(len(use)):
        todo = np.flatnonzero(close[k])
        if not len(todo):
            continue
        sel = np.concatenate([np.arange(starts[b], starts[b + 1]) for b in todo])
        pa = pts[k]
        d2 = (pa ** 2).sum(1)[:, None] + sq[sel][None, :] - 2 * pa @ allp[sel].T
        d = np.sqrt(np.maximum(d2.min(0), 0))
        g = np.minimum.reduceat(d, np.concatenate([[0], np.cumsum(lens[todo])[:-1]]))
        g = np.minimum(np.maximum(g - 1.0, 0.0), cap)
        bs = use_arr[todo]
        out[use_arr[k], bs] = g
        out[bs, use_arr[k]] = g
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
        for i, b in enumerate(blobs):  # a torso made of two pieces conflicts with each of them and their parts
            if b.joins:
                hit = np.isin(fam, b.joins)
                self.conflict[i, hit] = self.conflict[hit, i] = True


def search(blobs: list[Blob], layout: Layout, shape: tuple[int, int], moving_clip: bool = False,
           torsos: int = 5, per_colour: int = 10, pool: int = 20, partial: bool = False) -> Found | None:
    """The best body made of these blobs: a torso and, per colour, its fabrics (or none: MISSING each).

    `partial`: a colour may also be found from some of its fabrics, each one left out (still MISSING) only
    where a bigger blob of its colour reaches where it would be (a shin in front of a sofa of its colour)."""
    height, width = shape
    frame_px = height * width
    root = layout.root
    if not blobs:
        return None
    pairs = _Pairs(blobs)
    # of the torso fabric's size, solid, and of its colour's name as the limbs' fabrics must be (a yellow cushion,
    # getup_up_coffee's first frame, had been the "green" torso of a body costing 19)
    cands = [i for i, b in enumerate(blobs) if 0.003 * frame_px <= b.area <= 0.3 * frame_px and b.solidity >= 0.55
             and _hue_prior(root.colour, b.hue) < 4]
    cands.sort(key=lambda i: _root_pen(blobs[i], root) - 0.5 * math.log(blobs[i].area))
    best: Found | None = None
    max_gap = max(p.gap for ps in layout.pieces.values() for p in ps)
    # a torso in two pieces is tried besides the best whole ones, never instead of them
    top = [i for i in cands if not blobs[i].joins][:torsos] + [i for i in cands if blobs[i].joins][:2]
    s_max = max((math.sqrt(blobs[i].area / root.area) for i in top), default=1.0)
    names = list(layout.pieces)
    name_order = _rotate(sorted(layout.colours, key=lambda c: NAME_HUE.get(c, (0.0, 0.0))[0]), root.colour)
    max_reach = max(p.reach for ps in layout.pieces.values() for p in ps)
    nears, statics = {}, {}
    for ti in top:
        torso = blobs[ti]
        scale = math.sqrt(torso.area / root.area)
        moving_body = min(1.0, 2 * torso.moving) if moving_clip else 0.0
        far = max_reach * scale * 1.4 + 20
        near = [i for i, b in enumerate(blobs) if not b.joins and not pairs.conflict[ti, i] and pairs.distinct[ti, i]
                and 0.03 * torso.area <= b.area <= 1.3 * torso.area and b.solidity >= 0.35
                and math.dist(b.centre, torso.centre) <= far]
        # what it costs as each piece, wherever it is: a blob that fits no piece better than MISSING is no fabric
        body_scale = _body_scale(torso, root)
        static = {(i, p.member): _static_pen(blobs[i], p, scale, moving_body, body_scale)
                  for c in names for p in layout.pieces[c] for i in near if _hue_prior(c, blobs[i].hue) < 4}
        nears[ti] = [i for i in near if min((v for (j, _), v in static.items() if j == i), default=MISSING) < MISSING]
        statics[ti] = static
    use = sorted(set(top) | {i for near in nears.values() for i in near})
    all_gaps = _gap_matrix(blobs, use, (1.5 * max_gap + 40) * s_max + 14)  # beyond: MISSING or worse
    for ti in top:
        torso = blobs[ti]
        t_pen = _root_pen(torso, root)
        if best is not None and t_pen >= best.score:
            continue
        near = nears[ti]
        if not near:
            continue
        ids = [ti, *near]
        at = {b: k for k, b in enumerate(ids)}
        gaps = all_gaps[np.ix_(ids, ids)]
        ok = pairs.distinct[np.ix_(ids, ids)].copy()
        ok[:, 0] = True
        np.fill_diagonal(ok, False)
        # the nearest fabric of another colour: the most its father's fabric can be (refined in _link_pen)
        attached = np.where(ok, gaps, np.inf).min(axis=1)
        static = statics[ti]
        for frame in sorted(torso_frames(torso, root), key=lambda f: f.pen):
            if best is not None and t_pen + frame.pen >= best.score:
                continue
            hiders = _hiders(blobs, layout, frame, shape[1]) if partial else None
            found = _search_frame(blobs, layout, pairs, ti, near, at, gaps, attached, frame, t_pen + frame.pen,
                                  static, names, name_order, best, per_colour, pool, hiders)
            if found is not None:
                best = found
    return best


def _search_frame(blobs: list[Blob], layout: Layout, pairs: _Pairs, ti: int, near: list[int], at: dict[int, int],
                  gaps: np.ndarray, attached: np.ndarray, frame: TorsoFrame, t_pen: float,
                  static: dict[tuple[int, str], float], names: list[str], name_order: list[str],
                  best: Found | None, per_colour: int, pool: int,
                  hiders: dict[str, list[Hider]] | None = None) -> Found | None:
    """The best groups for one torso held one way; None unless better than `best`. With `hiders` (member ->
    the blobs that may hide its fabric) a group may leave out the members that have one."""
    torso = blobs[ti]
    scale = frame.scale
    options: dict[str, list[tuple[float, tuple[int, ...], float]]] = {}

    def _attach(piece: Piece, i: int) -> float:
        """The gap to its father's fabric: known for the torso's limbs, at least the nearest fabric for others."""
        return float(gaps[at[i], 0]) if piece.on_root else float(attached[at[i]])

    for c in names:
        pieces = layout.pieces[c]
        single = {}
        for i in near:
            if _hue_prior(c, blobs[i].hue) < 4:
                single[i] = min(static[i, p.member] + _place_pen(blobs[i], p, frame) + _gap_pen(_attach(p, i), p, scale)
                                for p in pieces)
        chosen = sorted(single, key=single.__getitem__)[:pool]
        hide = hiders or {}
        hideable = [k for k, p in enumerate(pieces) if hide.get(p.member)]
        opts = []
        # a fabric may be left out where a blob hides it (MISSING) or, one per colour, out of view (UNSEEN_PEN)
        for n in range(len(pieces), max(1, len(pieces) - len(hideable) - 1) - 1, -1):
            for combo in itertools.combinations(chosen, n):
                if any(pairs.conflict[a, b] or pairs.alike[a, b] > 1.0 for a, b in itertools.combinations(combo, 2)):
                    continue
                bs = [blobs[i] for i in combo]
                like = max((pairs.alike[a, b] for a, b in itertools.combinations(combo, 2)), default=0.0)
                hue = _group_hue(bs)
                base = _hue_prior(c, hue) + 2 * like ** 2
                for slots in itertools.permutations(range(len(pieces)), n):
                    # each left-out fabric is hidden by a blob that is not one of the group, or out of view
                    out = [k for k in range(len(pieces)) if k not in slots]
                    hid = [k in hideable and bool(_hiding(hide[pieces[k].member], combo, hue)) for k in out]
                    if len(out) - sum(hid) > 1:
                        continue
                    pen = base + sum(MISSING if h else UNSEEN_PEN for h in hid)
                    pen += sum(static[combo[k], pieces[s].member] + _place_pen(bs[k], pieces[s], frame)
                               + _gap_pen(_attach(pieces[s], combo[k]), pieces[s], scale) for k, s in enumerate(slots))
                    if pen < MISSING * len(pieces):
                        ids = [HIDDEN] * len(pieces)
                        for k, h in zip(out, hid, strict=True):
                            ids[k] = HIDDEN if h else UNSEEN
                        for k, s in enumerate(slots):
                            ids[s] = combo[k]
                        opts.append((pen, tuple(ids), hue))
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
    # every choice of one group (or none) per colour: no blob twice, distinct colours, in hue order (depth
    # first, best groups first, cut where the penalty so far (a lower bound: the chain only adds) already
    # loses to the best body found)
    order_pos = {c: k for k, c in enumerate(name_order)}
    state: dict[str, object] = {"bound": best.score if best is not None else math.inf, "found": None}
    rest = [sum(min([MISSING * len(layout.pieces[c]), *(o[0] for o in options[c])]) for c in names[k:])
            for k in range(len(names) + 1)]

    piece_of = {p.member: p for ps in layout.pieces.values() for p in ps}
    # the links each colour completes: (piece, its father's piece), once both colours are chosen
    links: dict[str, list[tuple[Piece, Piece]]] = {c: [] for c in names}
    for c in names:
        for p in layout.pieces[c]:
            fp = piece_of.get(p.father or "")
            if fp is not None:
                last = names[max(names.index(c), names.index(fp.colour))]
                links[last].append((p, fp))
    slot = {p.member: k for c in names for k, p in enumerate(layout.pieces[c])}

    def dfs(k: int, pen: float, groups: dict[str, tuple[float, tuple[int, ...], float]]) -> None:
        if pen + rest[k] >= state["bound"]:  # type: ignore[operator]
            return
        if k == len(names):
            state["bound"] = pen
            left = [(p.member, i) for g, o in groups.items() for p, i in zip(layout.pieces[g], o[1], strict=True)]
            state["found"] = Found(pen, ti, {c: o[1] for c, o in groups.items()},
                                   {root_colour: t_pen, **{g: pens[g] for g in groups}},
                                   [m for m, i in left if i == HIDDEN], [m for m, i in left if i == UNSEEN])
            return
        c = names[k]
        for o in options[c]:
            mine = [b for b in o[1] if b >= 0]
            if any(pairs.conflict[a, b] for g in groups.values() for a in g[1] if a >= 0 for b in mine):
                continue
            if any(not pairs.distinct[next(a for a in g[1] if a >= 0), mine[0]] for g in groups.values()):
                continue
            # a fabric out of view only in a body that shows all the others: a body missing more is likelier
            # a wrong one (a room thing taken for the torso, a crouch the model does not fit)
            left = [i for g in (*groups.values(), o) for i in g[1] if i < 0]
            if UNSEEN in left and len(left) > 1:
                continue
            off = (o[2] - torso.hue) % 360
            if any((order_pos[d] < order_pos[c]) != (((g[2] - torso.hue) % 360) < off) for d, g in groups.items()):
                continue
            groups[c] = o
            if not all(_hidden_link_ok(p, fp, groups, slot, blobs, hide, frame)
                       for p, fp in links[c] if p.colour in groups and fp.colour in groups):
                del groups[c]
                continue
            added = [(p.colour, _link_pen(p, groups[p.colour][1][slot[p.member]], fp,
                                          groups[fp.colour][1][slot[fp.member]], blobs, gaps, at, attached, frame))
                     for p, fp in links[c] if p.colour in groups and fp.colour in groups
                     and min(groups[p.colour][1][slot[p.member]], groups[fp.colour][1][slot[fp.member]]) >= 0]
            added.append((c, o[0]))
            for col, e in added:
                pens[col] = pens.get(col, 0.0) + e
            dfs(k + 1, pen + sum(e for _, e in added), groups)
            for col, e in added:
                pens[col] -= e
            del groups[c]
        dfs(k + 1, pen + MISSING * len(layout.pieces[c]), groups)

    root_colour = layout.root.colour
    hide = hiders or {}
    pens: dict[str, float] = {}
    dfs(0, t_pen, {})
    return state["found"]  # type: ignore[return-value]


def _hidden_link_ok(p: Piece, fp: Piece, groups: dict[str, tuple[float, tuple[int, ...], float]],
                    slot: dict[str, int], blobs: list[Blob], hiders: dict[str, list[Hider]],
                    frame: TorsoFrame) -> bool:
    """A left-out shin is hidden where its thigh's fabric ends: the blob said to hide it reaches the knee."""
    group, hue = groups[p.colour][1], groups[p.colour][2]
    fi = groups[fp.colour][1][slot[fp.member]]
    if group[slot[p.member]] != HIDDEN or fi < 0 or not fp.on_root:
        return True
    joint = frame.joint(fp)
    far = np.array(max(blobs[fi].ends, key=lambda e: math.dist(e, joint)))
    allow = 1.5 * p.gap * frame.scale + frame.slack
    return any(np.hypot(*(pts - far).T).min() <= allow for pts in _hiding(hiders[p.member], group, hue))


def _rotate(order: list[str], first: str) -> list[str]:
    k = order.index(first)
    return order[k:] + order[:k]


def _group_hue(bs: list[Blob]) -> float:
    w = [b.area for b in bs]
    x = sum(wi * math.cos(math.radians(b.hue)) for wi, b in zip(w, bs, strict=True))
    y = sum(wi * math.sin(math.radians(b.hue)) for wi, b in zip(w, bs, strict=True))
    return math.degrees(math.atan2(y, x)) % 360


def _link_pen(p: Piece, i: int, fp: Piece | None, fi: int, blobs: list[Blob], gaps: np.ndarray,
              at: dict[int, int], attached: np.ndarray, frame: TorsoFrame) -> float:
    """A forearm's or a shin's fabric against its father's: the optimistic gap (to any fabric, in its option's
    penalty) replaced by the gap to its father's, and beginning where the father's ends (the elbow, the knee)."""
    scale = frame.scale
    pen = _gap_pen(gaps[at[i], at[fi]], p, scale) - _gap_pen(attached[at[i]], p, scale)
    if fp is not None and fp.on_root:
        joint = frame.joint(fp)
        far = max(blobs[fi].ends, key=lambda e: math.dist(e, joint))
        near = min(math.dist(e, far) for e in blobs[i].ends)
        pen += 4 * max(0.0, near / (1.5 * p.gap * scale + frame.slack) - 1.0) ** 2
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
    for i in best.values():  # a second piece of one colour means a body's pair, not a swatch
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


def _missing_line(colours: list[str], layout: Layout, searched: int = 1) -> str:
    """One line: which fabric was not found (by colour and member) and what to do: from one frame, give a clip;
    from a clip (`searched` frames of it), search more of its frames."""
    def what(c: str) -> str:
        members = [layout.root.member] if c == layout.root.colour else [p.member for p in layout.pieces[c]]
        return f"{c} ({', '.join(m.replace('_', ' ') for m in members)})"

    if searched > 1:
        fix = (f"have every fabric in view and lit in most of the clip, none in front of a thing of its colour, or "
               f"search more of its frames than {searched} (--analyse {2 * searched})")
    else:
        fix = ("have every fabric wholly in view and lit, none in front of a thing of its colour, or calibrate from "
               "a few seconds of you moving (calibrate clip.avi --frames 60)")
    root = layout.root.colour
    others = [c for c in colours if c != root]
    if root in colours or len(others) >= 2:  # no body at all: most likely no torso to hang the rest from
        tail = f" with {' and '.join(what(c) for c in others)} around it" if others else ""
        return f"no {what(root)} fabric{tail} found: {fix}"
    return f"no {what(others[0])} fabric found around the {root} torso one: {fix}"


def calibrate(frames: np.ndarray | Sequence[np.ndarray], body: BodyModel | str = "full_body", *,
              clusters: int = 16, min_fraction: float = 0.0005, analyse: int = ANALYSE, seed: int = 0) -> ColourTable:
    """A colour table with exactly the body's colours, from one frame or a clip of the actor (see module doc)."""
    analysed, colours = find_fabrics(frames, body, clusters=clusters, min_fraction=min_fraction, analyse=analyse,
                                     seed=seed)
    return fit_table(analysed, colours)


def find_fabrics(frames: np.ndarray | Sequence[np.ndarray], body: BodyModel | str = "full_body", *,
                 clusters: int = 16, min_fraction: float = 0.0005, analyse: int = ANALYSE,
                 seed: int = 0) -> tuple[list[Frame], list[str]]:
    """The analysed frames, each with the blobs found per colour, and the body's colours."""
    if isinstance(frames, np.ndarray) and frames.ndim == 3:
        frames = [frames]
    frames = list(frames)
    if not frames:
        raise CalibrationError("no frames to calibrate from")
    model = load_body(body) if isinstance(body, str) else body
    layout = body_layout(model)
    full = frames[0].shape[:2]
    if any(f.shape[:2] != full for f in frames):
        raise CalibrationError("the frames differ in size: give frames of one camera")
    factor = min(1.0, ANALYSE_SIDE / max(full))
    small = [f if factor == 1.0 else cv2.resize(f, None, fx=factor, fy=factor, interpolation=cv2.INTER_AREA)
             for f in frames]
    background = _still_background(small)
    pick = np.linspace(0, len(frames) - 1, min(analyse, len(frames))).round().astype(int)
    shape = small[0].shape[:2]
    min_px = max(20, int(min_fraction * shape[0] * shape[1]))
    analysed: list[Frame] = []
    one = len(set(pick.tolist())) == 1
    for i in sorted(set(pick.tolist())):
        hsv = seed_hsv(small[i])
        still = _still_mask(small[i], background) if background is not None else None
        blobs = candidates(hsv, clusters, min_px, still, seed)
        found = search(blobs, layout, shape, background is not None, partial=True)
        if one and (found is None or len(found.groups) < len(layout.pieces) or found.score > CROSSED_RETRY):
            # a colour missing, or a poor fit: perhaps an arm across the torso cut it in two (one frame only: in
            # a clip such a frame is left to the others; measured on the corpus's clips, taking it there made the
            # tables worse, 16.03 -> 17.11 deg)
            crossed = crossed_torsos(blobs, layout.root.colour, hsv, still)
            again = search(blobs + crossed, layout, shape, background is not None, partial=True) if crossed else None
            if again is not None and (found is None or len(again.groups) > len(found.groups) or (
                    len(again.groups) == len(found.groups) and again.score < found.score - MISSING)):
                blobs, found = blobs + crossed, again
        fr = Frame(*seed_hsv(frames[i]), blobs, small=None if factor == 1.0 else shape)
        _take(fr, found, layout)
        analysed.append(fr)
    colours = layout.colours
    _agree(analysed, colours)
    missing = _missing(analysed, colours)
    if missing:
        # no body? fabrics laid out one per colour (the seed's real frame); not where a body stands with some of
        # its fabrics found: the room's things would be taken for the rest
        laid = [swatches(f.blobs, colours, shape) for f in analysed]
        if all(x is not None for x in laid) and not any(_a_body(f, layout) for f in analysed):
            for f, x in zip(analysed, laid, strict=True):
                f.found = {c: [i] for c, i in x.items()}  # type: ignore[union-attr]
                f.hidden, f.unseen = [], []
        else:
            raise FabricMissing(_missing_line(missing, layout, len(analysed)))
    return analysed, colours


def _take(fr: Frame, found: Found | None, layout: Layout) -> None:
    """Record a body search's find in its frame."""
    if found is not None:
        fr.found = {layout.root.colour: [found.root],
                    **{c: [i for i in g if i >= 0] for c, g in found.groups.items()}}
        fr.score, fr.pens, fr.hidden, fr.unseen = found.score, found.pens, found.hidden, found.unseen


def _a_body(fr: Frame, layout: Layout) -> bool:
    """A body is in view: its torso's search found BODY_SEEN limb fabrics around it (laid-out swatches give a
    search one or two by chance; the corpus's first frames that miss a colour have three to five)."""
    return sum(len(ids) for c, ids in fr.found.items() if c != layout.root.colour) >= BODY_SEEN


def _missing(analysed: list[Frame], colours: list[str]) -> list[str]:
    """The colours found in fewer than a quarter of the frames."""
    need = max(1, math.ceil(0.25 * len(analysed)))
    return [c for c in colours if sum(1 for f in analysed if c in f.found) < need]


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
# a fabric's pixels missed count this many times more than the room's taken (F-beta): the room's things of its
# colour are told apart later (the room model, the body's choice of blobs), a fabric cut to a fragment is lost.
# The corpus's calibration.png tables, fabric pixels labelled / member-frames covered: F1 (1) red 70 % / 67.3 %,
# 2: 81 % / 71.8 % (mean both ways 15.30 -> 14.28 deg); 3: 86 % / 73.8 % but confidently gross 1.09 -> 1.38 %
RECALL_WEIGHT = 2.0
S_BIN, V_BIN = 4, 8  # histogram bins of the fit: S finer (a pink and a red can differ in S alone)


def _codes(f: Frame) -> np.ndarray:
    s_shift, v_shift = S_BIN.bit_length() - 1, V_BIN.bit_length() - 1
    return ((f.h.astype(np.int32).ravel() * (256 // S_BIN) + (f.s.ravel() >> s_shift)) * (256 // V_BIN)
            + (f.v.ravel() >> v_shift))


def fit_table(analysed: list[Frame], colours: list[str], other_weight: float = 4.0) -> ColourTable:
    """Per colour, the H/S/V box that best separates its fabrics' pixels from the rest of the frames (F-beta)."""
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
        sat = _saturated(f.h, f.s, f.v)
        masks = {}
        fabric = np.zeros(f.h.shape, np.uint8)
        for c, ids in f.found.items():
            m = np.zeros(f.h.size, np.uint8)
            for i in ids:
                m[f.pixels(i)] = 1
            masks[c] = m.reshape(f.h.shape)
            fabric |= masks[c]
        for c, m in masks.items():
            hist_pos[c] += np.bincount(codes[((m > 0) & sat).ravel()], minlength=nbins)
        # just outside a fabric (blends of it and the clothes) and its folds too dark or sheen too pale to be
        # told from the room: neither fabric nor room
        ring = (cv2.dilate(fabric, ring_k) > 0) & ~((fabric > 0) & sat)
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


def _best_box(colour: str, pos: np.ndarray, neg: np.ndarray, span: int = 70) -> Filter:
    """Exhaustive over S/V bounds (from the fabric's percentiles) and every hue interval around its hue."""
    ph = pos.sum(axis=(1, 2))
    hues = np.radians(np.arange(360))
    centre = round(math.degrees(math.atan2((ph * np.sin(hues)).sum(), (ph * np.cos(hues)).sum()))) % 360
    rolled = (np.arange(centre - span, centre + span + 1)) % 360  # the hues a box around the centre can reach
    pos, neg = pos[rolled], neg[rolled]
    ns, nv = pos.shape[1] - 1, pos.shape[2] - 1
    ps, pv = pos.sum(axis=(0, 2)), pos.sum(axis=(0, 1))
    s_q = _weighted_percentile(ps, (0.5, 2, 5, 10, 20, 30))
    # and wider: where nothing else in the picture is near, a wide box keeps the edges and copes with drift
    s_lo = sorted({max(0, b - 8 // S_BIN) for b in s_q} | {int(s_q[1] * 0.8), int(s_q[1] * 0.65)})
    s_hi = sorted({ns, min(ns, _weighted_percentile(ps, (99.5,))[0] + 12 // S_BIN)})
    # the darkest folds are not worth their noise: nothing under half the fabric's median brightness
    floor = _weighted_percentile(pv, (50,))[0] // 2
    v_q = _weighted_percentile(pv, (0.5, 2, 5, 10, 20, 30))
    v_lo = sorted({max(floor, b - 8 // V_BIN) for b in v_q} | {max(floor, int(v_q[1] * f)) for f in (0.75, 0.55)})
    v_hi = sorted({nv, min(nv, _weighted_percentile(pv, (99.5,))[0] + 40 // V_BIN)})
    # suffix sums over S and V: count(s >= a, v >= b) per hue
    cp = np.pad(pos[:, ::-1, ::-1].cumsum(1).cumsum(2)[:, ::-1, ::-1], ((0, 0), (0, 1), (0, 1)))
    cn = np.pad(neg[:, ::-1, ::-1].cumsum(1).cumsum(2)[:, ::-1, ::-1], ((0, 0), (0, 1), (0, 1)))
    total = pos.sum()
    lo = np.arange(0, span + 1)[:, None]  # interval [lo, hi] in window positions, around the centre
    hi = np.arange(span, 2 * span + 1)[None, :]
    best = (-1.0, (centre, centre, 0, ns, 0, nv))
    for a, b, lo_v, hi_v in itertools.product(s_lo, s_hi, v_lo, v_hi):
        if b < a or hi_v < lo_v:
            continue
        tp_h = cp[:, a, lo_v] - cp[:, b + 1, lo_v] - cp[:, a, hi_v + 1] + cp[:, b + 1, hi_v + 1]
        fp_h = cn[:, a, lo_v] - cn[:, b + 1, lo_v] - cn[:, a, hi_v + 1] + cn[:, b + 1, hi_v + 1]
        tp_c = np.concatenate([[0], np.cumsum(tp_h)])
        fp_c = np.concatenate([[0], np.cumsum(fp_h)])
        tp = tp_c[hi + 1] - tp_c[lo]
        fp = fp_c[hi + 1] - fp_c[lo]
        score = (1 + RECALL_WEIGHT**2) * tp / (RECALL_WEIGHT**2 * total + tp + fp)  # F-beta
        k = int(np.argmax(score))
        if score.flat[k] > best[0] + 1e-4:
            li, hj = divmod(k, score.shape[1])
            best = (float(score.flat[k]), (int(rolled[li]), int(rolled[span + hj]), a, b, lo_v, hi_v))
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


def _often_left_out(analysed: list[Frame], body: BodyModel, why: str) -> list[str]:
    """The members left out (`why`: hidden or unseen) in at least half the frames that found their colour: one
    frame of a clip may misjudge."""
    left = {m for f in analysed for m in getattr(f, why)}
    return sorted(m for m in left if 2 * sum(m in getattr(f, why) for f in analysed)
                  >= sum(body.members[m].colour in f.found for f in analysed))


MERGED_LONG = 1.4  # a fabric found this many times longer than its model's (the corpus's: at most 1.16; merged
# with a thing of its colour, 1.64-2.21) is merged with the thing: the command line warns


def _too_long(analysed: list[Frame], layout: Layout) -> dict[str, float]:
    """Per colour, how many times longer than its fabric can be (at the body's scale, by its torso fabric's
    area or width) its longest fabric found is, where over MERGED_LONG."""
    out: dict[str, float] = {}
    for f in analysed:
        torso = f.found.get(layout.root.colour)
        if not torso:
            continue
        scale = _body_scale(f.blobs[torso[0]], layout.root)
        for c, pieces in layout.pieces.items():
            longest = max(_length(p) for p in pieces) * scale
            for i in f.found.get(c, []):
                times = f.blobs[i].length / longest
                if times > MERGED_LONG:
                    out[c] = max(out.get(c, 0.0), times)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nodes.segment.calibrate", description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", type=Path, nargs="+", metavar="FRAME|VIDEO|FOLDER",
                    help="a frame with the actor and every fabric in view, several frames, a folder of them, or a "
                         "video of the actor moving (better: what moves with the body is fabric)")
    ap.add_argument("--out", type=Path, help="write the table here (YAML), for filters:=FILE")
    ap.add_argument("--frames", type=int, default=60, help="frames read from each video or folder (default 60)")
    ap.add_argument("--analyse", type=int, help=f"frames, spread over the clip, searched for the body (default "
                    f"{ANALYSE}, and {2 * ANALYSE} where a fabric was not found in those; the filters are fitted on "
                    "those that agree)")
    ap.add_argument("--body", default="full_body", help="body model (full_body, upper_body or a YAML file): "
                    "how many fabrics of each colour to find")
    ap.add_argument("--min-fraction", type=float, default=0.0005, help="smallest fabric, as a fraction of the frame")
    ap.add_argument("--clusters", type=int, default=16, help="k-means colour clusters (more than the colours)")
    ns = ap.parse_args(argv)
    cv2.setNumThreads(1)
    where = ns.inputs[0] if len(ns.inputs) == 1 else f"{ns.inputs[0]} (+{len(ns.inputs) - 1})"
    try:
        if ns.frames < 1 or (ns.analyse is not None and ns.analyse < 1):
            raise CalibrationError("--frames and --analyse must be at least 1")
        body = load_body(ns.body)
        frames = read_frames(ns.inputs, ns.frames)  # its lines name the file
    except (CalibrationError, BodyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    def find(analyse: int) -> tuple[list[Frame], list[str]]:
        return find_fabrics(frames, body, clusters=ns.clusters, min_fraction=ns.min_fraction, analyse=analyse)

    try:
        try:
            analysed, colours = find(ns.analyse or ANALYSE)
        except FabricMissing:
            if ns.analyse is not None or len(frames) <= ANALYSE:
                raise
            # a getting-up actor, a fabric behind the other leg: more of the clip may show it
            print(f"{where}: a fabric not found in {ANALYSE} of the clip's frames; searching {2 * ANALYSE} ...",
                  file=sys.stderr)
            analysed, colours = find(2 * ANALYSE)
    except CalibrationError as exc:
        print(f"error: {where}: {exc}", file=sys.stderr)
        return 2
    table = fit_table(analysed, colours)
    counts = label_counts(method2(frames[0], table), table)
    print(f"found {len(table.filters)} fabric colours (from {len(frames)} frame{'s' if len(frames) > 1 else ''}):")
    for f in table.filters:
        print(f"  {f.colour:<8} H {f.h[0]:>3}-{f.h[1]:<3} S {f.s[0]:>3}-{f.s[1]:<3} V {f.v[0]:>3}-{f.v[1]:<3} "
              f"{counts[f.colour]:>7} px in the first frame")
    frame = ns.inputs[0] if ns.inputs[0].suffix.lower() in IMAGE_EXTENSIONS else "FRAME"
    check = f"python -m nodes.segment {frame} --filters {ns.out or 'TABLE'} --out check.png"
    hidden, unseen = _often_left_out(analysed, body, "hidden"), _often_left_out(analysed, body, "unseen")
    for m in hidden:  # its colour came from its twin alone: the filter may take the thing too
        c = body.members[m].colour
        twins = [n.replace("_", " ") for n, o in body.members.items() if o.colour == c and n not in hidden]
        print(f"warning: the {m.replace('_', ' ')} fabric is merged with a {c} thing of the room: {c} learnt "
              f"from the {' and '.join(twins)} alone; check it with {check}")
    unseen_colours = sorted({body.members[m].colour for m in unseen})
    for c in unseen_colours:  # a single blob gave the colour: it may be a thing of the room
        print(f"warning: one {c} fabric is out of view: {c} learnt from the other alone; check it with {check}")
    left_colours = {body.members[m].colour for m in hidden} | set(unseen_colours)
    loose = [c for c in colours if c not in left_colours
             and np.median([f.pens[c] for f in analysed if c in f.pens] or [0.0]) > LOOSE]
    if loose:  # a fabric of this colour may be missing and a thing of the room taken for it
        print(f"warning: the {' and '.join(loose)} fabrics fit the body loosely: check them with {check}")
    for c, times in _too_long(analysed, body_layout(body)).items():  # taken whole, the thing's colour is learnt too
        print(f"warning: a {c} fabric found is {times:.1f} times as long as a {c} fabric can be: merged with a {c} "
              f"thing of the room? check it with {check}")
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
