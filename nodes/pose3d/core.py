"""3-D skeleton core: each camera's blobs and 2-D pose of one moment -> each member's direction in the world.

Per frame set:

1. identification (`identify.search`): which of each view's candidate blobs (its `/NAME/markers` boxes, or
   without them its 2-D chain's fabrics) is which member, chosen jointly across the views by the body's 3-D
   geometry, each view's 2-D chain only a prior: its own identification is what fails where the actor is seen
   from the side, limbs overlap or point at a camera;
2. a member's direction is the unit vector least inclined to its blobs' planes (each blob's axis spans a
   plane with its camera's centre; a long thin blob fixes it to about a degree, a round one not at all), pulled
   towards the line from its joint (the end of its father, as solved) to its fabric's centre, and faintly
   towards the forecast (the last direction, moved on by its last turn): what carries a fabric pointing at a
   camera (a round blob there) or lying in the cameras' epipolar plane; it points away from its joint;
3. a member one view sees is placed on that view's ray through its blob's centre, half a bone from its joint;
   one no view sees is said running from its joint to its child's where two views see that child, else turned
   with its father (`_hidden`; the search's forecast is its own);
4. `conf`: >= 0.5 where two views see the member, or one view does and its joint is sure (its father placed
   by two views; for a shoulder or hip, its place in the torso's frame learned) and the chain fits; below
   that a member one view carries on its own account, one whose two placements on its ray point more than
   `EITHER_DEG` apart once two views have not placed it for `ALONE_FRAMES` frame sets (which of them the
   forecast holds is then a coin's toss), and the forecast of a hidden one, its confidence halved per frame;
5. bone lengths: the actor's own, learned from the first `learn_frames` frames in which two views saw a
   member's whole fabric (its extent on the axis / the marker's share of the member); the chain then hangs
   each member at its father (a forearm at the elbow, the end of its upper arm; an upper arm or thigh at its
   own fabric, shoulders and hips not being on the spine). A member never seen whole takes its twin's length
   (the other forearm's), else the body model's at the learned ones' scale;
6. the torso's frame: where each shoulder and hip sits on it (along its axis, to its side, forward), learned
   from the frames where two views placed both (not from one where the torso's axis swung more than
   `ROOT_TURN` allows: a misread torso), and which way the body has turned about its spine: what puts a
   shoulder one view sees, or the other one, where it is.

Directions are in the world frame of `cameras.yaml` (DESIGN.md); `abs`-style angles do not exist in 3-D.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from body.model import MARKER_SPAN, BodyModel
from body.rig import stature, swing
from cameras import Camera
from messages import BodyPose, MarkerBox
from nodes.pose3d.identify import Layout, body_twins, cross3, search, side_of, stretches, unit, view_blobs

STRONG = 0.2  # a blob's plane weight from which its ends tell the fabric's extent
WHOLE_IOU = 0.75  # both views saw the whole fabric: its extent is the fabric's length
SURE_FIT = 6.0  # an option costing more than this (joint, planes, motion) is not sure of itself
PLACED_ONCE = 0.2  # how much a fabric's forecast place counts where one view placed it last (its depth a guess)
ROOT_TURN = np.cos(np.radians(7.0))  # cos of the most a root's axis turns in a frame set: a torso that swings
# further (read from a wrong side of its box, or from a piece of it) teaches nothing about its children's places on it
EITHER_DEG = 90.0  # a member one view sees whose two placements are this far apart ...
ALONE_FRAMES = 8  # ... and which two views last placed this many frame sets ago: below 0.5 (a coin's toss, measured)
PLACINGS = 4  # frame sets a shoulder's or hip's place is learned from before a member hung there alone is sure
ACTOR_HEIGHT_M = 1.75  # the bone lengths before any are learned: the body model scaled to this height


@dataclass
class Solution3d:
    names: list[str]  # every member of the body, in its order
    direction: dict[str, np.ndarray | None]  # unit, world; None = never seen
    conf: dict[str, float]
    views: dict[str, int]  # views whose blobs gave it this frame
    joints: dict[str, tuple[np.ndarray, np.ndarray]]  # joint, free end (metres, world)
    root: np.ndarray | None


def _unit(v: np.ndarray) -> np.ndarray:
    """identify's unit vector, NaN for a zero vector without the warning (outside `search`'s np.errstate)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return unit(v)


