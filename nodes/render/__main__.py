"""Play a recorded motion on the character, no camera needed.

    python -m nodes.render runs/demo/motion.csv --out render.mp4 [--character gingy|cylinders|seed_gingy|FILE]
    python -m nodes.render runs/demo/motion.bvh --out render.mp4

The seed's "the file is applied on the animated figure".
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from body.bvh import BvhError, bvh_member_angles, read_bvh
from body.model import BodyError, forward_kinematics, load_body, relative_from_absolute
from body.motion_csv import read_motion_csv
from nodes.render.character import CharacterError
from nodes.render.renderer import CharacterRenderer, RenderError
from nodes.render.video import VideoFile


def load_motion(path: Path, body) -> tuple[list[tuple[dict, tuple[float, float]]], float]:
    """Frames of (abs angles, root) and the frame rate, from motion.csv or motion.bvh."""
    if path.suffix.lower() == ".bvh":
        bvh = read_bvh(path)
        motion = bvh_member_angles(bvh, body)
        x0, y0 = body.position
        return [(a, (x0 + r[0], y0 + r[1])) for a, r in motion.frames], round(1.0 / bvh.frame_time, 3)
    rows = read_motion_csv(path)
    if not rows or "abs_torso" not in rows[0]:
        raise ValueError(f"{path}: not a motion.csv (needs frame, time_s, root_x, root_y, abs_<member> columns)")
    frames = []
    for row in rows:
        angles = {m: float(row[f"abs_{m}"]) for m in body.members if row.get(f"abs_{m}")}
        frames.append((angles, (float(row["root_x"]), float(row["root_y"]))))
    times = [float(r["time_s"]) for r in rows]
    fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else 30.0
    return frames, fps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nodes.render", description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("motion", type=Path, help="motion.csv or motion.bvh")
    ap.add_argument("--out", type=Path, default=Path("render.mp4"))
    ap.add_argument("--character", default="gingy")
    ap.add_argument("--body", default="full_body")
    ap.add_argument("--size", default="640x480")
    ns = ap.parse_args(argv)
    try:
        width, height = (int(v) for v in ns.size.lower().split("x"))
        body = load_body(ns.body)
        if not ns.motion.is_file():
            raise ValueError(f"{ns.motion}: no such motion file")
        frames, fps = load_motion(ns.motion, body)
        renderer = CharacterRenderer(body, ns.character, width, height)
    except (ValueError, BodyError, BvhError, CharacterError, RenderError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    video = VideoFile(ns.out, fps)
    for i, (angles, root) in enumerate(frames):
        rel = relative_from_absolute(body, angles)
        fk = forward_kinematics(body, {k: v for k, v in rel.items() if v is not None}, root,
                                min(width / 640, height / 480))
        video.write(renderer.render({n: (s.joint, s.abs_deg) for n, s in fk.items()}))
        if (i + 1) % 100 == 0:
            print(f"{i + 1}/{len(frames)} frames", flush=True)
    video.close()
    print(f"wrote {ns.out} ({video.frames} frames at {fps:g} fps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
