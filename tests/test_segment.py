"""Segmentation: the seed's real frame, the three methods, precedence, calibration."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nodes.segment.__main__ import main as segment_cli
from nodes.segment.calibrate import calibrate
from nodes.segment.core import (
    ColourTable,
    Filter,
    LabelLut,
    RoomModel,
    TableError,
    load_table,
    method1,
    method2,
    seed_hsv,
    seed_hsv_pixel,
)

SEED = load_table("seed")
LUT = LabelLut(SEED)


@pytest.fixture(scope="module")
def real(seed_dir):
    frame = cv2.imread(str(seed_dir / "images" / "real_markers_frame.png"))
    filtered = cv2.imread(str(seed_dir / "images" / "real_markers_filtered.png"), cv2.IMREAD_UNCHANGED)
    return frame, filtered


def test_seed_filter_output_reproduced_on_the_real_frame(real):
    frame, filtered = real
    drawn = SEED.draw_values()[LUT(frame)]
    agreement = (drawn == filtered).mean()
    assert agreement >= 0.999
    for f in SEED.filters:  # per colour: the seed's pixels of that colour we also find
        mine = filtered == f.draw
        assert (drawn[mine] == f.draw).mean() >= 0.98, f.colour


def test_all_methods_identical_on_the_real_frame(real):
    frame, _ = real
    crop = frame[150:230, 250:350]  # method 1 is a per-pixel Python scan: a crop keeps it quick
    m1 = method1(crop, SEED)
    assert np.array_equal(m1, method2(crop, SEED))
    assert np.array_equal(LUT(frame), method2(frame, SEED))
    assert np.array_equal(m1, LUT(crop))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["seed", "seed-demo"]))
def test_methods_agree_on_random_images(seed, table_name):
    table = load_table(table_name)
    img = np.random.default_rng(seed).integers(0, 256, (12, 16, 3), dtype=np.uint8)
    a = method1(img, table)
    assert np.array_equal(a, method2(img, table))
    assert np.array_equal(a, LabelLut(table)(img))


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 300), st.integers(1, 700))
def test_lut_bands_cover_any_size_and_layout(seed, height, width):
    """LabelLut gathers a band of rows at a time: any size (a last short band, a band of one row) and a
    non-contiguous view label as method 2 does."""
    img = np.random.default_rng(seed).integers(0, 256, (height, width + 1, 3), dtype=np.uint8)
    view = img[:, 1:]
    assert np.array_equal(LUT(view), method2(np.ascontiguousarray(view), SEED))


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 255), st.integers(0, 255), st.integers(0, 255))
def test_vector_hsv_matches_the_seed_formula(r, g, b):
    h, s, v = seed_hsv(np.array([[[b, g, r]]], np.uint8))
    assert (int(h[0, 0]), int(s[0, 0]), int(v[0, 0])) == seed_hsv_pixel(r, g, b)


def test_hsv_truncates_toward_zero_like_c():
    # g < b under a red maximum: 60*(g-b)/(mx-mn) = -780/190 = -4.1; C truncates to -4, floor would give -5
    assert seed_hsv_pixel(200, 10, 23) == (356, 242, 200)
    h, _, _ = seed_hsv(np.array([[[23, 10, 200]]], np.uint8))
    assert int(h[0, 0]) == 356


def test_precedence_rules_of_each_method():
    low_first = ColourTable(filters=[Filter(colour="a", draw=10, h=(0, 360)), Filter(colour="b", draw=90, h=(0, 360))])
    px = np.full((1, 1, 3), (0, 0, 200), np.uint8)
    assert method1(px, low_first)[0, 0] == 1  # method 1: first filter in table order wins
    assert method2(px, low_first)[0, 0] == 2  # method 2: highest draw value wins
    assert LabelLut(low_first, cache=False)(px)[0, 0] == 2  # production follows method 2
    ordered = low_first.by_draw()  # descending draw values: first match == highest draw, the rules agree
    assert ordered.colours[method1(px, ordered)[0, 0] - 1] == "b"


def test_red_wraps_through_zero():
    reds = np.array([[[0, 0, 200], [10, 0, 200], [0, 10, 200]]], np.uint8)  # hue 0, 357, 3
    labels = LUT(reds)
    assert SEED.colours[labels[0, 0] - 1] == "red" and SEED.colours[labels[0, 2] - 1] == "red"
    assert labels[0, 1] == SEED.colours.index("pink") + 1  # 357 is pink in the seed table


def test_bad_tables_are_one_line_errors(tmp_path):
    bad = tmp_path / "t.yaml"
    bad.write_text("filters:\n  - {colour: red, draw: 9, h: [350, 400]}\n")
    with pytest.raises(TableError, match=r"filters.0.h: hue range \[350, 400\] is outside 0-360"):
        load_table(bad)
    with pytest.raises(TableError, match="built-in: seed, seed-demo"):
        load_table("nosuch")


def test_cli_writes_seed_style_image(real, tmp_path, seed_dir, capsys):
    out = tmp_path / "labels.png"
    assert segment_cli([str(seed_dir / "images" / "real_markers_frame.png"), "--out", str(out)]) == 0
    written = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert (written == real[1]).mean() >= 0.999
    assert "green" in capsys.readouterr().out
    assert segment_cli([str(tmp_path / "missing.png")]) == 2


def test_calibration_finds_the_five_fabrics_of_the_real_frame(real):
    """Five filters named as the seed's, each fabric found and little else: the warm wall and floor stay out."""
    frame, filtered = real
    table = calibrate(frame)
    assert sorted(table.colours) == sorted(SEED.colours)
    labels = LabelLut(table, cache=False)(frame)
    fabrics = np.isin(filtered, [f.draw for f in SEED.filters])
    for f in SEED.filters:
        region, mine = filtered == f.draw, labels == table.colours.index(f.colour) + 1
        assert np.count_nonzero(mine & region) >= 0.75 * region.sum(), f"{f.colour}: recall"
        assert np.count_nonzero(mine & region) >= 0.75 * mine.sum(), f"{f.colour}: precision"
    near = cv2.dilate(fabrics.astype(np.uint8), np.ones((11, 11), np.uint8)) > 0  # fabric edges and folds
    # the fit weighs a fabric pixel missed over the room's taken (F2): it takes more of the fabrics' edges than the
    # seed's filter (measured 8.9 % of the fabric pixels, 6.5 % with F1) and specks of the warm wall, none a blob
    assert np.count_nonzero((labels > 0) & ~fabrics) < 0.1 * fabrics.sum()
    far = ((labels > 0) & ~near).astype(np.uint8)
    assert np.count_nonzero(far) < 0.02 * fabrics.sum()
    _, _, stats, _ = cv2.connectedComponentsWithStats(far)
    blobs = stats[1:, cv2.CC_STAT_AREA][stats[1:, cv2.CC_STAT_AREA] >= 40]  # what the components would see
    assert blobs.sum() < 0.005 * fabrics.sum()  # nothing on the wall or the floor (measured: two of 40-47 px)


