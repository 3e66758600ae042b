"""3-D skeleton node: `/NAME/body/pose` and `/NAME/markers` of every camera -> `/body/pose3d`, and motion3d.csv and
motion.bvh in `out`.

    - node:
        name: pose3d
        module: nodes.pose3d
        params: {views: [cam0, cam1], cameras: cameras.yaml, body: full_body, out: runs/demo, fps: 30,
                 actor_height: 1.75, skeleton: members}

motion.bvh (body.rig, as the 2-D run's: `skeleton`'s joint names, the T-pose at rest) carries each member's
real 3-D rotation in all three channels, the hips at their place in the world of `cameras.yaml`, so its joint
positions give motion3d.csv's directions. Its bones are the actor's own: each member's length as the solver
learned it and the shoulders' and hips' places on the torso as its solved joints put them (body.rig's
`Attachments`); the header (the offsets) waits until both are learned (`learn_frames` sightings each) or
`LEARN_WAIT_S` have passed, the frames till then held back (their rotations do not depend on the lengths). A member
never learned keeps the body model's proportion (`actor_height` metres tall) at the learned ones' median scale.

Each camera's pose and candidate blobs (its components' boxes, which the 3-D core identifies across the views:
its 2-D chain's identification is only a prior there) are paired with the others' by source time (graph.join:
within half a frame period; unpaired and late ones are counted per camera, never mixed) and the set solved by
the core. Without `/NAME/markers` in the launch (a replay of the poses alone) the core takes each 2-D chain's
fabrics as the only candidates. Its stats show how far apart each set's stamps were (`pair_gap_ms_p50`, `_max`):
webcams are not synchronised.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from body.bvh import BvhWriter
from body.model import BodyError, load_body
from body.motion_csv import Motion3dCsvWriter
from body.rig import Attachments, Rig, RigError, Take3d
from cameras import CameraNames
from cameras import RigError as CameraRigError
from cameras.fake import FAKE_RIG, load_rig
from graph import Node, NodeError, NodeParams, Port
from graph.join import StampJoin
from messages import BodyPose, BodyPose3d, MarkerBox, MarkerSet, MemberPose3d
from nodes.pose3d.core import Pose3dSolver, Solution3d

LEARN_WAIT_S = 6.0  # of frame sets at `fps`: motion.bvh's bones are those learned by then (a member never seen whole)


class Pose3dParams(NodeParams):
    views: CameraNames = Field(default_factory=lambda: ["cam0", "cam1"], min_length=2)  # camera names, in order
    cameras: str = FAKE_RIG  # cameras.yaml, or `fake` (the fake rig)
    body: str = "full_body"
    out: str = ""  # folder for motion3d.csv; empty = no file
    fps: float = Field(30.0, gt=0)  # the cameras' frame rate: a set's stamps lie within half its period
    learn_frames: int = Field(60, ge=1)  # frame sets whose whole sightings teach the actor's bone lengths
    actor_height: float = Field(1.75, gt=0)  # metres: motion.bvh's scale
    skeleton: Literal["members", "mixamo"] = "members"  # motion.bvh's joint names


def pose3d_message(pose: BodyPose, sol: Solution3d, stamps: dict[str, int]) -> BodyPose3d:
    def vec(v) -> tuple[float, float, float] | None:
        return None if v is None else (float(v[0]), float(v[1]), float(v[2]))

    return BodyPose3d(header=pose.header, root=vec(sol.root), stamps_ns=stamps, members=[
        MemberPose3d(name=n, direction=vec(sol.direction[n]), conf=min(1.0, max(0.0, sol.conf[n])),
                     views=sol.views[n], joint=vec(sol.joints[n][0]) if n in sol.joints else None,
                     end=vec(sol.joints[n][1]) if n in sol.joints else None) for n in sol.names])


class Pose3dNode(Node):
    Params = Pose3dParams
    outputs = {"pose3d": Port("/body/pose3d", BodyPose3d)}

    @classmethod
    def ports(cls, params: Pose3dParams) -> tuple[dict[str, Port], dict[str, Port]]:
        poses = {v: Port(f"/{v}/body/pose", BodyPose) for v in params.views}
        return poses | {f"markers_{v}": Port(f"/{v}/markers", MarkerSet, optional=True) for v in params.views}, \
            dict(cls.outputs)

    def setup(self) -> None:
        p = self.params
        try:
            self.body = load_body(p.body)
            cameras = load_rig(p.cameras, p.views)
            self.model = Rig.build(self.body, p.skeleton, p.actor_height)
        except (BodyError, CameraRigError, RigError) as exc:
            raise NodeError(str(exc)) from None
        self.solver = Pose3dSolver(self.body, [cameras[v] for v in p.views], p.learn_frames)
        connected = self.config.get("inputs", {})
        self.blobs = all(f"markers_{v}" in connected for v in p.views)  # else each view's 2-D fabrics alone
        self.streams = [*p.views, *(f"markers_{v}" for v in p.views if self.blobs)]
        self.join: StampJoin[BodyPose | MarkerSet] = StampJoin(self.streams, round(0.5e9 / p.fps))
        self.by_topic = {f"/{v}/body/pose": v for v in p.views} | {f"/{v}/markers": f"markers_{v}" for v in p.views}
        self.csv: Motion3dCsvWriter | None = None
        self.bvh: BvhWriter | None = None
        self.take = Take3d(self.model)  # the model's bones until the actor's are learned
        self.attach = Attachments(self.model, p.learn_frames)
        self.held: list[tuple[np.ndarray, np.ndarray]] = []  # motion.bvh's frames until the bones are learned
        self.first_stamp = 0

    def on_message(self, msg: BodyPose | MarkerSet) -> None:
        stream = self.by_topic[self.topic]
        if stream not in self.join.queues:  # blobs, where not every camera's are in the launch: unused
            return
        for got in self.join.push(stream, msg.header.stamp_ns, msg):
            poses = [p for p in got if isinstance(p, BodyPose)]
            self._solve(poses, [m.boxes for m in got if isinstance(m, MarkerSet)] if self.blobs else None)

    def _solve(self, poses: list[BodyPose], markers: list[list[MarkerBox]] | None) -> None:
        sol = self.solver.solve(poses, markers)
        stamps = {v: p.header.stamp_ns for v, p in zip(self.params.views, poses, strict=True)}
        out = pose3d_message(poses[0], sol, stamps)
        self.publish("pose3d", out)
        if self.params.out:
            try:
                if self.csv is None:
                    Path(self.params.out).mkdir(parents=True, exist_ok=True)
                    self.csv = Motion3dCsvWriter(Path(self.params.out) / "motion3d.csv", self.body,
                                                 flush_every=max(1, int(self.params.fps)))
                    self.first_stamp = poses[0].header.stamp_ns
                directions = {m.name: m.direction for m in out.members}
                self.csv.write(poses[0].header.seq, (poses[0].header.stamp_ns - self.first_stamp) / 1e9, out.root,
                               directions, {m.name: m.conf for m in out.members})
                joints = {m.name: m.joint for m in out.members}
                root, world = self.take.frame(out.root, directions, joints)
                if self.bvh is None:
                    self.attach.update(world[self.body.root], joints, {m.name: m.conf for m in out.members})
                self.held.append((root, self.take.rig.local_rotations(world)))
                if self.bvh is None and ((self.solver.learned and self.attach.learned)
                                         or len(self.held) >= LEARN_WAIT_S * self.params.fps):
                    self._open_bvh()
                if self.bvh is not None:
                    for frame in self.held:
                        self.bvh.write_pose(*frame)
                    self.held.clear()
                    if self.bvh.frames % max(1, int(self.params.fps)) == 0:
                        self.bvh.flush()
            except OSError as exc:
                raise NodeError(f"pose3d: cannot write into {self.params.out}: {exc.strerror}") from None

    def _open_bvh(self) -> None:
        """motion.bvh with the actor's own bones (what the solver and `attach` have learned by now); the frames
        from then on turn the actor's rig (the root's twist fitted to its shoulders and hips; the rotations
        held till then, the model's: the members' directions are the same either way)."""
        learned = self.solver.learned_lengths
        rig = self.model.with_lengths(learned, self.attach.offsets())
        self.bvh = BvhWriter(Path(self.params.out) / "motion.bvh", self.body, 1.0 / self.params.fps, 0.0, rig)
        self.take.rig = rig
        self.log("motion.bvh: the actor's bones (m) " + (", ".join(f"{n} {x:.3f}" for n, x in learned.items())
                                                         or f"none learned: the body model, {self.params.actor_height} m"))

    def before_stats(self) -> None:
        if not hasattr(self, "join"):  # setup failed: the final stats go out all the same
            return
        s = self.join.stats
        self.set_stat("pairs", s.sets)
        for v in self.params.views:  # a camera's pose and its blobs, together
            mine = [x for x in self.streams if x in (v, f"markers_{v}")]
            self.set_stat(f"unpaired_{v}", sum(s.unpaired[x] + (len(self.join.queues[x]) if self.stopping else 0)
                                               for x in mine))
            self.set_stat(f"late_{v}", sum(s.late[x] for x in mine))
        for key, q in (("p50", 50), ("max", 100)):
            gap = s.spread_ms(q)
            if gap is not None:
                self.set_stat(f"pair_gap_ms_{key}", round(gap, 3))

    def on_end(self) -> None:
        for x in self.streams:  # what is still waiting at the end has no partner
            self.join.stats.unpaired[x] += len(self.join.queues[x])
            self.join.queues[x].clear()
        if self.csv is not None and self.bvh is None:  # a take shorter than the learning: its bones so far
            try:
                self._open_bvh()
                assert self.bvh is not None
                for frame in self.held:
                    self.bvh.write_pose(*frame)
                self.held.clear()
            except OSError as exc:
                raise NodeError(f"pose3d: cannot write into {self.params.out}: {exc.strerror}") from None
        if self.csv is not None:
            self.csv.close()
            self.log(f"wrote {self.csv.rows} frame sets to {self.params.out}/motion3d.csv")
        if self.bvh is not None:
            self.bvh.close()
            self.log(f"wrote {self.bvh.frames} frames to {self.params.out}/motion.bvh")
        s = self.join.stats
        self.log(f"paired {s.sets} frame sets; unpaired {s.unpaired}, late {s.late}")