class Pose3dSolver:
    """Stateful over a take (forecasts, learned lengths); `solve(poses, markers)` once per frame set, views in
    the order of `cameras` (None: that camera's pose, or its blobs, are missing from the set)."""

    def __init__(self, body: BodyModel, cameras: Sequence[Camera], learn_frames: int = 60) -> None:
        if len(cameras) < 2:
            raise ValueError("a 3-D pose needs at least two cameras")
        self.body = body
        self.cameras = list(cameras)
        self.layout = Layout.of(body)
        self.marked = self.layout.names
        self.index = {n: i for i, n in enumerate(self.marked)}
        self.learn_frames = learn_frames
        n = len(self.marked)
        self.dir = np.full((n, 3), np.nan)
        self.prev = np.full((n, 3), np.nan)
        self.shown = np.full((n, 3), np.nan)  # the directions last said (a hidden member's as `_hidden` put it)
        self.centre = np.full((n, 3), np.nan)
        self.prev_centre = np.full((n, 3), np.nan)
        self.local = np.full((n, 3), np.nan)  # a root child's joint in the root's frame (identify.placed), as sure
        self.placings = np.zeros(n, dtype=int)  # frame sets a root child's place was learned from
        self.side = np.full(3, np.nan)  # the root's frame: its side axis (the body's left), as last seen
        self.conf = np.zeros(n)
        self.views = np.zeros(n, dtype=int)
        self.alone = np.full(n, ALONE_FRAMES, dtype=int)  # frame sets since two views last placed each member
        px_to_m = ACTOR_HEIGHT_M / stature(body)
        self.model_length = {k: m.length * px_to_m for k, m in body.members.items()}
        self.samples: dict[str, list[float]] = {k: [] for k in self.marked}
        self.lengths = dict(self.model_length)
        self.twin = body_twins(body)
        self._origins = np.stack([cam.centre for cam in self.cameras])  # (V, 3)
        self._median: dict[str, float] = {}  # each member's samples' median, as they last changed

    @property
    def learned(self) -> bool:
        """Every marked member's length is learned from its `learn_frames` whole sightings (it changes no more)."""
        return all(len(s) >= self.learn_frames for s in self.samples.values())

    @property
    def learned_lengths(self) -> dict[str, float]:
        """The bone lengths learned so far (metres), of the members with at least one whole sighting."""
        return {n: self.lengths[n] for n in self.marked if self.samples[n]}

    # -- one frame set ----------------------------------------------------------------------------
    def solve(self, poses: Sequence[BodyPose | None],
              markers: Sequence[Sequence[MarkerBox] | None] | None = None) -> Solution3d:
        """`markers`: each view's candidate blobs (its components' boxes, what its pose was solved from);
        None, or None for a view: that view's 2-D chain's fabrics are its only candidates."""
        V = len(self.cameras)
        if len(poses) != V or (markers is not None and len(markers) != V):
            raise ValueError(f"{len(poses)} poses for {V} cameras")
        blobs = [view_blobs(self.layout, p, markers[v] if markers is not None else None) for v, p in enumerate(poses)]
        L = np.array([self.lengths[n] for n in self.marked])
        forecast, ahead = self._forecast()
        trust = np.clip(2 * self.conf, 0, 1)[:, None] * np.where(self.views[:, None] >= 2, 1.0, [1.0, PLACED_ONCE])
        found = search(self.cameras, blobs, self.layout, L, forecast, ahead, trust, self.local, self.side,
                       (self.views == 0) & (self.alone >= ALONE_FRAMES))
        d, centre = found.direction, found.centre
        views = (found.pick >= 0).sum(axis=1)
        sure = found.cost <= SURE_FIT
        conf = np.where(views >= 2, 0.5 + 0.5 * np.exp(-found.cost / SURE_FIT), 0.0)
        # one view: sure where its joint is (its father placed by two views, or for a shoulder or hip, its place
        # in the torso's frame learned) and the chain fits, else below 0.5
        f, share = self.layout.father, self.layout.share
        joined = np.where(np.isfinite(share), self.placings >= PLACINGS, True)
        chained = (f >= 0) & joined & (views[f] >= 2) & (conf[f] >= 0.5) & sure
        conf = np.where(views == 1, np.where(chained, 0.55, 0.4), conf)
        # two views, hung from a lost father's joint (`identify._joints`), no chain checks them: sure only where their
        # planes fix the axis and their stretches agree as a whole fabric's do (else 5 % of them were gross in `hard`)
        if found.guessed.any():
            iou, _ = self._extents(found.ends, d, centre)
            conf = np.where(found.guessed & (found.loose | ~(iou >= WHOLE_IOU)), np.minimum(conf, 0.4), conf)
        known = np.isfinite(d).all(-1)
        hidden = (views == 0) & known
        conf = np.where(hidden, 0.5 * self.conf, conf)
        conf = np.where(known, conf, 0.0)
        self._learn(views, found.ends, d, centre)
        # what is said of a member whose way along the ray is a guess; the search goes on holding to it as before
        said = np.where(self._either_way(found.pick, d, centre), np.minimum(conf, 0.4), conf)
        self._remember(d, centre, conf, views)
        self.alone = np.where(views >= 2, 0, self.alone + 1)
        return self._chain(*self._hidden(views, d, centre, found.joint), said, views)

    def _hidden(self, views: np.ndarray, d: np.ndarray, centre: np.ndarray, joint: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """What is said of a member no view sees (its direction and fabric centre, its joint kept): the forecast
        held its last direction in the world, 67 deg off on average in `hard` (legs unseen for tens of frame
        sets while the body turned). Where two views see a child of it, it runs from its joint to that child's
        (a hidden thigh from the hip to the knee a shin's fabric puts); else it keeps its last said direction in
        its father's frame (turned by the least turn its father made since). Only what is said: the search's
        forecast goes on from its own (fed back, the better guesses steered what a reappearing member took and
        raised `hard`'s confidently gross share)."""
        hidden = (views == 0).tolist()
        if any(hidden):
            d, centre = d.copy(), centre.copy()
            f = self.layout.father.tolist()
            L = [self.lengths[n] for n in self.marked]
            ok = (np.isfinite(d).all(-1) & np.isfinite(centre).all(-1)).tolist()
            placed = np.isfinite(joint).all(-1).tolist()
            for i in (i for i, h in enumerate(hidden) if h):
                kids = [c for c, fc in enumerate(f) if fc == i and views[c] >= 2 and ok[c]]
                if kids and placed[i]:
                    c = kids[0]
                    d[i] = _unit(centre[c] - 0.5 * L[c] * d[c] - joint[i])
                elif f[i] >= 0 and np.isfinite(self.shown[[i, f[i]]]).all() and np.isfinite(d[f[i]]).all():
                    d[i] = swing(self.shown[f[i]], d[f[i]]) @ self.shown[i]
                else:
                    continue
                if placed[i]:
                    centre[i] = joint[i] + 0.5 * L[i] * d[i]
        self.shown = np.where(np.isfinite(d).all(-1)[:, None], d, self.shown)
        return d, centre

    def _either_way(self, pick: np.ndarray, d: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """(M,) bool: a member one view sees whose two placements half a bone from its joint (nearer and further
        along the ray) point more than `EITHER_DEG` apart, long after two views last placed it: the forecast
        that chose between them has followed one view for a while, and was wrong about as often as right."""
        once = (pick >= 0).sum(axis=1) == 1
        ray = _unit(centre - self._origins.take(np.argmax(pick >= 0, axis=1), axis=0))
        along = np.abs(np.einsum("mi,mi->m", np.where(np.isfinite(d), d, 0.0), np.where(np.isfinite(ray), ray, 0.0)))
        return once & (along >= np.sin(np.radians(0.5 * EITHER_DEG))) & (self.alone >= ALONE_FRAMES)

    def _forecast(self) -> tuple[np.ndarray, np.ndarray]:
        """Each member's last direction turned on by its last turn, and its fabric's last centre moved on by its
        last move (both damped); NaN where not known yet."""
        turn = np.where(np.isfinite(self.prev).all(-1)[:, None], self.dir - self.prev, 0.0)
        move = np.where(np.isfinite(self.prev_centre).all(-1)[:, None], self.centre - self.prev_centre, 0.0)
        return _unit(self.dir + 0.7 * turn), self.centre + 0.7 * move

    def _remember(self, d: np.ndarray, centre: np.ndarray, conf: np.ndarray, views: np.ndarray) -> None:
        found = np.isfinite(d).all(-1)[:, None]
        placed = np.isfinite(centre).all(-1)[:, None]
        self.prev = np.where(found, self.dir, np.nan)
        self.dir = np.where(found, d, self.dir)
        self.prev_centre = np.where(placed, self.centre, np.nan)
        self.centre = np.where(placed, centre, self.centre)
        self.conf = conf
        self.views = views
        self._frame(d, centre, (views >= 2) & (conf >= 0.5))

    def _frame(self, d: np.ndarray, centre: np.ndarray, sure: np.ndarray) -> None:
        """The root's frame: its side axis from the root children two views placed (each with its known place;
        at first, a pair of twins: the line from the right one to the left one), then those children's places
        in it; only where two views placed the root too (one view's depth of it is a guess, and the places
        learned from it would hold the root there)."""
        share, L = self.layout.share, np.array([self.lengths[n] for n in self.marked])
        kids = np.nonzero(np.isfinite(share) & sure)[0]
        if not len(kids) or not sure[self.layout.father[kids[0]]]:  # the root too: its place, as two views see it
            return
        r = self.layout.father[kids[0]]
        axis = d[r]
        if np.isfinite(self.prev[r]).all() and axis @ self.prev[r] < ROOT_TURN:  # a torso read from a wrong box side
            return
        rows = centre[kids] - (0.5 * L[kids])[:, None] * d[kids] - (centre[r] + (share[kids] * L[r])[:, None] * axis)
        off = {int(k): o for k, o in zip(kids, rows, strict=True)}
        known = np.isfinite(self.local[kids]).all(-1)
        turned = sum(side_of(rows[known], axis, self.local[kids[known]]), np.zeros(3))
        if np.linalg.norm(turned) < 0.5:
            pairs = [(k, int(self.layout.twin[k])) for k in off if self.layout.lateral[k] > 0]
            turned = sum((_unit(off[a] - off[b]) for a, b in pairs if b in off), np.zeros(3))
        if np.linalg.norm(turned) < 0.5:
            return
        self.side = s = _unit(turned - (turned @ axis) * axis)
        forward = cross3(axis, s)
        for k, o in off.items():
            here = np.array([o @ axis, o @ s, o @ forward])
            self.local[k] = here if not np.isfinite(self.local[k]).all() else 0.5 * (self.local[k] + here)
            self.placings[k] += 1

    def _extents(self, ends: np.ndarray, d: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where each view's blob ends fall on the member's axis (`stretches`): the views' stretches' IoU (M,) and
        the longest stretch (M,, metres); NaN where fewer than two views' rays meet the axis steeply."""
        with np.errstate(invalid="ignore", divide="ignore"):
            lo, hi, iou = stretches(ends, d, centre, self._origins)
        return iou, np.where(np.isfinite(iou), np.where(np.isfinite(lo), hi - lo, -np.inf).max(-1), np.nan)

    def _learn(self, views: np.ndarray, ends: np.ndarray, d: np.ndarray, centre: np.ndarray) -> None:
        """Samples of each member's length from whole sightings; a member not sighted whole yet takes its twin's
        (the other forearm's), else the body model's at the learned members' median scale. Nothing to sample
        (no member two views see still short of samples), or nothing sampled: the lengths stay as they are."""
        share = MARKER_SPAN[1] - MARKER_SPAN[0]
        two = (views >= 2).tolist()
        if not any(two[i] and len(self.samples[n]) < self.learn_frames for n, i in self.index.items()):
            return
        iou, extent = self._extents(ends, d, centre)
        added = False
        for name, i in self.index.items():
            s = self.samples[name]
            if len(s) < self.learn_frames and two[i] and iou[i] >= WHOLE_IOU and np.isfinite(extent[i]):
                s.append(float(extent[i]) / share)
                self._median[name] = float(statistics.median(s))
                added = True
        if not added:
            return
        own = {n: self._median[n] for n, s in self.samples.items() if s}
        scale = statistics.median(own[n] / self.model_length[n] for n in own) if own else 1.0
        for n in self.body.members:
            twin = self.twin.get(n, "")
            self.lengths[n] = own.get(n, own.get(twin, self.model_length[n] * scale))

    def _chain(self, d: np.ndarray, centre: np.ndarray, conf: np.ndarray, views: np.ndarray) -> Solution3d:
        """Each member hung at its father (or at its own fabric, for one fixed to the torso's side)."""
        body = self.body
        root = body.root
        direction: dict[str, np.ndarray | None] = {}
        cf: dict[str, float] = {}
        nv: dict[str, int] = {}
        joints: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        has_d = np.isfinite(d).all(-1).tolist()
        has_c = np.isfinite(centre).all(-1).tolist()
        had_c = np.isfinite(self.centre).all(-1).tolist()
        conf_, views_ = conf.tolist(), views.tolist()
        for name in body.order:
            m = body.members[name]
            L = self.lengths[name]
            i = self.index.get(name)
            if i is None:  # a member without a marker (the head) follows its father, as in the body model
                father = m.father
                direction[name] = direction.get(father) if father else None
                cf[name] = 0.5 * cf.get(father, 0.0) if father else 0.0
                nv[name] = 0
            else:
                direction[name] = d[i].copy() if has_d[i] else None
                cf[name] = float(conf_[i])
                nv[name] = int(views_[i])
            u = direction[name]
            if u is None:
                continue
            if name == root or (m.father == root and i is not None and had_c[i]):
                assert i is not None
                c = centre[i] if has_c[i] else self.centre[i]
                joint = c - 0.5 * L * u if has_c[i] or had_c[i] else None
            else:
                fj = joints.get(m.father) if m.father else None
                fu = direction.get(m.father) if m.father else None
                share = m.fixation / body.members[m.father].length if m.father else 0.0
                joint = fj[0] + share * self.lengths[m.father] * fu if fj is not None and fu is not None else None
            if joint is not None:
                joints[name] = (joint, joint + L * u)
        hips = joints.get(root)
        return Solution3d(list(body.order), direction, cf, nv, joints, hips[0] if hips else None)