@pytest.mark.parametrize("preset", ["mild", "studio"])
def test_calibration_on_a_synthetic_frame(preset):
    from body.model import load_body
    from nodes.capture.sources import SyntheticSource
    from nodes.capture.synthetic import PRESETS

    frame = SyntheticSource(load_body("full_body"), "wave", 30, 640, 480, PRESETS[preset], 3).read().image
    table = calibrate(frame)
    assert sorted(table.colours) == ["blue", "green", "pink", "red", "yellow"]
    from nodes.components.core import extract_markers

    keep = {c: 2 for c in SEED.colours}
    mine = extract_markers(LabelLut(table, cache=False)(frame), table.colours, keep, 40)
    ref = extract_markers(LUT(frame), SEED.colours, keep, 40)
    assert len(mine) == len(ref) == 9  # the same nine fabrics
    for a in ref:  # the learnt table finds each fabric where the seed table does
        b = min((m for m in mine if m.colour == a.colour), key=lambda m: np.hypot(*np.subtract(m.centroid, a.centroid)))
        assert np.hypot(*np.subtract(b.centroid, a.centroid)) < 2.0 and abs(b.area - a.area) < 0.2 * a.area  # edge pixels differ


def _room_reference(frames: list[np.ndarray], settle: int, tolerance: int) -> list[np.ndarray]:
    """RoomModel's rule written out per pixel: count up by one while every channel is within the tolerance of the
    background, down by two when not; at zero the background is taken anew; still = unchanged and counted."""
    out, background, count = [], None, None
    for f in frames:
        small = cv2.resize(f, (f.shape[1] // 2, f.shape[0] // 2), interpolation=cv2.INTER_AREA).astype(np.int32)
        if background is None:
            background, count = small.copy(), np.zeros(small.shape[:2], np.int32)
        off = (np.abs(small - background) > tolerance).any(axis=2)
        count = np.where(off, np.maximum(count - 2, 0), np.minimum(count + 1, 255))
        background[count == 0] = small[count == 0]
        out.append(np.where(~off & (count >= settle), 255, 0).astype(np.uint8))
    return out


@pytest.mark.parametrize(("settle", "tolerance"), [(1, 0), (3, 28), (60, 28), (255, 254), (5, 255)])
def test_room_model_follows_its_rule(settle, tolerance):
    rng = np.random.default_rng(settle)
    room = rng.integers(0, 256, (30, 44, 3)).astype(np.int32)
    frames = []
    for i in range(70):  # noise, a blob passing, a light change, saturated pixels
        f = room + rng.integers(-40, 41, room.shape) * (rng.random(room.shape[:2]) < 0.2)[..., None]
        f[5:15, i % 40:i % 40 + 6] = (200, 30, 60)
        frames.append(np.clip(f + (30 if i > 50 else 0), 0, 255).astype(np.uint8))
    model = RoomModel(settle, tolerance)
    for mine, ref in zip([model.update(f) for f in frames], _room_reference(frames, settle, tolerance), strict=True):
        assert np.array_equal(mine, ref)
