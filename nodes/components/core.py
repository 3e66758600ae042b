"""Connected components per colour and their oriented boxes.

Reference: the seed's Union-Find on disjoint sets (path compression, union
towards the lower index y*width+x), extended from its 4 to 8 neighbours and
made colour-aware: two pixels join only when they carry the same label.

Production: coarse 8x8 blocks first find where a component of the minimum
size can lie; one OpenCV 8-connected labelling of all coloured pixels there;
a component that turns out to hold more than one colour (two fabrics
touching) is split again by colour inside its bounding box. That is exactly
the per-colour partition, at the cost of about one labelling instead of five.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from messages import MarkerBox


# -- reference -----------------------------------------------------------------
def union_find_partition(labels: np.ndarray) -> np.ndarray:
    """Component id per pixel (0 = background): the id is 1 + the root's index y*width+x."""
    height, width = labels.shape
    flat = labels.ravel().tolist()
    father = list(range(height * width))

    def find(a: int) -> int:
        root = a
        while father[root] != root:
            root = father[root]
        while father[a] != root:  # path compression
            father[a], a = root, father[a]
        return root

    def union(a: int, b: int) -> None:
        ra, rb = find(a), find(b)
        if ra < rb:
            father[rb] = ra
        elif rb < ra:
            father[ra] = rb

    for y in range(height):
        for x in range(width):
            i = y * width + x
            c = flat[i]
            if not c:
                continue
            for dx, dy in ((-1, 0), (-1, -1), (0, -1), (1, -1)):
                nx, ny = x + dx, y + dy
                if 0 <= nx < width and ny >= 0 and flat[ny * width + nx] == c:
                    union(ny * width + nx, i)
    out = np.zeros(height * width, np.int64)
    for i, c in enumerate(flat):
        if c:
            out[i] = find(i) + 1
    return out.reshape(height, width)


def canonical(partition: np.ndarray) -> np.ndarray:
    """Relabel components by their first pixel in raster order, so partitions compare with ==."""
    flat = partition.ravel()
    ids, first = np.unique(flat, return_index=True)
    order = np.argsort(first)
    remap = np.zeros(int(ids.max()) + 1 if ids.size else 1, np.int64)
    rank = 0
    for k in order:
        if ids[k] != 0:
            rank += 1
            remap[ids[k]] = rank
    return remap[flat].reshape(partition.shape)


# -- production ----------------------------------------------------------------
@dataclass
class Component:
    label: int  # colour label (1-based table index)
    area: int
    x: int
    y: int
    mask: np.ndarray  # uint8, nonzero inside, over the bounding box
    static: float = 0.0  # share of its pixels showing the room's own colour, unchanged for seconds (MarkerFinder)


