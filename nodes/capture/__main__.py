"""Write frames of any source as PNG files, for calibration or use outside the graph.

    python -m nodes.capture --source synthetic --motion wave --frames 90 --write DIR [--preset studio]
    python -m nodes.capture --source camera --frames 1 --write DIR   # a frame to calibrate the colours on

Writes DIR/frame_000000.png ...; the fake camera also writes DIR/truth.csv
(the columns of motion.csv).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2

from body.model import BodyError, load_body
from body.motion_csv import MotionCsvWriter
from nodes.capture.sources import SourceError, open_source
from nodes.capture.synthetic import PRESETS


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nodes.capture", description=__doc__.split("\n\n")[0])
    ap.add_argument("--source", default="synthetic",
                    help="synthetic, camera, a device index, a video file, an image folder or a .mcap log")
    ap.add_argument("--motion", default="wave", help="built-in motion name or a .bvh file")
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--preset", default="plain", choices=sorted(PRESETS))
    ap.add_argument("--body", default="full_body")
    ap.add_argument("--size", default="640x480", help="WIDTHxHEIGHT")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--write", type=Path, required=True, metavar="DIR")
    ns = ap.parse_args(argv)
    try:
        width, height = (int(v) for v in ns.size.lower().split("x"))
        body = load_body(ns.body)
        src = open_source(ns.source, body=body, motion=ns.motion, fps=ns.fps, width=width, height=height,
                          realism=PRESETS[ns.preset], seed=ns.seed)
    except (ValueError, BodyError, SourceError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    ns.write.mkdir(parents=True, exist_ok=True)
    truth = MotionCsvWriter(ns.write / "truth.csv", body) if ns.source == "synthetic" else None
    n = 0
    try:
        for i in range(ns.frames):
            frame = src.read()
            if frame is None:
                break
            cv2.imwrite(str(ns.write / f"frame_{i:06d}.png"), frame.image)
            if truth is not None and frame.truth is not None:
                t = frame.truth
                truth.write(i, i / src.fps, t.root, t.abs_deg, t.rel_deg, {m: 1.0 for m in body.members})
            n += 1
            if n % 30 == 0:
                print(f"{n}/{ns.frames} frames", flush=True)
    finally:
        src.close()
        if truth is not None:
            truth.close()
    print(f"wrote {n} frames{' and truth.csv' if truth is not None else ''} to {ns.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
