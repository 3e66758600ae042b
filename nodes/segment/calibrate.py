"""Learn a colour table from one frame of the actor: `python -m nodes.segment.calibrate IMAGE [--out table.yaml]`.

Saturated pixels are clustered (k-means) on seed hue (as a circle),
saturation and value; a cluster of fabric size (not a speck, not a wall) is a
fabric. Its filter gets a narrow hue range (its 2-98 % hue spread plus a
margin) and loose S/V ranges, as the seed's report recommends; near-twin
clusters (one fabric in light and shade) are merged.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np
import yaml

from nodes.segment.core import ColourTable, Filter, LabelLut, label_counts, seed_hsv

NAMES = [(0, 17, "red"), (17, 66, "yellow"), (66, 150, "green"), (150, 255, "blue"), (255, 345, "pink"),
         (345, 360, "red")]
DRAW = {"blue": 200, "red": 160, "pink": 120, "yellow": 80, "green": 40}


def _name(hue: int) -> str:
    return next(n for lo, hi, n in NAMES if lo <= hue < hi)


def calibrate(bgr: np.ndarray, min_fraction: float = 0.004, max_fraction: float = 0.12, min_s: int = 100,
              min_v: int = 15, margin: int = 5, clusters: int = 10, seed: int = 0) -> ColourTable:
    """Cluster saturated pixels in (hue, S, V); each compact, fabric-sized cluster becomes a filter."""
    h, s, v = seed_hsv(bgr)
    mask = (s >= min_s) & (v >= min_v)
    if mask.sum() < min_fraction * h.size:
        raise ValueError("no saturated colour found: is the actor with the fabrics in view and lit?")
    hh = np.radians(h[mask].astype(np.float32))
    sf, vf = s[mask].astype(np.float32) / 255, v[mask].astype(np.float32) / 255
    features = np.stack([np.cos(hh) * 1, np.sin(hh) * 1, sf * 1.5, vf * 2], axis=1)
    rng = np.random.default_rng(seed)
    sample = features[rng.choice(len(features), min(len(features), 20000), replace=False)]
    cv2.setRNGSeed(seed)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    k = min(clusters, len(sample))
    _, _, centres = cv2.kmeans(sample, k, None, criteria, 3, cv2.KMEANS_PP_CENTERS)
    labels = np.argmin(((features[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
    hue_all, s_all, v_all = h[mask], s[mask], v[mask]
    found = []
    for c in range(k):
        sel = labels == c
        n = int(sel.sum())
        if n < min_fraction * h.size:
            continue  # a speck, not a fabric
        hue = hue_all[sel].astype(np.float64)
        centre = float(np.degrees(np.arctan2(np.sin(np.radians(hue)).mean(), np.cos(np.radians(hue)).mean()))) % 360
        offs = ((hue - centre + 180) % 360) - 180
        v_lo, v_hi = np.percentile(v_all[sel], [6, 99.5])
        found.append({"centre": centre, "lo": float(np.percentile(offs, 4)), "hi": float(np.percentile(offs, 96)),
                      "s_min": float(np.percentile(s_all[sel], 2)), "s_med": float(np.median(s_all[sel])),
                      "v_med": float(np.median(v_all[sel])),
                      "v_lo": float(v_lo), "v_hi": float(v_hi), "n": n})
    merged: list[dict] = []
    for f in sorted(found, key=lambda x: -x["n"]):  # one fabric in light and shade: merge into the bigger part
        twin = next((m for m in merged if abs((m["centre"] - f["centre"] + 180) % 360 - 180) < 15
                     and abs(m["s_med"] - f["s_med"]) < 40 and abs(m["v_med"] - f["v_med"]) < 45), None)
        if twin is None:
            merged.append(f)
            continue
        shift = (f["centre"] - twin["centre"] + 180) % 360 - 180
        twin.update(lo=min(twin["lo"], f["lo"] + shift), hi=max(twin["hi"], f["hi"] + shift), n=twin["n"] + f["n"],
                    s_min=min(twin["s_min"], f["s_min"]), v_lo=min(twin["v_lo"], f["v_lo"]),
                    v_hi=max(twin["v_hi"], f["v_hi"]))
    merged = [m for m in merged if m["n"] <= max_fraction * h.size]  # a wall or a floor, not a fabric
    if not merged:
        raise ValueError("no fabric-sized colour cluster found")
    filters = []
    used: dict[str, int] = {}
    for m in sorted(merged, key=lambda x: x["centre"]):
        name = _name(int(m["centre"]))
        used[name] = used.get(name, 0) + 1
        name = name if used[name] == 1 else f"{name}{used[name]}"
        lo = int(np.floor(m["centre"] + m["lo"])) - margin
        hi = int(np.ceil(m["centre"] + m["hi"])) + margin
        filters.append(Filter(colour=name, draw=1, h=(lo % 360, hi % 360),
                              s=(int(max(min_s - 20, m["s_min"] - 20)), 255),
                              v=(int(max(0, m["v_lo"] - 6)), int(min(255, m["v_hi"] + 40)))))
    taken: set[int] = set()
    for f in filters:
        draw = DRAW.get(f.colour, 250)
        while draw in taken:
            draw -= 1
        taken.add(draw)
        f.draw = draw
    return ColourTable(name="calibrated", filters=filters).by_draw()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nodes.segment.calibrate", description=__doc__.split("\n\n")[0])
    ap.add_argument("image", type=Path, help="a frame with the actor and every fabric in view")
    ap.add_argument("--out", type=Path, help="write the table here (YAML), for filters:=FILE")
    ap.add_argument("--min-fraction", type=float, default=0.004, help="smallest fabric, as a fraction of the frame")
    ap.add_argument("--clusters", type=int, default=10, help="k-means clusters (more than the fabrics)")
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
