"""motion.csv and motion.bvh, written as the poses are solved.

Part of the skeleton's work (DESIGN.md's outputs), so it lives beside the
solver: the node and the bench's single-process loop write the same files
through this one class.
"""

from __future__ import annotations

from pathlib import Path

from body.bvh import BvhWriter
from body.model import BodyModel
from body.motion_csv import MotionCsvWriter
from body.rig import Rig
from nodes.skeleton.core import Solution

NAMES = ("motion.csv", "motion.bvh")  # what MotionFiles writes into its folder


class MotionFiles:
    """Opened on the first pose (its frame rate fixes the BVH header, its hips the BVH's origin); flushed
    once a second of motion, so a killed run leaves whole rows behind. The BVH is in metres for an actor
    `height` m tall, with `skeleton`'s joint names (body.rig)."""

    def __init__(self, out: Path, body: BodyModel, height: float = 1.75, skeleton: str = "members") -> None:
        self.out = out
        self.body = body
        self.rig = Rig.build(body, skeleton, height)
        self.csv: MotionCsvWriter | None = None
        self.bvh: BvhWriter | None = None
        self.first_stamp = 0

    def write(self, seq: int, stamp_ns: int, fps: float, height: int, sol: Solution,
              rel: dict[str, float | None]) -> None:
        """Raises OSError when the folder cannot be written."""
        if self.csv is None or self.bvh is None:
            self.out.mkdir(parents=True, exist_ok=True)
            self.csv = MotionCsvWriter(self.out / NAMES[0], self.body, flush_every=max(1, int(fps)))
            self.bvh = BvhWriter(self.out / NAMES[1], self.body, 1.0 / fps, height, self.rig)
            self.first_stamp = stamp_ns
        self.csv.write(seq, (stamp_ns - self.first_stamp) / 1e9, sol.root, sol.abs_deg, rel, sol.conf)
        self.bvh.write(sol.root, rel)
        if self.bvh.frames % self.csv.flush_every == 0:
            self.bvh.flush()

    @property
    def rows(self) -> int:
        return self.csv.rows if self.csv is not None else 0

    def close(self) -> None:
        for w in (self.csv, self.bvh):
            if w is not None:
                w.close()
