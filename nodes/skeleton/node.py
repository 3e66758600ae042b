"""Skeleton node: `/markers` -> `/body/pose`, and motion.csv / motion.bvh in `out`.

    - node:
        name: skeleton
        module: nodes.skeleton
        params: {body: full_body, out: runs/demo, actor_height: 1.75, skeleton: members, min_cutoff: 1.5, beta: 0.5,
                 both_ways: false, whole_torso: true, foreshortened: true, limb_scaled: false}

`both_ways` (offline runs: `full_body.yaml` sets it when not `realtime`): `/body/pose` is the forward pass as
it streams, and so are the motion files until the end of the stream; then the clip is solved again from its
end and the motion files are written anew, each frame from the pass that fits better around it
(nodes/skeleton/bothways.py). The rewrite replaces whole files, so a run stopped before it keeps the forward
pass's files whole.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Literal

from pydantic import Field

from body.model import BodyError, BodyModel, direction, load_body, relative_from_absolute, wrap
from body.rig import RigError
from graph import Node, NodeError, NodeParams, Port
from graph.yamlfile import written_beside
from messages import BodyPose, MarkerBox, MarkerSet, MemberPose
from nodes.skeleton.bothways import both_ways
from nodes.skeleton.core import SkeletonSolver, Solution, side_angles
from nodes.skeleton.export import NAMES, MotionFiles


class SkeletonParams(NodeParams):
    body: str = "full_body"
    out: str = ""  # folder for motion.csv and motion.bvh; empty = no files
    actor_height: float = Field(1.75, gt=0)  # metres: motion.bvh's scale
    skeleton: Literal["members", "mixamo"] = "members"  # motion.bvh's joint names (body.rig)
    min_cutoff: float = 1.5  # One Euro: Hz
    beta: float = 0.5  # One Euro: cutoff increase per deg/s
    d_cutoff: float = 2.0  # One Euro: derivative cutoff, Hz
    smoothing: bool = True
    both_ways: bool = Field(False, description="offline: at the end, solve the clip again from its end and write "
                                               "the motion files from the better pass around each frame")
    whole_torso: bool = Field(True, description="a whole torso blob the body leaves unexplained costs, and is judged "
                                                "afresh (off in a rig's views: camera.yaml)")
    foreshortened: bool = Field(True, description="a torso blob short along the torso but as wide as ever (leaning "
                                                  "towards the camera) is scaled by its width (off in a rig's views)")
    limb_scaled: bool = Field(False, description="the body's scale is at least 0.7 of what its limbs' fabric widths "
                                                 "give (offline runs: full_body.yaml sets it with both_ways)")


BOTH_WAYS_MAX_FRAMES = 54_000  # 30 min at 30 fps kept for the backward pass (~1 KB a frame); longer: forward only


def fabric_segment(box: MarkerBox, abs_deg: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """The member's fabric as its box shows it: the box side the solver's angle (smoothed) lies along, its
    full extent, from the joint's side to the free end's. Raw image geometry, not the chain's: what a 3-D
    solver triangulates (a square blob's direction is the solver's own, along its mean extent)."""
    sides = side_angles(box)
    k = min(range(4), key=lambda i: abs(wrap(sides[i] - abs_deg)))
    long_, short = max(box.size), min(box.size)
    if abs(wrap(sides[k] - abs_deg)) > 15:
        angle, half = abs_deg, math.sqrt(long_ * short) / 2
    else:
        angle, half = sides[k], (long_ if k < 2 else short) / 2
    ux, uy = direction(angle)
    dx, dy = ux * half, uy * half
    (cx, cy) = box.center
    return (cx - dx, cy - dy), (cx + dx, cy + dy)


def pose_message(body: BodyModel, markers: MarkerSet, sol: Solution) -> BodyPose:
    """`/body/pose` for a solution of `markers` (also what the benchmarks and tests build, so all do the same)."""
    rel = relative_from_absolute(body, sol.abs_deg)
    return BodyPose(header=markers.header, root=sol.root, members=[
        MemberPose(name=n, abs_deg=sol.abs_deg[n], rel_deg=rel[n], conf=sol.conf[n],
                   joint=sol.joints[n][0] if n in sol.joints else None,
                   end=sol.joints[n][1] if n in sol.joints else None,
                   fabric=fabric_segment(markers.boxes[sol.assigned[n]], sol.abs_deg[n])
                   if n in sol.assigned and sol.abs_deg[n] is not None else None)
        for n in body.members])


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
        self.solver = self._solver()
        self.clip: list[tuple[MarkerSet, Solution]] | None = [] if p.both_ways and self.files is not None else None

    def _solver(self) -> SkeletonSolver:
        p = self.params
        return SkeletonSolver(self.body, p.min_cutoff, p.beta, p.d_cutoff, p.smoothing, whole_torso=p.whole_torso,
                              foreshortened=p.foreshortened, limb_scaled=p.limb_scaled)

    def on_markers(self, msg: MarkerSet) -> None:
        sol = self.solver.solve(msg.boxes, msg.header.stamp_ns)
        pose = pose_message(self.body, msg, sol)
        rel = {m.name: m.rel_deg for m in pose.members}
        self.publish("pose", pose)
        if self.files is not None:
            self._write(self.files, msg, sol, rel)
        if self.clip is not None:
            self.clip.append((msg, sol))
            if len(self.clip) > BOTH_WAYS_MAX_FRAMES:
                self.clip = None
                self.log(f"warning: over {BOTH_WAYS_MAX_FRAMES} frames: the motion files keep the forward pass "
                         "alone (both_ways needs the whole clip in memory)")

    def _write(self, files: MotionFiles, msg: MarkerSet, sol: Solution, rel: dict[str, float | None]) -> None:
        try:
            files.write(msg.header.seq, msg.header.stamp_ns, msg.fps, msg.height, sol, rel)
        except OSError as exc:
            raise NodeError(f"skeleton: cannot write into {self.params.out}: {exc.strerror}") from None

    def on_end(self) -> None:
        if self.files is not None and self.files.rows:
            self.files.close()
            how = " (both ways)" if self.clip and self._rewrite_both_ways(self.clip) else ""
            self.log(f"wrote {self.files.rows} frames{how} to {self.params.out}/motion.csv and motion.bvh")

    def _rewrite_both_ways(self, clip: list[tuple[MarkerSet, Solution]]) -> bool:
        """The motion files again from both passes: written beside them, then each moved over its forward one
        (False: left as the forward pass wrote them, the run being stopped)."""
        if self.stopping:
            self.log("stopped: the motion files keep the forward pass (both_ways needs the clip's end)")
            return False
        self.log(f"solving the {len(clip)} frames again from the end (both_ways) ...")
        started = time.monotonic()

        def going_on(done: int) -> bool:
            rate = done / max(time.monotonic() - started, 1e-9)
            self.log(f"  both_ways: {done}/{len(clip)} frames, {(len(clip) - done) / rate:.0f} s to go")
            return not self.stopping

        merged = both_ways([(m.boxes, m.header.stamp_ns) for m, _ in clip], [s for _, s in clip], self.solver,
                           going_on)
        if merged is None:
            self.log("stopped: the motion files keep the forward pass")
            return False
        out = Path(self.params.out)
        try:
            with written_beside(out, NAMES, ".both_ways") as side:
                files = MotionFiles(side, self.body, self.params.actor_height, self.params.skeleton)
                for (msg, _), sol in zip(clip, merged, strict=True):
                    self._write(files, msg, sol, relative_from_absolute(self.body, sol.abs_deg))
                files.close()
        except OSError as exc:
            raise NodeError(f"skeleton: cannot write into {out}: {exc.strerror}") from None
        return True