def _label_type(labels: np.ndarray) -> int:
    """16-bit ids where they cannot overflow (measured 0.1 ms cheaper per VGA frame than 32-bit): an image of
    fewer than 65535 2x2 blocks holds fewer components (and provisional labels)."""
    height, width = labels.shape
    small = ((height + 1) // 2) * ((width + 1) // 2) < 65535
    return cv2.CV_16U if small or cv2.countNonZero(labels) < 65535 else cv2.CV_32S


def _label_image(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """8-connected components with stats."""
    _n, cc, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(labels, 8, _label_type(labels), cv2.CCL_GRANA)
    return cc, stats


def _components_of(cc: np.ndarray, stats: np.ndarray, min_area: int) -> Iterator[tuple[int, int, int, np.ndarray]]:
    """(x, y, area, mask over the bounding box) of each labelled component of `min_area` pixels or more. A few
    labels (the usual region or piece) are filtered as plain ints, where numpy's per-call cost was half the
    work; many (speckled grain) by numpy."""
    if len(stats) <= 64:
        rows = [(k, row) for k, row in enumerate(stats.tolist()) if k and row[cv2.CC_STAT_AREA] >= min_area]
    else:
        ids = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= min_area) + 1
        rows = list(zip(ids.tolist(), stats[ids].tolist(), strict=True))
    for k, (x, y, w, h, area) in rows:
        yield x, y, area, (cc[y:y + h, x:x + w] == k).view(np.uint8)


BLOCK = 8  # pixels per side of the coarse blocks that find where big components can be: one uint64 of a row
_BYTE_SUM = np.uint64(0x0101010101010101)  # times a word of 0/1 bytes: their sum in the top byte


def _block_counts(labels: np.ndarray) -> np.ndarray:
    """Coloured pixels in each BLOCK x BLOCK block, exactly: each row's 8 pixels of a block read as one
    uint64 of 0/1 bytes; the 8 rows' words added (each byte stays <= 8: no carries), then the bytes of each
    sum summed by one multiply (partial sums <= 64: none there either). 2.5x quicker than an area resize,
    which also only bounded the count; adding before multiplying does an eighth of the multiplies."""
    height, width = labels.shape
    ones = cv2.threshold(labels, 0, 1, cv2.THRESH_BINARY)[1]  # a new contiguous array
    rows = ones.view(np.uint64).reshape(height // BLOCK, BLOCK, width // BLOCK).sum(axis=1, dtype=np.uint64)
    return (rows * _BYTE_SUM) >> np.uint64(56)


def _coloured_blocks(labels: np.ndarray) -> np.ndarray:
    """uint8, nonzero where a BLOCK x BLOCK block holds a coloured pixel: each row's 8 pixels of a block read as
    one uint64, the block's 8 words OR-ed (no thresholding pass over the frame, no counting)."""
    height, width = labels.shape
    words = np.ascontiguousarray(labels).view(np.uint64).reshape(height // BLOCK, BLOCK, width // BLOCK)
    return (np.bitwise_or.reduce(words, axis=1) != 0).view(np.uint8)


SMALL_GROUPS = 8  # at most this many groups of fewer blocks than min_area are counted one by one


def _group_pixels(labels: np.ndarray, group: np.ndarray, boxes: list[list[int]], min_area: int) -> list[float]:
    """Coloured pixels per group of blocks, or its block count where that is already `min_area` or more (each
    block holds a pixel, so such a group is kept uncounted). The few smaller groups (a hand, a speck) that lie
    alone in their box are counted there; otherwise every group exactly, by `_block_counts`."""
    pixels = [blocks for *_, blocks in boxes]
    small = [j for j, p in enumerate(pixels) if p < min_area]
    if len(small) <= SMALL_GROUPS:
        for j in small:
            bx, by, bw, bh, blocks = boxes[j]
            if cv2.countNonZero(group[by:by + bh, bx:bx + bw]) != blocks:  # another group in its box
                break
            pixels[j] = cv2.countNonZero(labels[by * BLOCK:(by + bh) * BLOCK, bx * BLOCK:(bx + bw) * BLOCK])
        else:
            return pixels
    return np.bincount(group.ravel(), weights=_block_counts(labels).ravel(), minlength=len(boxes) + 1)[1:].tolist()


def _regions(labels: np.ndarray, min_area: int) -> list[tuple[int, int, np.ndarray]]:
    """Parts of the image that can hold a component of `min_area` pixels, as (x, y, labels of that part).

    Pixels that are 8-connected lie in equal or 8-adjacent blocks, so every component lies inside one
    connected group of non-empty blocks; a group with fewer than `min_area` pixels holds none worth
    keeping. Labelling only the groups that can is exact and, where the actor covers a fraction of the
    picture, cheaper than labelling the whole frame. Falls back to the whole image when the groups cover
    most of it (or the size is not a multiple of the block).
    """
    height, width = labels.shape
    whole = [(0, 0, labels)]
    if min_area <= 1 or height % BLOCK or width % BLOCK or labels.size < 64 * BLOCK * BLOCK:
        return whole
    # 16-bit ids (fewer blocks than 65535): the same labelling at half the cost of 32-bit ones
    _n, group, stats, _ = cv2.connectedComponentsWithStats(_coloured_blocks(labels), connectivity=8,
                                                           ltype=cv2.CV_16U)
    boxes = stats[1:].tolist()
    pixels = _group_pixels(labels, group, boxes, min_area)
    keep = [(j, box) for j, (box, p) in enumerate(zip(boxes, pixels, strict=True), start=1) if p >= min_area]
    if sum(box[4] for _, box in keep) * BLOCK**2 > labels.size // 2:
        return whole
    out = []
    for j, (bx, by, bw, bh, blocks) in keep:
        x, y = bx * BLOCK, by * BLOCK
        part = labels[y:y + bh * BLOCK, x:x + bw * BLOCK]
        groups = group[by:by + bh, bx:bx + bw]
        if cv2.countNonZero(groups) == blocks:  # no other group in the box: no mask needed
            out.append((x, y, part))
            continue
        # the other groups' blocks cleared in a copy: less than half the cost of a full-size mask to multiply by
        part = part.copy()
        part.reshape(bh, BLOCK, bw, BLOCK).transpose(0, 2, 1, 3)[(groups != j) & (groups != 0)] = 0
        out.append((x, y, part))
    return out


PROBE_FILL = 0.35  # a colour's pixels filling this share of their box are probed for being one piece first
PROBE_PIECES = 3  # a probed colour in at most this many pieces is read from the probe's labels (measured
# 91 vs 139 us a failed probe)


def find_components(labels: np.ndarray, min_area: int = 1, open_px: int = 0) -> list[Component]:
    """Every single-colour 8-connected component with at least `min_area` pixels (of the labels opened by
    `open_px` first: done per region, which gives the same as opening the whole image, at a fraction)."""
    out: list[Component] = []
    for ox, oy, part in _regions(labels, min_area):
        # the opened pixels are labelled; a component's colours are read under its mask, where the opened
        # labels are the labels, so the opened label image itself is never made
        for x, y, area, mask in _components_of(*_label_image(_solid(part, open_px)), min_area):
            roi = part[y:y + mask.shape[0], x:x + mask.shape[1]]
            lo, hi, _, _ = cv2.minMaxLoc(roi, mask)
            if lo == hi:
                out.append(Component(int(lo), area, ox + x, oy + y, mask))
                continue
            # fabrics touch: split by colour (only colours with enough pixels to matter)
            out.extend(_split_by_colour(roi, mask, int(lo), int(hi), min_area, ox + x, oy + y))
    return out


def _split_by_colour(roi: np.ndarray, mask: np.ndarray, lo: int, hi: int, min_area: int, ox: int, oy: int
                     ) -> Iterator[Component]:
    """The single-colour components of one component of several colours (`mask` 0/1 over its box `roi`, its
    labels `lo` to `hi`). The component's labels are taken out once (0 elsewhere): each colour's pixels are
    then one comparison of them, counted (not a range check and a mask per colour, and a masked histogram)."""
    own = cv2.multiply(roi, mask)
    for c in range(lo, hi + 1):
        sub = np.equal(own, c).view(np.uint8)
        count = cv2.countNonZero(sub)
        if count < min_area:  # too few to matter (or none: a label between the two)
            continue
        sx, sy, sw, sh = cv2.boundingRect(sub)
        sub = sub[sy:sy + sh, sx:sx + sw]
        # filling its box, usually still one piece: the labelling without stats says so at a third of
        # the cost; sparse (speckled grain, measured: 1 in 4 or fewer) it is labelled with stats at once
        if count >= PROBE_FILL * sw * sh:
            n, cc = cv2.connectedComponentsWithAlgorithm(sub, 8, _label_type(sub), cv2.CCL_GRANA)
            if n == 2:
                yield Component(c, count, ox + sx, oy + sy, sub)
                continue
            # a few pieces: each found in the probe's labels (a comparison, a count, and for a big one its box)
            # costs less than labelling again with stats
            few = n <= PROBE_PIECES + 1
            pieces = _few_pieces(cc, n, min_area) if few else _components_of(*_label_image(sub), min_area)
        else:
            pieces = _components_of(*_label_image(sub), min_area)
        for px, py, a, m in pieces:
            yield Component(c, a, ox + sx + px, oy + sy + py, m)


def _few_pieces(cc: np.ndarray, n: int, min_area: int) -> Iterator[tuple[int, int, int, np.ndarray]]:
    """What `_components_of` yields for labels `cc` of `n` ids (0 the background), without their stats."""
    for k in range(1, n):
        piece = cv2.compare(cc, k, cv2.CMP_EQ)
        area = cv2.countNonZero(piece)
        if area >= min_area:
            x, y, w, h = cv2.boundingRect(piece)
            yield x, y, area, (cc[y:y + h, x:x + w] == k).view(np.uint8)


def fast_partition(labels: np.ndarray) -> np.ndarray:
    """The production path as a full partition image (for tests against the reference)."""
    out = np.zeros(labels.shape, np.int64)
    for i, comp in enumerate(find_components(labels, 1), start=1):
        h, w = comp.mask.shape
        out[comp.y:comp.y + h, comp.x:comp.x + w][comp.mask > 0] = i
    return out


def biggest(components: list[Component], keep: dict[int, int], still_too: int = 0) -> list[tuple[int, Component]]:
    """The `keep[label]` biggest components of each colour, with their rank; by moving area, so a big
    still poster does not push a fabric out; and the `still_too` biggest by their whole area besides, so a
    fabric held still (legs while the arms wave), as still as the room once it is learned, is not pushed
    out by the specks that flicker in a room's shadows."""
    by_label: dict[int, list[Component]] = {}
    for c in components:
        by_label.setdefault(c.label, []).append(c)
    out = []
    for label, comps in sorted(by_label.items()):
        comps.sort(key=lambda c: (-c.area * (1 - 0.9 * c.static), c.y, c.x))
        chosen = comps[: keep.get(label, 0)]
        if still_too and len(comps) > len(chosen):
            ids = {id(c) for c in chosen}
            chosen += [c for c in sorted(comps, key=lambda c: (-c.area, c.y, c.x))[:still_too] if id(c) not in ids]
        out.extend(enumerate(chosen))
    return out


def _principal_moments(mask: np.ndarray, area: int) -> tuple[float, float, float, float, float, float]:
    """(m00, m10, m01, mu20, mu11, mu02) of a mask, as `cv2.moments(mask, binaryImage=True)` gives them. A 0/1
    mask's raw moments are its pixel sums either way (exact integers), and OpenCV's grey-level path finds them
    at a third of the binary path's cost (no thresholded copy); the central ones are then taken from them as
    OpenCV's binary path does (completeMomentState), operation for operation. Any other mask (m00 is not its
    pixel count) goes the binary way."""
    m = cv2.moments(mask)
    m00 = m["m00"]
    if m00 != area:
        m = cv2.moments(mask, binaryImage=True)
        return m["m00"], m["m10"], m["m01"], m["mu20"], m["mu11"], m["mu02"]
    m10, m01 = m["m10"], m["m01"]
    inv = 1.0 / m00
    cx, cy = m10 * inv, m01 * inv
    return m00, m10, m01, m["m20"] - m10 * cx, m["m11"] - m10 * cy, m["m02"] - m01 * cy


def oriented_box(comp: Component, colour: str, rank: int) -> MarkerBox:
    contours, _ = cv2.findContours(comp.mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    # the box and the extents depend only on the hull; ragged fabric edges make it far smaller than the contour
    hull = cv2.convexHull(contours[0] if len(contours) == 1 else np.concatenate(contours))
    (cx, cy), (bw, bh), angle = cv2.minAreaRect(hull)
    m00, m10, m01, mu20, mu11, mu02 = _principal_moments(comp.mask, comp.area)
    mx, my = m10 / m00, m01 / m00
    theta = 0.5 * math.atan2(2 * mu11, mu20 - mu02)
    ax, ay = math.cos(theta), math.sin(theta)
    # in plain floats, the same IEEE operations numpy does on the hull's few points, without its per-call cost
    pts = hull.reshape(-1, 2).tolist()
    along, across = [x * ax + y * ay for x, y in pts], [y * ax - x * ay for x, y in pts]
    extent = (max(along) - min(along), max(across) - min(across))
    return MarkerBox(
        colour=colour, rank=rank, area=comp.area,
        centroid=(comp.x + mx, comp.y + my),
        center=(comp.x + cx, comp.y + cy), size=(bw + 1, bh + 1), angle_deg=angle,
        axis=(ax, ay),
        length=float(extent[0]) + 1.0, width=float(extent[1]) + 1.0,
        static=round(comp.static, 3) if comp.static else comp.static,  # a float's round costs a string conversion
    )


def extract_markers(labels: np.ndarray, colours: list[str], keep: dict[str, int], min_area: int) -> list[MarkerBox]:
    """Label image -> the kept components of each colour as oriented boxes."""
    keep_by_label = {i: keep.get(c, 0) for i, c in enumerate(colours, start=1)}
    comps = find_components(labels, min_area)
    return [oriented_box(c, colours[c.label - 1], rank) for rank, c in biggest(comps, keep_by_label)]


# -- markers in a real room --------------------------------------------------------
@functools.cache
def _ellipse(size: int) -> np.ndarray:
    """The opening's kernel, made once per size (it was made per region and frame)."""
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))


def _solid(labels: np.ndarray, size: int) -> np.ndarray:
    """Nonzero where `open_labels` keeps a label (the labels themselves when nothing is opened)."""
    if size <= 1:
        return labels
    # beyond the edge is background (not OpenCV's default for erosion), so a crop opens as the whole image does
    return cv2.morphologyEx(cv2.compare(labels, 0, cv2.CMP_GT), cv2.MORPH_OPEN, _ellipse(size),
                            borderType=cv2.BORDER_CONSTANT, borderValue=0)


def open_labels(labels: np.ndarray, size: int) -> np.ndarray:
    """Labels less the specks and threads thinner than `size` pixels: a textured background (fur, wood, a
    print) speckles in marker colours, and its specks would merge with a fabric that touches them."""
    return labels if size <= 1 else cv2.bitwise_and(labels, _solid(labels, size))


STILL_KEEP = 4  # per colour, the biggest blobs by whole area kept as well as those by moving area (biggest)
RAGGED_FILL = 0.35  # a component filling less of its bounding box than this is searched for a solid core
_CORE_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
_SLIVER_KERNEL = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))


