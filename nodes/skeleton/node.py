"""Skeleton node: `/markers` -> `/body/pose`, and motion.csv / motion.bvh in `out`.

    - node:
        name: skeleton
        module: nodes.skeleton
        params: {body: full_body, out: runs/demo, actor_height: 1.75, skeleton: members, min_cutoff: 1.5, beta: 0.5}
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from body.model import BodyError, load_body, relative_from_absolute
from body.rig import RigError
from graph import Node, NodeError, NodeParams, Port
from messages import BodyPose, MarkerSet, MemberPose
from nodes.skeleton.core import SkeletonSolver
from nodes.skeleton.export import MotionFiles


class SkeletonParams(NodeParams):
    body: str = "full_body"
    out: str = ""  # folder for motion.csv and motion.bvh; empty = no files
    actor_height: float = Field(1.75, gt=0)  # metres: motion.bvh's scale
    skeleton: Literal["members", "mixamo"] = "members"  # motion.bvh's joint names (body.rig)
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
            self.files = MotionFiles(Path(p.out), self.body, p.actor_height, p.skeleton) if p.out else None
        except (BodyError, RigError) as exc:
            raise NodeError(str(exc)) from None
        self.solver = SkeletonSolver(self.body, p.min_cutoff, p.beta, p.d_cutoff, p.smoothing)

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
        if self.files is not None:
            try:
                self.files.write(msg.header.seq, msg.header.stamp_ns, msg.fps, msg.height, sol, rel)
            except OSError as exc:
                raise NodeError(f"skeleton: cannot write into {self.params.out}: {exc.strerror}") from None

    def on_end(self) -> None:
        if self.files is not None and self.files.rows:
            self.files.close()
            self.log(f"wrote {self.files.rows} frames to {self.params.out}/motion.csv and motion.bvh")
