"""Following colours that drift with the light (nodes/segment/drift.py): a clip whose light dims and whose white
balance cools, with narrow calibrated-like filters, a still orange thing beside the red fabric's path."""

import numpy as np
import pytest

from nodes.segment.core import ColourTable, Filter, LabelLut, RoomModel, method2
from nodes.segment.drift import Bounds, Follow, FollowedLut, envelope
from nodes.segment.node import SegmentParams

TABLE = ColourTable(name="narrow", filters=[
    Filter(colour="blue", draw=200, h=(190, 215), s=(120, 255), v=(120, 255)),
    Filter(colour="red", draw=160, h=(350, 8), s=(150, 255), v=(130, 255)),
    Filter(colour="yellow", draw=80, h=(38, 54), s=(150, 255), v=(140, 255)),
    Filter(colour="green", draw=40, h=(60, 150), s=(150, 255), v=(80, 255)),
])
FABRICS = {"red": (35, 40, 215), "yellow": (40, 185, 225), "blue": (215, 150, 30)}  # BGR, shaded across
ORANGE = (30, 80, 235)  # hue 14: outside red's box (350-8) but within the reach following has (8 + 10)
ORANGE_AT = (slice(110, 135), slice(60, 260))  # right below the red fabric's path: it brushes past it


def drifting_clip(n: int = 120, drift: float = 0.45, seed: int = 0) -> tuple[list[np.ndarray], list[dict]]:
    """Three fabrics sliding to and fro over a dark room; the light dims by `drift` and the white balance cools
    over the clip (fabrics and room alike, as a webcam's auto-exposure and white balance do)."""
    rng = np.random.default_rng(seed)
    h, w = 240, 320
    shade = np.linspace(0.72, 1.0, 36, dtype=np.float32)[None, :, None]
    frames, masks = [], []
    for i in range(n):
        t = i / (n - 1)
        img = np.full((h, w, 3), 55, np.float32)
        img[ORANGE_AT] = ORANGE
        mask = {}
        for k, (c, bgr) in enumerate(FABRICS.items()):
            x = int(40 + 200 * (0.5 - 0.5 * np.cos(2 * np.pi * (i / 40 + k / 3))))
            y = 80 + 60 * k
            img[y:y + 30, x:x + 36] = np.array(bgr, np.float32)[None, None] * shade
            m = np.zeros((h, w), bool)
            m[y + 2:y + 28, x + 2:x + 34] = True  # the fabric less its blurred rim
            mask[c] = m
        wb = np.array([1 + 0.5 * drift * t, 1.0, 1 - 0.2 * drift * t], np.float32)
        img = img * (1 - drift * t) * wb + rng.normal(0, 3, img.shape)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
        masks.append(mask)
    return frames, masks


@pytest.fixture(scope="module")
def clip():
    return drifting_clip()


def run(frames: list[np.ndarray], threaded: bool) -> tuple[list[np.ndarray], list[ColourTable], Follow]:
    follow = Follow(TABLE, threaded=threaded)
    room = RoomModel()
    labels, tables = [], []
    try:
        for i, f in enumerate(frames):
            labels.append(follow.segment(i, f, room.update(f)))
            tables.append(follow.table)
    finally:
        follow.close()
    return labels, tables, follow


@pytest.fixture(scope="module")
def followed(clip):
    return run(clip[0], threaded=True)


def share(labels: list[np.ndarray], masks: list[dict], colour: str, frames: slice) -> float:
    k = TABLE.colours.index(colour) + 1
    return float(np.mean([np.mean(lab[m[colour]] == k) for lab, m in zip(labels[frames], masks[frames], strict=True)]))


def test_followed_filters_keep_the_fabrics_that_fixed_ones_lose(clip, followed):
    frames, masks = clip
    lut = LabelLut(TABLE)
    fixed = [lut(f) for f in frames]
    labels, _, follow = followed
    end = slice(-20, None)
    assert share(fixed, masks, "red", slice(0, 20)) > 0.95  # the calibrated table fits at the start
    for colour in ("red", "yellow"):
        assert share(fixed, masks, colour, end) < 0.1, colour  # the light has taken the fabric out of its box
        assert share(labels, masks, colour, end) > 0.6, colour  # followed, most of it is still found
    assert share(labels, masks, "blue", end) >= share(fixed, masks, "blue", end)
    assert follow.swaps >= 3


def test_following_does_not_walk_onto_a_nearby_colour(clip, followed):
    """The orange thing (hue 14) is within the red box's reach, and the red fabric brushes past it every cycle,
    but the fabric's own hue never leaves the box's upper edge: that edge stays put and the orange stays out."""
    frames, _ = clip
    labels, tables, _ = followed
    orange = np.zeros(frames[0].shape[:2], bool)
    orange[ORANGE_AT] = True
    orange[ORANGE_AT[0].start:ORANGE_AT[0].start + 3] = False  # the edge row the red fabric's blur reaches
    lut = LabelLut(TABLE)
    for f, lab in zip(frames, labels, strict=True):  # noise takes a few of its pixels into the fixed box too
        assert np.mean(lab[orange] > 0) <= np.mean(lut(f)[orange] > 0) + 0.02
    red = [t.filters[1] for t in tables]
    assert all(f.h[1] == 8 for f in red)  # never towards 14


def test_followed_boxes_stay_within_their_bounds(followed):
    _, tables, _ = followed
    bounds = Bounds()
    for table in tables:
        for f, f0 in zip(table.filters, TABLE.filters, strict=True):
            env = envelope(f0, bounds)
            assert env.s[0] <= f.s[0] <= f0.s[0] and env.v[0] <= f.v[0] <= f0.v[0], f
            assert f.s[1] == f0.s[1] == 255 and f.v[1] == f0.v[1] == 255
        yellow, green = table.filters[2], table.filters[3]
        assert yellow.h[1] < green.h[0]  # yellow's hue drifts up towards green but never into it
    last = tables[-1].filters
    assert last[1].v[0] < TABLE.filters[1].v[0] and last[2].v[0] < TABLE.filters[2].v[0]  # they did move


def test_labels_are_exact_and_do_not_depend_on_threads(clip, followed):
    frames, _ = clip
    labels, tables, _ = followed
    inline, inline_tables, _ = run(frames, threaded=False)
    assert all(np.array_equal(a, b) for a, b in zip(labels, inline, strict=True))
    assert inline_tables == tables
    for i in (0, 57, 90, len(frames) - 1):  # the followed table's labels are method 2's of the table in use
        assert np.array_equal(labels[i], method2(frames[i], tables[i]))


def test_followed_lut_is_method2_of_any_table_within_bounds():
    flut = FollowedLut(TABLE, Bounds())
    widest = ColourTable(name="w", filters=[envelope(f, Bounds()) for f in TABLE.filters])
    img = np.random.default_rng(1).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    for table in (widest, TABLE):  # out to the bounds and back
        flut.apply(table)
        assert np.array_equal(flut(img), method2(img, table))
    with pytest.raises(ValueError, match="leaves its bounds"):
        flut.changes(ColourTable(name="x", filters=[*TABLE.filters[:3], Filter(colour="green", draw=40, h=(60, 150),
                                                                                s=(50, 255), v=(80, 255))]))


def test_follow_param_and_its_checks():
    assert SegmentParams().follow is False
    assert SegmentParams(follow=True).follow is True
    with pytest.raises(ValueError, match="delay"):
        Follow(TABLE, every=3, delay=3)