class MarkerFinder:
    """Label images -> candidate marker boxes in a real room, several per colour, for the body to choose.

    Each component is reported with the share of its pixels that show the room's own colour, unchanged for
    seconds (`static`, from the segment's RoomModel); where a blob is partly static (a fabric touching a
    cushion of its colour) its moving part is a candidate of its own. The `keep` per colour are chosen by
    `biggest` (by moving area); the skeleton decides between them.
    """

    def __init__(self, colours: list[str], keep: dict[str, int], min_area: int, open_px: int = 3) -> None:
        self.colours = colours
        self.keep = {i: keep.get(c, 0) for i, c in enumerate(colours, start=1)}
        self.min_area = min_area
        self.open_px = open_px

    @staticmethod
    def _room_at(static: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        """The room's mask at the labels' size, each cell repeated (0 where an odd size leaves a last row or
        column without a cell), made once a frame: a part's still pixels are then a crop of it, not a resize
        of its own. Repeated by a merge (columns) and a broadcast (rows): a fifth of the cost of OpenCV's
        nearest-neighbour resize, which gives the same pixels."""
        height, width = shape[:2]
        rows, cols = static.shape
        step = width // cols  # the RoomModel's: half resolution
        full = np.empty((rows, step, cols * step), np.uint8)
        full[:] = cv2.merge([static] * step).reshape(rows, 1, cols * step)
        full = full.reshape(rows * step, cols * step)
        if full.shape != (height, width):
            full = cv2.copyMakeBorder(full[:height, :width], 0, max(0, height - full.shape[0]), 0,
                                      max(0, width - full.shape[1]), cv2.BORDER_CONSTANT, value=0)
        return full

    def __call__(self, labels: np.ndarray, still: np.ndarray | None = None) -> list[MarkerBox]:
        """`still`: the segment's RoomModel mask (half resolution, 255 = the room's colour, unchanged)."""
        comps = find_components(labels, self.min_area, self.open_px)
        # hasNonZero stops at the first still pixel (a sixth of numpy's any on the half-size mask)
        seen = comps and still is not None and still.size > 0 and cv2.hasNonZero(still)
        room_at = self._room_at(still, labels.shape) if seen else None
        scored: list[Component] = []
        for comp in comps:
            parts = [comp]
            h, w = comp.mask.shape
            if comp.area < RAGGED_FILL * w * h and comp.area >= 3 * self.min_area:
                # a fabric caught in a patch of speckled fur or grain: its solid core is a candidate too. The
                # opening's two steps taken apart (as morphologyEx takes them): where nothing survives the
                # erosion (a third to a half of them on the hard preset and the corpus) there is no core to
                # dilate and label
                core = cv2.erode(comp.mask, _CORE_KERNEL)
                if cv2.hasNonZero(core):
                    solid = cv2.dilate(core, _CORE_KERNEL)
                    parts += [Component(comp.label, a, comp.x + x, comp.y + y, m)
                              for x, y, a, m in _components_of(*_label_image(solid), self.min_area)]
            for part in parts:
                if room_at is not None:
                    h, w = part.mask.shape
                    room = cv2.bitwise_and(room_at[part.y:part.y + h, part.x:part.x + w], part.mask)
                    still_px = cv2.countNonZero(room)
                    part.static = still_px / part.area
                    # a fabric against a still thing of its colour: its moving part too (none on a still actor)
                    if part.static > 0.1 and part.area - still_px >= self.min_area:
                        # opened: the room's coarser grid leaves slivers of "moving" pixels along still edges
                        moving = cv2.morphologyEx(cv2.bitwise_and(part.mask, cv2.bitwise_not(room)),
                                                  cv2.MORPH_OPEN, _SLIVER_KERNEL)
                        scored.extend(Component(part.label, a, part.x + x, part.y + y, m)
                                      for x, y, a, m in _components_of(*_label_image(moving), self.min_area))
                scored.append(part)
        return [oriented_box(c, self.colours[c.label - 1], rank) for rank, c in biggest(scored, self.keep, STILL_KEEP)]
