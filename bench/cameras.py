"""Camera calibration on the fake rig (issue 16's first target): each session's board images drawn, the board
found, the rig calibrated, every camera compared with the rig's truth. Targets: reprojection RMS <= 0.5 px,
position within 1 cm, rotation within 0.5 deg."""

from __future__ import annotations

import sys
import time

import numpy as np

from bench import print_table as _table
from cameras.board import detect
from cameras.calibrate import calibrate_rig
from cameras.camera import rotation_error_deg
from cameras.fake import RIG_BOARD, board_poses, board_views, make_rig

SEEDS = (0, 1, 2)



def bench_calibration(seeds: tuple[int, ...] = SEEDS, cameras: int = 2) -> list[list[object]]:
    rows: list[list[object]] = []
    worst = {"rms": 0.0, "pos": 0.0, "rot": 0.0}
    for seed in seeds:
        truth = make_rig(cameras)
        t0 = time.perf_counter()
        views = board_views(truth, board_poses(truth, RIG_BOARD, seed=seed), RIG_BOARD, seed=seed)
        t1 = time.perf_counter()
        dets = {c.name: {k: d for k, img in views[c.name].items() if (d := detect(RIG_BOARD, img)) is not None}
                for c in truth}
        t2 = time.perf_counter()
        result = calibrate_rig(RIG_BOARD, dets, {c.name: (c.width, c.height) for c in truth})
        t3 = time.perf_counter()
        for c, got in zip(truth, result.cameras, strict=True):
            rms = result.rms_px[c.name]
            pos = float(np.linalg.norm(got.centre - c.centre)) * 100
            rot = rotation_error_deg(got.R, c.R)
            worst = {"rms": max(worst["rms"], rms), "pos": max(worst["pos"], pos), "rot": max(worst["rot"], rot)}
            rows.append([seed, c.name, f"{len(dets[c.name])}/{len(views[c.name])}", f"{rms:.3f}", f"{pos:.2f}",
                         f"{rot:.3f}", f"{got.K[0, 0] - c.K[0, 0]:+.2f}",
                         f"{np.abs(got.K[:2, 2] - c.K[:2, 2]).max():.2f}", result.shared_views, result.floor_count,
                         f"{t1 - t0:.1f}/{t2 - t1:.1f}/{t3 - t2:.1f}"])
    rows.append(["worst", "", "", f"{worst['rms']:.3f}", f"{worst['pos']:.2f}", f"{worst['rot']:.3f}", "", "", "",
                 "", ""])
    rows.append(["target", "", "", "<= 0.5", "<= 1.0", "<= 0.5", "", "", "", "", ""])
    return rows


def main(argv: list[str] | None = None) -> int:
    rows = bench_calibration()
    _table(f"calibration on the fake rig (2 VGA webcams 70 deg apart, 3 m; board {RIG_BOARD.describe()})",
           ["seed", "camera", "frames found", "RMS px", "position cm", "rotation deg", "f err px", "centre err px",
            "shared", "floor", "draw/detect/solve s"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
