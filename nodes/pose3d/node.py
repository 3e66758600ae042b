"""3-D skeleton node: `/NAME/body/pose` and `/NAME/markers` of every camera -> `/body/pose3d`, and motion3d.csv and
motion.bvh in `out`.

    - node:
        name: pose3d
        module: nodes.pose3d
        params: {views: [cam0, cam1], cameras: cameras.yaml, body: full_body, out: runs/demo, fps: 30,
                 actor_height: 1.75, skeleton: members, fill_gaps: false}

`fill_gaps` (offline runs: `two_cameras.yaml` sets it when not `realtime`): `/body/pose3d` and the files are
the sets as solved until the end of the take; then motion3d.csv and motion.bvh are written anew with each
member's short unsure gaps drawn between their sure ends (body/gaps.py). The rewrite replaces whole
files, so a run stopped before it keeps the files as solved.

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
fabrics as the only candidates; without `/NAME/body/pose` (no 2-D skeleton per camera) it tells the blobs apart
with no 2-D prior. Live, the poses are paired and each takes its camera's blobs of the same moment where they
came, else its own fabrics (`fabrics_only_NAME`): `latest` inputs drop samples, each its own. Its stats show how
far apart each set's stamps were (`pair_gap_ms_p50`, `_max`): webcams are not synchronised.

A camera that stops (its stream ended, or live: nothing from it for `stall_s` while the others deliver) is said
once, in one line naming it; the other cameras' frames go on being solved without it (`without_NAME` in the
stats: one view's 3-D is mostly below conf 0.5), never held waiting for a partner nor mixed with another
moment's, and it rejoins when its frames come back (said in one line too). One that stopped for good (its last
frame more than `END_SLACK_S` before the others' last): the take's outputs are written whole, then the node ends
with one error line and exit status 2, a take with a camera missing not being the take asked for.
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from body.bvh import BvhWriter
from body.gaps import fill_members, vec3
from body.model import BodyError, load_body
from body.motion_csv import Motion3dCsvWriter
from body.rig import Attachments, Rig, RigError, Take3d
from cameras import CameraNames
from cameras import RigError as CameraRigError
from cameras.fake import FAKE_RIG, load_rig
from graph import Node, NodeError, NodeParams, Port
from graph.join import StampJoin
from graph.yamlfile import written_beside
from messages import BodyPose, BodyPose3d, MarkerSet, MemberPose3d
from messages.schemas import Vec3
from nodes.pose3d.core import Pose3dSolver, Solution3d

LEARN_WAIT_S = 6.0  # of frame sets at `fps`: motion.bvh's bones are those learned by then (a member never seen whole)
OFFLINE_WAIT_S = 10.0  # offline, what a camera's chain may lag behind another's (source time) before frames drop
END_SLACK_S = 0.5  # source time: another camera's frames this far past an ended one's last: it stopped early
RECENT = 30  # live: each camera's last blobs kept for their poses (a pose comes its skeleton's latency after them)
START_GRACE_S = 5.0  # live: a camera heard nothing from since the first frame this long has stopped
FILL_MAX_SETS = 54_000  # 30 min at 30 fps kept for `fill_gaps` (~1 KB a set); longer: the files as solved
_clock = time.monotonic  # live only: how long a camera has been silent (tests replace it)


class Pose3dParams(NodeParams):
    views: CameraNames = Field(default_factory=lambda: ["cam0", "cam1"], min_length=2)  # camera names, in order
    cameras: str = FAKE_RIG  # cameras.yaml, or `fake` (the fake rig)
    body: str = "full_body"
    out: str = ""  # folder for motion3d.csv; empty = no file
    fps: float = Field(30.0, gt=0)  # the cameras' frame rate: a set's stamps lie within half its period
    learn_frames: int = Field(60, ge=1)  # frame sets whose whole sightings teach the actor's bone lengths
    actor_height: float = Field(1.75, gt=0)  # metres: motion.bvh's scale
    skeleton: Literal["members", "mixamo"] = "members"  # motion.bvh's joint names
    stall_s: float = Field(2.0, gt=0)  # live: a camera silent this long while the others deliver has stopped
    fill_gaps: bool = Field(False, description="offline: at the end, write motion3d.csv and motion.bvh anew with "
                                               "each member's short unsure gaps drawn between its sure ends")


def pose3d_message(pose: BodyPose | MarkerSet, sol: Solution3d, stamps: dict[str, int]) -> BodyPose3d:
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
        poses = {v: Port(f"/{v}/body/pose", BodyPose, optional=True) for v in params.views}
        return poses | {f"markers_{v}": Port(f"/{v}/markers", MarkerSet, optional=True) for v in params.views}, \
            dict(cls.outputs)

    def setup(self) -> None:
        p = self.params
        connected = self.config.get("inputs", {})
        self.blobs = all(f"markers_{v}" in connected for v in p.views)  # else each view's 2-D fabrics alone
        self.priors = all(v in connected for v in p.views)  # else the blobs alone, without a 2-D prior
        if not self.blobs and not self.priors:
            lacking = next((v for v in p.views if v not in connected and f"markers_{v}" not in connected), None)
            raise NodeError(f"pose3d: camera {lacking!r} has neither /{lacking}/markers nor /{lacking}/body/pose in "
                            "the launch (include camera.yaml for it, namespace: NAME)" if lacking else
                            "pose3d: every camera needs its /NAME/markers, or every camera its /NAME/body/pose")
        try:
            self.body = load_body(p.body)
            cameras = load_rig(p.cameras, p.views)
            self.model = Rig.build(self.body, p.skeleton, p.actor_height)
        except (BodyError, CameraRigError, RigError) as exc:
            raise NodeError(str(exc)) from None
        self.solver = Pose3dSolver(self.body, [cameras[v] for v in p.views], p.learn_frames)
        self.streams = [v for v in p.views if self.priors] + [f"markers_{v}" for v in p.views if self.blobs]
        self.of_view = {v: [x for x in self.streams if x in (v, f"markers_{v}")] for v in p.views}
        self.view_of = {x: v for v, xs in self.of_view.items() for x in xs}
        self.tolerance = round(0.5e9 / p.fps)
        self.slack_ns = round(END_SLACK_S * 1e9)
        self.stopped: dict[str, str] = {}  # camera -> why it is taken for stopped
        self.without = dict.fromkeys(p.views, 0)  # frame sets solved without each camera
        self.fabrics_only = dict.fromkeys(p.views, 0)  # live: ... with its pose's fabrics, its blobs dropped
        self.recent: dict[str, deque[MarkerSet]] = {v: deque(maxlen=RECENT) for v in p.views}  # live: `_aside`
        self.heard: dict[str, float] = {}  # live: each camera's last arrival (monotonic s)
        self.first_heard: float | None = None  # the first arrival from any camera: when every camera was due
        self.last_ns: dict[str, int] = {}  # each camera's newest stamp
        self.newest_ns = 0  # every camera's newest stamp
        self.join = self._join(None)[0]
        self.went_live = False
        self.by_topic = {f"/{v}/body/pose": v for v in p.views} | {f"/{v}/markers": f"markers_{v}" for v in p.views}
        self.csv: Motion3dCsvWriter | None = None
        self.bvh: BvhWriter | None = None
        self.take = Take3d(self.model)  # the model's bones until the actor's are learned
        self.attach = Attachments(self.model, p.learn_frames)
        self.held: list[tuple[np.ndarray, np.ndarray]] = []  # motion.bvh's frames until the bones are learned
        self.first_stamp = 0
        # for `fill_gaps`: each set's seq, stamp, root and (members in body order, 7): direction, conf, joint
        # (NaN: none)
        self.clip: list[tuple[int, int, Vec3 | None, np.ndarray]] | None = [] if p.fill_gaps and p.out else None

    def _join(self, old: StampJoin[BodyPose | MarkerSet] | None, live: bool = False
              ) -> tuple[StampJoin[BodyPose | MarkerSet], list[list[BodyPose | MarkerSet]]]:
        """A join of the cameras not stopped, and the sets it completes at once: it takes over `old`'s stats and
        the samples it held of those cameras (a stopped camera's are unpaired). Offline it holds what a lagging
        chain has not sent yet for OFFLINE_WAIT_S (lossless: a slow chain costs no pairs), live for `stall_s`."""
        join: StampJoin[BodyPose | MarkerSet] = StampJoin(
            [x for x in self.streams if self.view_of[x] not in self.stopped and not (live and self._aside(x))],
            self.tolerance, self._max_wait(live))
        if old is None:
            return join, []
        join.stats = old.stats
        held = sorted(((t, x, m) for x, q in old.queues.items() for t, m in q), key=lambda h: h[0])
        got = []
        for t, x, m in held:  # in stamp order, as they came: no moment of theirs was emitted yet
            if x in join.queues:
                got += join.push(x, t, m)
            elif live and self._aside(x) and isinstance(m, MarkerSet):
                self.recent[self.view_of[x]].append(m)
            else:
                join.stats.unpaired[x] += 1
        if join.last_ns is None:
            join.last_ns = old.last_ns
        return join, got

    def _aside(self, stream: str) -> bool:
        """Live, a camera's blobs are kept aside, not paired: a set is its cameras' poses, each with its blobs of
        that moment where they came (`latest` inputs drop samples, each its own, and a set needing all four
        streams of a moment was one in ten under load); a pose whose blobs were dropped gives its fabrics."""
        return self.priors and stream != self.view_of[stream]

    def _max_wait(self, live: bool) -> int:
        return max(30, round((self.params.stall_s if live else OFFLINE_WAIT_S) * self.params.fps))

    def on_message(self, msg: BodyPose | MarkerSet) -> None:
        stream = self.by_topic[self.topic]
        if stream not in self.view_of:  # blobs, where not every camera's are in the launch: unused
            return
        view = self.view_of[stream]
        now = _clock()
        if self.first_heard is None:
            self.first_heard = now
        if self.live:
            self.heard[view] = now
        self.last_ns[view] = max(self.last_ns.get(view, 0), msg.header.stamp_ns)
        self.newest_ns = max(self.newest_ns, msg.header.stamp_ns)
        if self.live and not self.went_live:  # live: the poses paired (`_aside`), a silent camera's held less
            self.went_live = True
            self._rejoin(True)
        if view in self.stopped:  # it is back: the others' frames from now on wait for its
            self.log(f"pose3d: camera {view} is back after {self.without[view]} frame sets solved without it: "
                     "3-D from every camera again")
            del self.stopped[view]
            self._rejoin(self.live)
        if stream in self.join.queues:
            for got in self.join.push(stream, msg.header.stamp_ns, msg):
                self._solve(got)
        elif isinstance(msg, MarkerSet):  # live: kept aside for its pose (`_aside`)
            self.recent[view].append(msg)
        self._check_stopped(now)

    def _rejoin(self, live: bool) -> None:
        """A new join of the cameras not stopped (`_join`), what it completes at once solved."""
        self.join, sets = self._join(self.join, live)
        for got in sets:
            self._solve(got)

    def _check_stopped(self, now: float) -> None:
        """Cameras that have stopped: every stream of theirs ended (a file or a clip shorter than the others') and
        another camera's frames have gone on `END_SLACK_S` past its last (not the ragged end of a take, whose
        last frames stay unpaired), or live, nothing from them for `stall_s` while another camera delivers
        (`START_GRACE_S` for one not heard yet: webcams open at their own pace). Each is said once; the last
        camera is never stopped. What the others hold is solved without it."""
        for v in self.params.views:
            if v in self.stopped or len(self.stopped) + 1 >= len(self.params.views):
                continue
            if all(self.ended(x) for x in self.of_view[v]) and self._behind(v):
                why = "its stream ended"
            elif self.live and (due := self.heard.get(v, self.first_heard)) is not None and now - due > (
                    self.params.stall_s if v in self.heard else START_GRACE_S):
                why = f"nothing from it for {now - due:.1f} s"
            else:
                continue
            self.stopped[v] = why
            others = [x for x in self.params.views if x not in self.stopped]
            self.log(f"pose3d: warning: camera {v} stopped ({why}) after {self.join.stats.sets} frame sets: going on "
                     f"with {', '.join(others)} alone" + (" (3-D from one view: mostly conf < 0.5)"
                                                          if len(others) == 1 else ""))
            self._rejoin(self.live)

    def _behind(self, view: str) -> bool:
        """Another camera's frames have gone on `END_SLACK_S` past this one's last (or it sent none): not the
        ragged end of a take, whose cameras' last frames come a frame or so apart."""
        return self.newest_ns - self.last_ns.get(view, -self.slack_ns) > self.slack_ns

    def _solve(self, got: list[BodyPose | MarkerSet]) -> None:
        views = self.params.views
        by_view: dict[str, dict[type, BodyPose | MarkerSet]] = {}
        for x, msg in zip(self.join.streams, got, strict=True):  # the cameras not stopped
            by_view.setdefault(self.view_of[x], {})[type(msg)] = msg
        poses = [by_view.get(v, {}).get(BodyPose) for v in views]
        markers = [by_view.get(v, {}).get(MarkerSet) for v in views]
        for i, (v, pose) in enumerate(zip(views, poses, strict=True)):
            if self.blobs and pose is not None and markers[i] is None:  # live: its blobs of that moment, if they came
                markers[i] = next((m for m in self.recent[v] if m.header.stamp_ns == pose.header.stamp_ns), None)
                self.fabrics_only[v] += markers[i] is None
        for v in views:
            self.without[v] += v not in by_view
        first = next(m for m in (*poses, *markers) if m is not None)
        sol = self.solver.solve(poses, [m.boxes if m is not None else None for m in markers] if self.blobs else None)
        stamps = {v: next(iter(by_view[v].values())).header.stamp_ns for v in views if v in by_view}
        out = pose3d_message(first, sol, stamps)
        self.publish("pose3d", out)
        header = first.header
        if self.params.out:
            try:
                if self.csv is None:
                    Path(self.params.out).mkdir(parents=True, exist_ok=True)
                    self.csv = Motion3dCsvWriter(Path(self.params.out) / "motion3d.csv", self.body,
                                                 flush_every=max(1, int(self.params.fps)))
                    self.first_stamp = header.stamp_ns
                conf = {m.name: m.conf for m in out.members}
                joints = {m.name: m.joint for m in out.members}
                root, world = self._write_set(self.csv, self.take, header.seq, header.stamp_ns, out.root,
                                              {m.name: m.direction for m in out.members}, conf, joints)
                if self.bvh is None:
                    self.attach.update(world[self.body.root], joints, conf)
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
            self._keep(out)

    def _write_set(self, csv: Motion3dCsvWriter, take: Take3d, seq: int, stamp_ns: int, root: Vec3 | None,
                   directions: dict[str, Vec3 | None], conf: dict[str, float], joints: dict[str, Vec3 | None]
                   ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """A frame set's motion3d.csv row; its hips' place and members' world rotations on `take`'s rig, for
        motion.bvh (the streamed files and `fill_gaps`' alike)."""
        csv.write(seq, (stamp_ns - self.first_stamp) / 1e9, root, directions, conf)
        return take.frame(root, directions, joints)

    def _keep(self, out: BodyPose3d) -> None:
        """The set, for `fill_gaps` at the end, as arrays (a message is ~17 KB in memory; none past
        FILL_MAX_SETS: the files as solved)."""
        if self.clip is None:
            return
        nan, said = (np.nan,) * 3, {m.name: m for m in out.members}
        self.clip.append((out.header.seq, out.header.stamp_ns, out.root, np.array(
            [(*(m.direction or nan), m.conf, *(m.joint or nan)) if (m := said.get(n)) else (*nan, 0.0, *nan)
             for n in self.body.order], dtype=np.float64)))
        if len(self.clip) > FILL_MAX_SETS:
            self.clip = None
            self.log(f"warning: over {FILL_MAX_SETS} frame sets: motion3d.csv and motion.bvh stay as solved "
                     "(fill_gaps needs the whole take in memory)")

    def _rewrite_filled(self) -> bool:
        """motion3d.csv and motion.bvh again with the gaps filled (body/gaps.py): written beside them,
        then each moved over its streamed one; a run stopped keeps the streamed files (False)."""
        if self.stopping:
            self.log("stopped: motion3d.csv and motion.bvh stay as solved (fill_gaps needs the take's end)")
            return False
        assert self.clip is not None and self.csv is not None and self.bvh is not None
        names = list(self.body.order)  # the columns `_keep` wrote
        sets = np.stack([a for *_, a in self.clip])
        filled = fill_members(self.body, names, sets[..., :3], sets[..., 3], [stamp for _, stamp, _, _ in self.clip])
        out = Path(self.params.out)
        try:
            with written_beside(out, ("motion3d.csv", "motion.bvh"), ".fill_gaps") as side:
                csv = Motion3dCsvWriter(side / "motion3d.csv", self.body, flush_every=max(1, len(self.clip)))
                bvh = BvhWriter(side / "motion.bvh", self.body, 1.0 / self.params.fps, 0.0, self.bvh.rig)
                take = Take3d(self.bvh.rig)
                for (seq, stamp, root, kept), d in zip(self.clip, filled, strict=True):
                    root, world = self._write_set(
                        csv, take, seq, stamp, root, {n: vec3(v) for n, v in zip(names, d, strict=True)},
                        {n: float(c) for n, c in zip(names, kept[:, 3], strict=True)},
                        {n: vec3(j) for n, j in zip(names, kept[:, 4:], strict=True)})
                    bvh.write_pose(root, take.rig.local_rotations(world))
                csv.close()
                bvh.close()
        except OSError as exc:
            raise NodeError(f"pose3d: cannot write into {out}: {exc.strerror}") from None
        return True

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
            mine = self.of_view[v]
            waiting = sum(len(self.join.queues[x]) for x in mine if x in self.join.queues) if self.stopping else 0
            self.set_stat(f"unpaired_{v}", sum(s.unpaired[x] for x in mine) + waiting)
            self.set_stat(f"late_{v}", sum(s.late[x] for x in mine))
            self.set_stat(f"without_{v}", self.without[v])
            self.set_stat(f"stopped_{v}", int(v in self.stopped))
            self.set_stat(f"fabrics_only_{v}", self.fabrics_only[v])
        for key, q in (("p50", 50), ("max", 100)):
            gap = s.spread_ms(q)
            if gap is not None:
                self.set_stat(f"pair_gap_ms_{key}", round(gap, 3))

    def on_end(self) -> None:
        self._check_stopped(_clock())  # a camera that ended early while the others' last frames were in already
        for x, q in self.join.queues.items():  # what is still waiting at the end has no partner
            self.join.stats.unpaired[x] += len(q)
            q.clear()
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
        if self.bvh is not None:
            self.bvh.close()
        how = " (gaps filled)" if self.clip and self._rewrite_filled() else ""
        if self.csv is not None:
            self.log(f"wrote {self.csv.rows} frame sets{how} to {self.params.out}/motion3d.csv")
        if self.bvh is not None:
            self.log(f"wrote {self.bvh.frames} frames{how} to {self.params.out}/motion.bvh")
        s = self.join.stats
        self.log(f"paired {s.sets} frame sets; unpaired {s.unpaired}, late {s.late}")
        early = [v for v in self.params.views if self.without[v] and self._behind(v)]
        if early:  # stopped for good before the others (one that came back: its warnings and stats say so)
            raise NodeError("pose3d: " + "; ".join(self._lost(v) for v in early) + " (from the other cameras "
                            "alone; outputs written; check that camera's cable, device or file)")

    def _lost(self, view: str) -> str:
        """What the error at the end says of a camera that stopped for good."""
        when = f"{(self.newest_ns - self.last_ns[view]) / 1e9:.1f} s before the others' end" \
            if view in self.last_ns else "before its first frame"
        return (f"camera {view} stopped ({self.stopped.get(view, 'its frames did not come back')}) {when}: "
                f"{self.without[view]} of {self.join.stats.sets} frame sets were solved without it")
