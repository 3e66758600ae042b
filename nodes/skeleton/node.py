"""Skeleton node: `/markers` -> `/body/pose`, and motion.csv / motion.bvh in `out`.

    - node:
        name: skeleton
        module: nodes.skeleton
        params: {body: full_body, out: runs/demo, min_cutoff: 1.5, beta: 0.5, d_cutoff: 2.0}
"""

from __future__ import annotations

from pathlib import Path

from body.bvh import BvhWriter
from body.model import BodyError, load_body, relative_from_absolute
from body.motion_csv import MotionCsvWriter
from graph import Node, NodeError, NodeParams, Port
from messages import BodyPose, MarkerSet, MemberPose
from nodes.skeleton.core import SkeletonSolver


class SkeletonParams(NodeParams):
    body: str = "full_body"
    out: str = ""  # folder for motion.csv and motion.bvh; empty = no files
    min_cutoff: float = 1.5  # One Euro: Hz
    beta: float = 0.5  # One Euro: cutoff increase per deg/s
    d_cutoff: float = 2.0  # One Euro: derivative cutoff, Hz
    smoothing: bool = True


class SkeletonNode(Node):
    Params = SkeletonParams
    inputs = {"markers": Port("/markers", MarkerSet)}
    outputs = {"pose": Port("/body/pose", BodyPose)}

    def setup(self) -> None:
        p = self.params
        try:
            self.body = load_body(p.body)
        except BodyError as exc:
            raise NodeError(str(exc)) from None
        self.solver = SkeletonSolver(self.body, p.min_cutoff, p.beta, p.d_cutoff, p.smoothing)
        self.csv: MotionCsvWriter | None = None
        self.bvh: BvhWriter | None = None
        self.first_stamp: int | None = None
        self.last_stamp = 0

    def _open_outputs(self, msg: MarkerSet, fps: float) -> None:
        out = Path(self.params.out)
        try:
            out.mkdir(parents=True, exist_ok=True)
            self.csv = MotionCsvWriter(out / "motion.csv", self.body, flush_every=max(1, int(fps)))
            self.bvh = BvhWriter(out / "motion.bvh", self.body, 1.0 / fps, msg.height)
        except OSError as exc:
            raise NodeError(f"skeleton: cannot write into {out}: {exc.strerror}") from None

    def on_markers(self, msg: MarkerSet) -> None:
        sol = self.solver.solve(msg.boxes, msg.header.stamp_ns)
        rel = relative_from_absolute(self.body, sol.abs_deg)
        members = [
            MemberPose(name=n, abs_deg=sol.abs_deg[n], rel_deg=rel[n], conf=sol.conf[n],
                       joint=sol.joints[n][0] if n in sol.joints else None,
                       end=sol.joints[n][1] if n in sol.joints else None)
            for n in self.body.members
        ]
        self.publish("pose", BodyPose(header=msg.header, root=sol.root, members=members))
        if self.first_stamp is None:
            self.first_stamp = msg.header.stamp_ns
        if self.params.out:
            if self.csv is None:
                self._open_outputs(msg, msg.fps)
            t = (msg.header.stamp_ns - self.first_stamp) / 1e9
            self.csv.write(msg.header.seq, t, sol.root, sol.abs_deg, rel, sol.conf)
            self.bvh.write(sol.root, rel)
            if self.bvh.frames % self.csv.flush_every == 0:
                self.bvh.flush()

    def on_end(self) -> None:
        for w in (self.csv, self.bvh):
            if w is not None:
                w.close()
        if self.csv is not None:
            self.log(f"wrote {self.csv.rows} frames to {self.params.out}/motion.csv and motion.bvh")
