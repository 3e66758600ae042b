"""Segment one picture: `python -m nodes.segment IMAGE [--filters seed] [--out labels.png]`.

Writes the seed-style filtered image (pixel = the filter's draw value) and
prints the pixel count of each colour.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2

from nodes.segment.core import LabelLut, TableError, label_counts, load_table, method1, method2


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nodes.segment", description=__doc__.split("\n\n")[0])
    ap.add_argument("image", type=Path, help="a picture (PNG, JPEG, ...)")
    ap.add_argument("--filters", default="seed", help="colour table: built-in name (seed, seed-demo) or YAML file")
    ap.add_argument("--method", choices=["lut", "method1", "method2"], default="lut")
    ap.add_argument("--out", type=Path, help="write the seed-style filtered image here (PNG)")
    ns = ap.parse_args(argv)
    cv2.setNumThreads(1)
    try:
        table = load_table(ns.filters)
    except TableError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    bgr = cv2.imread(str(ns.image), cv2.IMREAD_COLOR)
    if bgr is None:
        print(f"error: {ns.image}: not a readable image (give a PNG or JPEG file)", file=sys.stderr)
        return 2
    if ns.method == "lut":
        labels = LabelLut(table)(bgr)
    else:
        labels = (method1 if ns.method == "method1" else method2)(bgr, table)
    total = labels.size
    for colour, n in label_counts(labels, table).items():
        print(f"{colour:<8} {n:>8} px  {100 * n / total:6.2f} %")
    if ns.out:
        tmp = ns.out.with_name(ns.out.stem + ".tmp" + (ns.out.suffix or ".png"))
        if not cv2.imwrite(str(tmp), table.draw_values()[labels]):
            print(f"error: {ns.out}: cannot write the image (check the folder and extension)", file=sys.stderr)
            return 2
        tmp.replace(ns.out)
        print(f"wrote {ns.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
