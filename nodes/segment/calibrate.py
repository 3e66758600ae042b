"""Learn a colour table from one frame of the actor: `python -m nodes.segment.calibrate IMAGE [--out table.yaml]`.

Saturated pixels are clustered (k-means) on seed hue (as a circle),
saturation and value. A colour is only a fabric where it also forms a piece
of cloth: its biggest blob must be compact (solid, fabric-sized), which is
what tells the yellow fabric from a warm wall or floor of the same hue.
Clusters whose blobs touch and look alike (one fabric in light and shade)
become one fabric. Each fabric gets a narrow hue range (its blob's hue
spread plus a margin), and the S and V bounds that best separate its blob
from the rest of the picture (the F1 score over a few candidate bounds).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np
import yaml

from body.model import wrap, wrap_array
from nodes.segment.core import ColourTable, Filter, LabelLut, label_counts, seed_hsv

NAMES = [(0, 17, "red"), (17, 66, "yellow"), (66, 150, "green"), (150, 255, "blue"), (255, 330, "pink"),
         (330, 360, "red")]
DRAW = {"blue": 200, "red": 160, "pink": 120, "yellow": 80, "green": 40}
PALE_RED_S = 200  # a red-hued fabric less saturated than this is pink (the seed's pink: S 135-155, red: 160+)


def _circular_mean(hue: np.ndarray) -> float:
    r = np.radians(hue.astype(np.float64))
    return float(np.degrees(np.arctan2(np.sin(r).mean(), np.cos(r).mean()))) % 360


def _biggest_blob(member: np.ndarray) -> np.ndarray | None:
    member = cv2.morphologyEx(member, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, cc, stats, _ = cv2.connectedComponentsWithStats(member, connectivity=8)
    return (cc == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8) if n > 1 else None


def _hull(blob: np.ndarray) -> np.ndarray:
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return cv2.convexHull(np.concatenate(contours))


def _is_fabric(blob: np.ndarray, min_px: int, max_px: int, min_solidity: float) -> bool:
    """Fabric-sized, solid, and wholly in view: what a wall, a floor or a speck of the same colour is not."""
    blob = cv2.morphologyEx(blob, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))  # folds and speckle inside
    area = int(np.count_nonzero(blob))
    x, y, w, h = cv2.boundingRect(blob)
    if not min_px <= area <= max_px or x == 0 or y == 0 or x + w == blob.shape[1] or y + h == blob.shape[0]:
        return False
    hull = cv2.contourArea(_hull(blob))
    return hull > 0 and area / hull >= min_solidity


def _same_fabric(part: dict, grown: np.ndarray, fabric: dict) -> bool:
    """One fabric in light and shade: blobs that touch and look alike, or a fold of like hue inside its outline."""
    dh = abs(wrap(fabric["centre"] - part["centre"]))
    if dh >= 30 or not np.count_nonzero(grown & (fabric["blob"] > 0)):
        return False
    if dh < 20 and abs(fabric["s_med"] - part["s_med"]) < 45:
        return True
    outline = cv2.fillPoly(np.zeros_like(fabric["blob"]), [_hull(fabric["blob"])], 1)
    return np.count_nonzero(outline & part["blob"]) >= 0.5 * np.count_nonzero(part["blob"])


def _best_bounds(h, s, v, blob: np.ndarray, hue_ok: np.ndarray) -> tuple[tuple[int, int], tuple[int, int]]:
    """S and V ranges that best tell the blob from everything else (F1 over candidates from its percentiles)."""
    inside = blob > 0
    bs, bv = s[inside], v[inside]
    s_opts = sorted({int(max(0, np.percentile(bs, q) - 8)) for q in (0.5, 2, 5, 10, 20)})
    s_max_opts = sorted({255, int(min(255, np.percentile(bs, 99.5) + 10))})
    v_opts = sorted({int(max(0, np.percentile(bv, q) - 6)) for q in (0.5, 2, 5, 10)})
    v_hi = int(min(255, np.percentile(bv, 99.5) + 40))
    best, best_f1 = ((s_opts[0], 255), (v_opts[0], v_hi)), -1.0
    for s_lo in s_opts:
        for s_hi in s_max_opts:
            for v_lo in v_opts:
                sel = hue_ok & (s >= s_lo) & (s <= s_hi) & (v >= v_lo) & (v <= v_hi)
                tp = int(np.count_nonzero(sel & inside))
                f1 = 2 * tp / (int(np.count_nonzero(sel)) + int(np.count_nonzero(inside)))
                if f1 > best_f1 + 1e-3:
                    best, best_f1 = ((s_lo, s_hi), (v_lo, v_hi)), f1
    return best


def calibrate(bgr: np.ndarray, min_fraction: float = 0.002, max_fraction: float = 0.12, min_s: int = 90,
              min_v: int = 8, margin: int = 4, clusters: int = 12, min_solidity: float = 0.55,
              seed: int = 0) -> ColourTable:
    """Cluster saturated pixels in (hue, S, V); each cluster that forms a fabric-like blob becomes a filter."""
    h, s, v = seed_hsv(bgr)
    mask = (s >= min_s) & (v >= min_v)
    if mask.sum() < min_fraction * h.size:
        raise ValueError("no saturated colour found: is the actor with the fabrics in view and lit?")
    hh = np.radians(h[mask].astype(np.float32))
    features = np.stack([np.cos(hh), np.sin(hh), s[mask] / 255 * 1.5, v[mask] / 255 * 2], axis=1).astype(np.float32)
    rng = np.random.default_rng(seed)
    sample = features[rng.choice(len(features), min(len(features), 20000), replace=False)]
    cv2.setRNGSeed(seed)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    k = min(clusters, len(sample))
    _, _, centres = cv2.kmeans(sample, k, None, criteria, 3, cv2.KMEANS_PP_CENTERS)
    cluster = np.full(h.shape, -1, np.int32)
    cluster[mask] = np.argmin(((features[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
    blobs: list[dict] = []
    for c in range(k):
        blob = _biggest_blob((cluster == c).astype(np.uint8))
        if blob is not None:
            inside = (blob > 0) & mask
            blobs.append({"blob": blob, "n": int(inside.sum()), "centre": _circular_mean(h[inside]),
                          "s_med": float(np.median(s[inside]))})
    merged: list[dict] = []
    for f in sorted(blobs, key=lambda x: -x["n"]):  # biggest first: a part joins the fabric it belongs to
        grown = cv2.dilate(f["blob"], np.ones((7, 7), np.uint8)) > 0
        twin = next((m for m in merged if _same_fabric(f, grown, m)), None)
        if twin is None:
            merged.append(f)
        else:
            twin["blob"] = cv2.bitwise_or(twin["blob"], f["blob"])
    merged = [m for m in merged if _is_fabric(m["blob"], int(min_fraction * h.size), int(max_fraction * h.size),
                                              min_solidity)]
    if not merged:
        raise ValueError("no fabric-like colour blob found (is every fabric in view, none cut by the frame edge?)")
    filters = []
    for m in merged:
        inside = (m["blob"] > 0) & mask
        centre = _circular_mean(h[inside])
        offs = wrap_array(h[inside] - centre)
        lo = int(np.floor(centre + np.percentile(offs, 1))) - margin
        hi = int(np.ceil(centre + np.percentile(offs, 99))) + margin
        hue = (lo % 360, hi % 360)
        probe = Filter(colour="x", draw=1, h=hue)
        s_rng, v_rng = _best_bounds(h, s, v, m["blob"], probe.hue_mask(h))
        name = next(n for a, b, n in NAMES if a <= int(centre) < b)
        if name == "red" and np.median(s[inside]) < PALE_RED_S:
            name = "pink"
        filters.append((name, float(np.median(s[inside])), Filter(colour=name, draw=1, h=hue, s=s_rng, v=v_rng)))
    # two of one name: the most saturated red keeps "red", a paler one is pink; others get a number
    used: dict[str, int] = {}
    taken: set[int] = set()
    out = []
    for name, _sat, f in sorted(filters, key=lambda t: (t[0], -t[1])):
        if name == "red" and used.get("red") and not used.get("pink"):
            name = "pink"
        used[name] = used.get(name, 0) + 1
        f.colour = name if used[name] == 1 else f"{name}{used[name]}"
        draw = DRAW.get(name, 250)
        while draw in taken:
            draw -= 1
        taken.add(draw)
        f.draw = draw
        out.append(f)
    return ColourTable(name="calibrated", filters=out).by_draw()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nodes.segment.calibrate", description=__doc__.split("\n\n")[0])
    ap.add_argument("image", type=Path, help="a frame with the actor and every fabric in view")
    ap.add_argument("--out", type=Path, help="write the table here (YAML), for filters:=FILE")
    ap.add_argument("--min-fraction", type=float, default=0.002, help="smallest fabric, as a fraction of the frame")
    ap.add_argument("--clusters", type=int, default=12, help="k-means clusters (more than the fabrics)")
    ns = ap.parse_args(argv)
    cv2.setNumThreads(1)
    bgr = cv2.imread(str(ns.image), cv2.IMREAD_COLOR) if ns.image.is_file() else None
    if bgr is None:
        print(f"error: {ns.image}: not a readable image (give a PNG or JPEG frame)", file=sys.stderr)
        return 2
    try:
        table = calibrate(bgr, ns.min_fraction, clusters=ns.clusters)
    except ValueError as exc:
        print(f"error: {ns.image}: {exc}", file=sys.stderr)
        return 2
    counts = label_counts(LabelLut(table, cache=False)(bgr), table)
    print(f"found {len(table.filters)} fabric colours:")
    for f in table.filters:
        print(f"  {f.colour:<8} H {f.h[0]:>3}-{f.h[1]:<3} S >= {f.s[0]:<3} V >= {f.v[0]:<3} {counts[f.colour]:>7} px")
    text = yaml.safe_dump(table.model_dump(mode="json"), sort_keys=False)
    if ns.out:
        tmp = ns.out.with_suffix(".tmp")
        tmp.write_text("# learnt by python -m nodes.segment.calibrate from " + ns.image.name + "\n" + text)
        tmp.replace(ns.out)
        print(f"wrote {ns.out} (use filters:={ns.out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
