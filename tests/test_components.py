"""Components: the seed's Union-Find is the reference for the production path."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nodes.components.core import (
    BLOCK,
    Component,
    MarkerFinder,
    _block_counts,
    _coloured_blocks,
    _components_of,
    _few_pieces,
    _group_pixels,
    _label_image,
    _label_type,
    _principal_moments,
    canonical,
    extract_markers,
    fast_partition,
    find_components,
    oriented_box,
    union_find_partition,
)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 5), st.floats(0.2, 0.8))
def test_fast_partition_equals_union_find(seed, colours, density):
    rng = np.random.default_rng(seed)
    labels = np.where(rng.random((24, 31)) < density, rng.integers(1, colours + 1, (24, 31)), 0).astype(np.uint8)
    assert np.array_equal(canonical(fast_partition(labels)), canonical(union_find_partition(labels)))


def test_components_of_different_colours_never_merge():
    labels = np.zeros((10, 10), np.uint8)
    labels[2:8, 2:5] = 1
    labels[2:8, 5:8] = 2  # touching, another colour
    part = union_find_partition(labels)
    assert len(np.unique(part[labels > 0])) == 2
    assert len(np.unique(fast_partition(labels)[labels > 0])) == 2


def test_eight_connectivity_joins_diagonals():
    labels = np.zeros((4, 4), np.uint8)
    labels[0, 0] = labels[1, 1] = labels[2, 2] = 3
    assert len(np.unique(union_find_partition(labels)[labels > 0])) == 1


def test_union_roots_are_the_lowest_index():
    labels = np.zeros((3, 5), np.uint8)
    labels[0, 4] = labels[1, 3] = labels[2, 0:4] = 1
    part = union_find_partition(labels)
    assert set(np.unique(part[labels > 0])) == {0 * 5 + 4 + 1}  # root: first pixel in raster order


def test_biggest_per_colour_and_oriented_boxes():
    labels = np.zeros((200, 200), np.uint8)
    labels[20:30, 20:120] = 1  # a 100 x 10 horizontal bar
    labels[50:54, 50:54] = 1  # a smaller blob of the same colour
    labels[150:160, 10:15] = 1  # a third one, dropped when keeping two
    labels[100:190, 150:170] = 2  # a vertical bar of another colour
    boxes = extract_markers(labels, ["red", "blue"], {"red": 2, "blue": 1}, min_area=10)
    red = [b for b in boxes if b.colour == "red"]
    assert [b.area for b in red] == [1000, 50]
    bar = red[0]
    assert abs(bar.centroid[0] - 69.5) < 1e-6 and abs(bar.centroid[1] - 24.5) < 1e-6
    assert abs(abs(bar.axis[0]) - 1) < 1e-6 and abs(bar.length - 100) <= 1 and abs(bar.width - 10) <= 1
    assert sorted(bar.size) == [10.0, 100.0]
    blue = [b for b in boxes if b.colour == "blue"]
    assert len(blue) == 1 and abs(abs(blue[0].axis[1]) - 1) < 1e-6


def test_min_area_drops_specks():
    labels = np.zeros((50, 50), np.uint8)
    labels[5, 5] = 1
    labels[10:20, 10:20] = 1
    assert [b.area for b in extract_markers(labels, ["red"], {"red": 5}, min_area=5)] == [100]


def _reference_big(labels: np.ndarray, min_area: int) -> set[tuple[int, frozenset[int]]]:
    part = union_find_partition(labels)
    ids, counts = np.unique(part[part > 0], return_counts=True)
    return {(int(labels.ravel()[np.flatnonzero(part == i)[0]]), frozenset(np.flatnonzero(part == i).tolist()))
            for i, n in zip(ids, counts, strict=True) if n >= min_area}


def _scattered(seed: int, specks: float) -> np.ndarray:
    """Rectangles of touching colours and `specks` of single pixels, on a size where the coarse blocks prune."""
    rng = np.random.default_rng(seed)
    labels = np.zeros((72, 96), np.uint8)
    for _ in range(rng.integers(1, 12)):
        y, x = rng.integers(0, 72), rng.integers(0, 96)
        h, w = rng.integers(1, 14, 2)
        labels[y:y + h, x:x + w] = rng.integers(1, 4)
    labels[rng.random(labels.shape) < specks] = rng.integers(1, 4)
    return labels


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 40), st.sampled_from([0.0, 0.002, 0.01]))
def test_components_of_min_area_equal_the_reference_where_blocks_prune(seed, min_area, specks):
    """Scattered rectangles, specks and touching colours on a size where the coarse-block pruning runs (few
    specks: small groups counted one by one; many: all groups by their exact block counts)."""
    labels = _scattered(seed, specks)
    found = {(c.label, frozenset(((np.nonzero(c.mask)[0] + c.y) * 96 + np.nonzero(c.mask)[1] + c.x).tolist()))
             for c in find_components(labels, min_area)}
    assert found == _reference_big(labels, min_area)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 40), st.sampled_from([0.0, 0.002, 0.01]))
def test_block_groups_are_kept_as_their_exact_pixel_counts_say(seed, min_area, specks):
    """The pre-pass finds coloured blocks without counting them and counts only what it must: every group is
    kept or dropped as its exact pixel count says, and a small group counted is counted exactly."""
    labels = _scattered(seed, specks)
    counts = _block_counts(labels)
    assert np.array_equal(_coloured_blocks(labels) > 0, counts > 0)
    n, group, stats, _ = cv2.connectedComponentsWithStats((counts > 0).view(np.uint8), connectivity=8,
                                                          ltype=cv2.CV_16U)
    exact = np.bincount(group.ravel(), weights=counts.ravel(), minlength=n)[1:]
    found = _group_pixels(labels, group, stats[1:].tolist(), min_area)
    assert [p >= min_area for p in found] == [p >= min_area for p in exact]
    assert all(p == e for p, e, blocks in zip(found, exact, stats[1:, 4], strict=True) if blocks < min_area)
    assert int(counts.sum()) == np.count_nonzero(labels) and counts.shape == (72 // BLOCK, 96 // BLOCK)


@pytest.mark.parametrize("shape", [(480, 640), (481, 641), (7, 9), (10, 3)])
def test_the_rooms_mask_at_full_size_repeats_each_cell(shape):
    """Each cell of the half-resolution mask covers its step x step pixels; a last odd row or column, with no
    cell, is not still."""
    height, width = shape
    static = np.where(np.random.default_rng(1).random((height // 2, width // 2)) < 0.5, 255, 0).astype(np.uint8)
    step = width // static.shape[1]
    ys, xs = np.mgrid[0:height, 0:width]
    inside = (ys // step < static.shape[0]) & (xs // step < static.shape[1])
    ref = np.zeros(shape, np.uint8)
    ref[inside] = static[ys[inside] // step, xs[inside] // step]
    assert np.array_equal(MarkerFinder._room_at(static, shape), ref)


def _random_masks(seed: int) -> list[np.ndarray]:
    """0/1 masks: speckle, blobs, thin lines, a full frame, and crops (not contiguous) of them."""
    rng = np.random.default_rng(seed)
    masks = [(rng.random((480, 640)) < 0.6).view(np.uint8)]
    for _ in range(60):
        h, w = rng.integers(1, 120, 2)
        m = rng.random((h, w)) < rng.random()
        if rng.random() < 0.5:
            m = cv2.GaussianBlur(m.astype(np.float32), (0, 0), 3) > 0.5
        m = m.view(np.uint8)
        masks += [m, m[h // 3:, w // 4:]]
    return [m for m in masks if m.any()]


@pytest.mark.parametrize("seed", [0, 1])
def test_principal_moments_are_those_of_the_binary_moments(seed):
    """The grey-level moments of a 0/1 mask with the central ones taken from them give, to the last bit, what
    OpenCV's binary moments give; a mask of other values (or another area) goes the binary way."""
    for m in _random_masks(seed):
        b = cv2.moments(m, binaryImage=True)
        want = (b["m00"], b["m10"], b["m01"], b["mu20"], b["mu11"], b["mu02"])
        assert _principal_moments(m, cv2.countNonZero(m)) == want
        assert _principal_moments(m * 255, cv2.countNonZero(m)) == want


def test_oriented_box_of_a_0_255_mask_is_that_of_its_0_1_mask():
    for m in _random_masks(2)[:40]:
        comp = Component(1, cv2.countNonZero(m), 3, 4, m)
        wide = Component(1, comp.area, 3, 4, m * 255)
        assert oriented_box(comp, "red", 0) == oriented_box(wide, "red", 0)


@pytest.mark.parametrize("seed", range(6))
def test_few_pieces_are_the_labelled_components(seed):
    """The pieces read from a labelling without stats are those of the labelling with stats, in its order."""
    rng = np.random.default_rng(seed)
    for _ in range(40):
        h, w = rng.integers(2, 90, 2)
        img = (cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 1.5) > 0.55).view(np.uint8)
        n, cc = cv2.connectedComponentsWithAlgorithm(img, 8, _label_type(img), cv2.CCL_GRANA)
        for min_area in (1, 5, 40):
            mine = list(_few_pieces(cc, n, min_area))
            ref = list(_components_of(*_label_image(img), min_area))
            assert [p[:3] for p in mine] == [p[:3] for p in ref]
            assert all(np.array_equal(a[3], b[3]) and a[3].dtype == b[3].dtype for a, b in zip(mine, ref, strict=True))
