"""Connected components per colour and their oriented boxes.

Reference: the seed's Union-Find on disjoint sets (path compression, union
towards the lower index y*width+x), extended from its 4 to 8 neighbours and
made colour-aware: two pixels join only when they carry the same label.

Production: one OpenCV 8-connected labelling of all coloured pixels at once;
a component that turns out to hold more than one colour (two fabrics
touching) is split again by colour inside its bounding box. That is exactly
the per-colour partition, at the cost of one labelling instead of five.
"""

from __future__ import annotations

import math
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
    mask: np.ndarray  # uint8 0/255 over the bounding box


def _split_by_colour(labels_roi: np.ndarray, mask: np.ndarray, x: int, y: int, min_area: int) -> list[Component]:
    out = []
    for c in np.unique(labels_roi[mask]):
        sub = ((labels_roi == c) & mask).astype(np.uint8)
        _n, cc, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(sub, 8, cv2.CV_32S, cv2.CCL_GRANA)
        for k in np.nonzero(stats[1:, cv2.CC_STAT_AREA] >= min_area)[0] + 1:
            sx, sy, sw, sh, area = (int(v) for v in stats[k])
            m = (cc[sy:sy + sh, sx:sx + sw] == k).astype(np.uint8) * 255
            out.append(Component(int(c), area, x + sx, y + sy, m))
    return out


def find_components(labels: np.ndarray, min_area: int = 1) -> list[Component]:
    """Every single-colour 8-connected component with at least `min_area` pixels."""
    _n, cc, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(labels, 8, cv2.CV_32S, cv2.CCL_GRANA)
    out: list[Component] = []
    for k in np.nonzero(stats[1:, cv2.CC_STAT_AREA] >= min_area)[0] + 1:
        x, y, w, h, area = (int(v) for v in stats[k])
        roi = labels[y:y + h, x:x + w]
        mask = cc[y:y + h, x:x + w] == k
        colours = roi[mask]
        lo, hi = int(colours.min()), int(colours.max())
        if lo == hi:
            out.append(Component(lo, area, x, y, mask.astype(np.uint8) * 255))
        else:
            out.extend(_split_by_colour(roi, mask, x, y, min_area))
    return out


def fast_partition(labels: np.ndarray) -> np.ndarray:
    """The production path as a full partition image (for tests against the reference)."""
    out = np.zeros(labels.shape, np.int64)
    for i, comp in enumerate(find_components(labels, 1), start=1):
        h, w = comp.mask.shape
        out[comp.y:comp.y + h, comp.x:comp.x + w][comp.mask > 0] = i
    return out


def biggest(components: list[Component], keep: dict[int, int]) -> list[tuple[int, Component]]:
    """The `keep[label]` biggest components of each colour, with their rank."""
    by_label: dict[int, list[Component]] = {}
    for c in components:
        by_label.setdefault(c.label, []).append(c)
    out = []
    for label, comps in sorted(by_label.items()):
        comps.sort(key=lambda c: (-c.area, c.y, c.x))
        out.extend((rank, c) for rank, c in enumerate(comps[: keep.get(label, 0)]))
    return out


def oriented_box(comp: Component, colour: str, rank: int) -> MarkerBox:
    contours, _ = cv2.findContours(comp.mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    pts = np.concatenate(contours).reshape(-1, 2).astype(np.float32)
    (cx, cy), (bw, bh), angle = cv2.minAreaRect(pts)
    m = cv2.moments(comp.mask, binaryImage=True)
    mx, my = m["m10"] / m["m00"], m["m01"] / m["m00"]
    theta = 0.5 * math.atan2(2 * m["mu11"], m["mu20"] - m["mu02"])
    ax, ay = math.cos(theta), math.sin(theta)
    rel = pts - np.array([mx, my], np.float32)
    along = rel @ np.array([ax, ay], np.float32)
    across = rel @ np.array([-ay, ax], np.float32)
    return MarkerBox(
        colour=colour, rank=rank, area=comp.area,
        centroid=(comp.x + mx, comp.y + my),
        center=(comp.x + cx, comp.y + cy), size=(bw + 1, bh + 1), angle_deg=angle,
        axis=(ax, ay),
        length=float(along.max() - along.min()) + 1.0,
        width=float(across.max() - across.min()) + 1.0,
    )


def extract_markers(labels: np.ndarray, colours: list[str], keep: dict[str, int], min_area: int) -> list[MarkerBox]:
    """Label image -> the kept components of each colour as oriented boxes."""
    keep_by_label = {i: keep.get(c, 0) for i, c in enumerate(colours, start=1)}
    comps = find_components(labels, min_area)
    return [oriented_box(c, colours[c.label - 1], rank) for rank, c in biggest(comps, keep_by_label)]
