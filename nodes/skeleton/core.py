"""Skeleton solver core: marker boxes -> member angles, joints and confidences.

Per frame:
0. the candidate blobs of each colour are shortlisted by the body (near
   where that colour's members were, of a fabric's size, not the room's still
   things); each torso candidate (the likeliest and the biggest) is a
   hypothesis, solved whole with steps 1-3, and the cheapest body wins; a poor
   fit also tries every side of the torso blob and, where the torso so far may
   not have been the torso, the candidate at its own scale (`_hypothesis`);
1. the torso from its blob; its 180-degree ambiguity from the
   previous frame (first frame: pointing up); the body scale from its length
   (offline, `limb_scaled`: at least 0.7 of what the limbs' fabric widths give);
2. each limb chain jointly: every assignment of the candidate blobs of the
   reused colours to members (or to "missing") is scored by how well each
   blob starts at the joint the chain predicts (shoulder, elbow, hip, knee),
   by continuity with the previous angle, and by plausible size. The best
   assignment wins, so identities follow the chain, not blob size, and
   spurious blobs (nowhere near a joint) are left out;
3. a member points away from its joint (resolves the box's 180 degrees); its
   angle is the box side (or, for a square blob, the joint-to-centroid line)
   that best fits the chain, the box's shape and the motion so far, so
   foreshortened, wide and half-hidden markers keep the member's direction;
4. a seen member's confidence is below 0.5 where the opposite direction
   scores nearly as well (also hung where its father may end instead), its
   blob fits poorly, or another body tried in the frame fits nearly as well
   with the member elsewhere, and no more than the whole body's fit; a missing
   member keeps a predicted angle (its angle to its father, with a damped
   velocity, so a hidden forearm follows its upper arm) and its confidence
   falls by half each frame;
5. One Euro smoothing of every angle (Casiez 2012).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from operator import itemgetter

import cv2
import numpy as np

from body.model import MARKER_SPAN, MARKER_WIDTH, BodyModel, abs_angle, direction, wrap
from messages import MarkerBox
from nodes.skeleton.forecast import forecast_gap, kept_velocity

MISSING_COST = 0.9
REACH = 1.25  # half-lengths along its member a blob's centroid may lie before it costs (and 0.15 short of)
LOST_COST = 2.0  # a body costing more is also tried afresh on its own torso blob, each side (may be tracked wrong)
LOST_CLUTTER = 4  # ...where the frame has at most this many candidate blobs per marker (calibrated both ways:
# 3: 13.00 deg, 4: 12.75, 5: 13.09; built-in 19.80 for 3-5, 23.97 for 8)
# a torso-colour blob this size against the torso so far is the torso whole, which a body keeping the torso as
# predicted pays for leaving unexplained (and which is judged afresh against it). Measured on the corpus both ways
# against neither: calibrated 14.11 -> 13.64 deg, coverage 71.5 -> 72.4 %, confidently gross 1.17 -> 1.22 %, swaps
# 220 -> 237, live 22.51 -> 22.23; built-in 20.10 -> 19.80, 66.4 -> 67.5 %, 2.36 -> 2.28 %, swaps 250 -> 220, live
# 26.80 -> 24.41; the afresh judgement alone: calibrated 13.82, built-in unchanged; a cost of 0.5: 13.59 / 20.92,
# 1.5: 13.73 / 20.01, 2.5: 13.90 / 19.40
WHOLE_TORSO = (0.75, 2.0)
UNEXPLAINED_TORSO_COST = 1.0
BODY_FIT_GOOD, BODY_FIT_POOR = 4.0, 6.0  # the torso's conf: 1 for a body costing up to the first, 0.3 from the second
HISTORY = 150  # frames of each member's angle kept for forecasting a gap (5 s at 30 fps)
MAX_GAP = 15  # frames a gap is forecast from the member's past
ELONGATED = 1.25  # long/short side ratio above which the torso's long side is trusted
SHORT_SIDE_COST = 0.6  # for taking a clearly elongated box's short side as the member's direction
STATIC_COST = 0.45  # for a blob the room has shown in that colour for seconds, beyond the actor's own share
FLIP_MARGIN = 0.4  # cost by which the opposite direction must lose for a sighting to be sure of its way
FIT_GOOD, FIT_POOR = 0.35, 0.9  # a sighting's cost: below FIT_GOOD it is sure, towards FIT_POOR less so
SHORTLIST_SPARE = 3  # candidates searched per colour beyond its marker count
TORSO_CANDIDATES = 3  # (each way: by the motion so far, and by size) torso-colour blobs each tried with the limbs around it
RETRY_COST = 2.5  # a body costing more is tried with each side of its torso blob as the torso's direction
# a torso-colour blob taken at its own scale (`trust`) is at most this many times the torso so far: a green sofa
# 12x the torso once took its place and blew the body up 3x for the rest of a clip. Measured on the corpus both
# ways against none: built-in 20.99 -> 20.10 deg, confidently gross 2.88 -> 2.36 %, swaps 232 -> 250, live 27.77
# -> 26.80; calibrated 14.15 -> 14.11; 3: built-in 21.60, 5: 20.49, 12: as none
TRUST_BIGGER = 8.0
REDETECT_JUMP = 0.75  # hips further than this (torso lengths) from the last frame's: a body found anew
REDETECT_COST = 2.5  # for a body found anew (its limbs then pay no continuity with the motion so far)
CHALLENGE_MARGIN = 0.5  # by which a body found elsewhere must fit better than the tracked one, before its price
CHALLENGE_FRAMES = 3  # frames running it must, in one place, for the track to be taken as lost and move there
PARTIAL_COST = 0.5  # for keeping the torso as predicted because its candidate blob is small
PARTIAL_ALONG, PARTIAL_TURN = 1.4, 40  # a small torso blob this elongated, this near the forecast, gives its angle
SEEN_ELONGATED = 1.5  # a fabric this much longer than wide shows where its member ends...
SEEN_ALONG = 20  # ...when it lies within this many degrees of the member's direction
_SEEN_ALONG_SIN = math.sin(math.radians(SEEN_ALONG))
STUB_WIDE = 0.8  # a shorter blob at least this share of its fabric's width is a member turned towards the camera
SEEN_SHORTEST, SEEN_LONGEST = 0.4, 1.3  # of the model's length: the range a member is taken to have from its fabric
OTHER_END_APART = 0.2  # of its length: a limb's other possible end this far from the one taken, which turns...
OTHER_END_CONF = 0.4  # ...its child round, leaves the child this sure at most
FOLD_COST, FOLD_LEG_COST, FOLD_FROM = 0.5, 0.5, 160.0  # an arm's, a leg's limb folded back along its father past
# this angle: at 180 (`_fold_weight`)
RIVAL_MARGIN = 0.5  # by which every body putting a member elsewhere must fit worse for the member to be sure
TORSO_TURN_COST = 1.0  # for turning the torso 90 degrees or more within a frame
TURN_ROUND_COST = 0.5  # for the actor turning its back (or front) to the camera
FACING_RETRY_COST = 2.5  # a body costing more is tried turned round
# a torso blob whose extent along the torso gives less than this share of the scale its extent across gives is
# foreshortened (leaning towards the camera, lying along the view): the scale is then its width's. Measured on
# the corpus both ways, at clip starts 0, 1-5 and 2-7 frames in (one start's verdicts are chaotic): calibrated
# 12.32 / 13.93 / 13.95 -> 11.98 / 11.72 / 11.88 deg, built-in 16.81 / 20.81 / 18.98 -> 15.84 / 17.94 / 16.83;
# 0.5 and 0.7 gain less, 0.4 and 0.8 lose
FORESHORTENED = 0.6
# the body's scale is at least this share of the one its limbs' fabric widths give (`limb_scale`): a torso lying
# along the view or mostly hidden, taken at its own scale, gave a third of it (getup_down's floor frames), losing
# every limb; a torso candidate taken at its own scale (`trust`) that is smaller than that pays up to STUB_COST (all
# of it at half the size: a stub of the torso, not the whole one). Measured on the corpus both ways, at clip starts
# 0, 1-5 and 2-7 frames in, against neither: calibrated 11.54 / 11.22 / 11.40 -> 9.85 / 9.94 / 9.88 deg, p95 70.5 /
# 66.6 / 68.3 -> 56.3 / 55.6 / 54.9, coverage 75.9 -> 78.2 %, confidently gross 0.96 / 0.92 / 0.97 -> 0.97 / 1.05 /
# 1.02 %, swaps 193 / 548 / 564 -> 173 / 547 / 489; built-in 15.84 / 17.94 / 16.83 -> 16.04 / 17.01 / 17.57,
# coverage 71.2 -> 73.8 %, confidently gross 1.96 / 2.51 / 2.58 -> 2.17 / 2.69 / 2.70 %, swaps 162 / 535 / 484 ->
# 130 / 436 / 426. The floor alone: calibrated 10.40 / 10.50 / 10.51, confidently gross 1.19 %; 0.6: 10.87, 0.8:
# 10.89; a STUB_COST of 0.75: 10.18, 1.0: 10.48; a stub never trusted: 13.35. A ceiling (1.6 of it) gained little
# and let limbs thinned by an occluder shrink a whole body
LIMB_SCALE_FLOOR = 0.7
STUB_COST = 0.5
LIMB_SCALE_FRAMES = 30  # frames of the chosen bodies' limb widths it is the median of (10: calibrated 10.23, 90: 10.26)
LIMB_SCALE_LIMBS = 3  # limbs a body needs to give one (4: 10.69)
_first = itemgetter(0)  # a (cost, ...) tuple's cost


def side_angles(box: MarkerBox) -> list[float]:
    """Directions of the oriented box's sides, long sides first.

    The minimal-area box follows the straight fabric edges, so it is less
    biased than the principal axis when a corner of the fabric is hidden.
    """
    p = cv2.boxPoints((box.center, box.size, box.angle_deg))  # OpenCV's own angle convention
    a, b = p[1] - p[0], p[2] - p[1]
    if np.hypot(*a) < np.hypot(*b):
        a, b = b, a
    long_, short = abs_angle(float(a[0]), float(a[1])), abs_angle(float(b[0]), float(b[1]))
    return [long_, wrap(long_ + 180), short, wrap(short + 180)]


def _closest(candidates: list[float], reference: float) -> float:
    return min(candidates, key=lambda a: abs(wrap(a - reference)))


class OneEuro:
    """One Euro filter for an angle in degrees (unwrapped internally)."""

    def __init__(self, min_cutoff: float, beta: float, d_cutoff: float) -> None:
        self.min_cutoff, self.beta, self.d_cutoff = min_cutoff, beta, d_cutoff
        self.x: float | None = None
        self.dx = 0.0

    @staticmethod
    def _alpha(cutoff: float, dt: float) -> float:
        tau = 1.0 / (2 * math.pi * cutoff)
        return 1.0 / (1.0 + tau / dt)

    def __call__(self, value: float, dt: float) -> float:
        if self.x is None or dt <= 0:
            self.x = value
            return wrap(value)
        value = self.x + wrap(value - self.x)  # unwrap next to the previous estimate
        dx = (value - self.x) / dt
        a_d = self._alpha(self.d_cutoff, dt)
        self.dx = a_d * dx + (1 - a_d) * self.dx
        cutoff = self.min_cutoff + self.beta * abs(self.dx)
        a = self._alpha(cutoff, dt)
        self.x = a * value + (1 - a) * self.x
        return wrap(self.x)

    def reset(self) -> None:
        self.x = None
        self.dx = 0.0


@dataclass
class MemberState:
    angle: float | None = None  # abs, degrees (unsmoothed estimate)
    velocity: float = 0.0  # deg per frame
    rel: float | None = None  # angle to the father, degrees: a hidden forearm moves with its upper arm
    rel_velocity: float = 0.0
    seen_angle: float | None = None  # the last angle seen (abs)
    history: deque[float] = field(default_factory=lambda: deque(maxlen=HISTORY))  # to father (root: abs); NaN unseen
    gap_future: np.ndarray | None = None  # this gap's forecast from the member's own past (angle changes)
    conf: float = 0.0
    missing: int = 0


@dataclass
class Solution:
    abs_deg: dict[str, float | None]
    conf: dict[str, float]
    joints: dict[str, tuple[tuple[float, float], tuple[float, float]]]
    root: tuple[float, float]
    assigned: dict[str, int]  # member -> index into the frame's boxes
    cost: float = 0.0  # how badly the chosen body fits the frame's blobs (0: perfectly; ~1 a member missing)


@dataclass
class Hypothesis:
    """The body solved around one torso candidate: what `solve` commits if its cost is the lowest."""

    cost: float
    torso: int | None
    partial: bool
    raw: dict[str, float | None]
    assigned: dict[str, int]
    joints: dict[str, tuple[tuple[float, float], tuple[float, float]]]
    hips: tuple[float, float]
    scale: float
    abs_now: dict[str, float | None]  # each member's angle in this solution, seen or predicted
    candidate: int | None = None  # the torso candidate tried (also when kept as predicted)
    trusted: bool = False  # the candidate taken as the whole torso at its own scale
    bigger: bool = False  # the candidate is far bigger than the torso so far
    fresh: bool = False  # a body found away from the tracked one (judged without the motion so far)
    side: float | None = None  # the torso direction it was asked to take (None: the side nearest the last)
    facing: float = 1.0  # 1: facing the camera (its left side on the right of the picture), -1: its back


def _to_segment(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    t = max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / max(ax * ax + ay * ay, 1e-9)))
    return math.hypot(p[0] - a[0] - t * ax, p[1] - a[1] - t * ay)


def _seen_end(box: MarkerBox, way: tuple[float, float], joint: tuple[float, float], length: float,
              width: float = 0.0) -> tuple[float, float] | None:
    """Where a member's free end is, by its fabric: the fabric covers MARKER_SPAN of the member, so its far
    end lies beyond the fabric's. Where the member is turned towards the camera, or the joint it hangs from
    was placed a little off, this puts the next joint where it is, not a model length along. A short stub
    (not SEEN_ELONGATED) as wide as its fabric (`width`, STUB_WIDE of it) is a member turned towards the
    camera: it ends where its fabric's extent says (plain mocap punch: an upper arm pointing forward hung its
    forearm from a model length on, 49 px past the elbow, and the forearm turned round at conf 1.0; the plain
    clips 4.95 -> 4.20 deg, the corpus both ways built-in 17.88 -> 16.95, calibrated 12.75 -> 12.65, swaps
    187 -> 161 and 228 -> 193). None (the model's length will do) for a narrower stub (mostly hidden), a blob
    merged with something, a fabric across the member. `way`: the member's direction (`direction` of its
    angle)."""
    if box.length < SEEN_ELONGATED * box.width:
        return _extent_end(box, way, joint, length) if width and box.width >= STUB_WIDE * width else None
    dx, dy = way
    if abs(dx * box.axis[1] - dy * box.axis[0]) > _SEEN_ALONG_SIN:  # not along the fabric's axis, either way
        return None
    end, reach = _fabric_end(box, way, joint, box.length)
    return end if SEEN_SHORTEST * length <= reach <= SEEN_LONGEST * length else None


def _fabric_end(box: MarkerBox, way: tuple[float, float], joint: tuple[float, float], extent: float
                ) -> tuple[tuple[float, float], float]:
    """Where a member ends whose fabric, `extent` long along `way`, covers MARKER_SPAN of it, and how far that
    is from `joint` along `way`."""
    dx, dy = way
    half = 0.5 * extent / (MARKER_SPAN[1] - MARKER_SPAN[0])
    end = (box.centroid[0] + dx * half, box.centroid[1] + dy * half)
    return end, (end[0] - joint[0]) * dx + (end[1] - joint[1]) * dy


def _extent_end(box: MarkerBox, way: tuple[float, float], joint: tuple[float, float], length: float
                ) -> tuple[float, float] | None:
    """Where a member ends by its fabric's extent along `way` (a square stub's: its box across, as much as
    along), if that is between SEEN_SHORTEST of its length and its length from `joint`."""
    along = abs(way[0] * box.axis[0] + way[1] * box.axis[1])
    extent = box.length * along + box.width * math.sqrt(max(0.0, 1.0 - along * along))
    end, reach = _fabric_end(box, way, joint, extent)
    return end if SEEN_SHORTEST * length <= reach <= length else None


def _other_end(box: MarkerBox, way: tuple[float, float], joint: tuple[float, float], length: float,
               width: float = 0.0) -> tuple[float, float] | None:
    """The end a member's fabric does not show, where it is OTHER_END_APART from the one taken: the model's
    length along where the fabric shows an end (a folded child may hide the rest), or the fabric's own
    extent where it shows none (a member turned towards the camera looks short, its fabric square)."""
    dx, dy = way
    model_end = (joint[0] + dx * length, joint[1] + dy * length)
    seen = _seen_end(box, way, joint, length, width)
    other = model_end if seen is not None else _extent_end(box, way, joint, length)
    return other if other is not None and math.dist(other, seen or model_end) > OTHER_END_APART * length else None


def _fold(angle: float, father: float) -> float:
    """How far a limb is folded back along its father past FOLD_FROM: 0 below, 1 lying along it."""
    return min(1.0, max(0.0, (abs(wrap(angle - father)) - FOLD_FROM) / (180.0 - FOLD_FROM)))


def _fit_conf(cost: float, good: float, poor: float) -> float:
    """1 for a cost up to `good`, falling to 0.3 from `poor`: a fit this poor must not read as sure."""
    return 1.0 - 0.7 * min(1.0, max(0.0, cost - good) / (poor - good))


def _ragged_cost(box: MarkerBox) -> float:
    """A fabric fills most of its oriented box; a patch of fur, wood grain or a print's specks does not."""
    fill = box.area / max(1.0, box.length * box.width)
    return max(0.0, 0.55 - fill) * 2.0


@dataclass
class SkeletonSolver:
    body: BodyModel
    min_cutoff: float = 1.5
    beta: float = 0.5
    d_cutoff: float = 2.0
    smoothing: bool = True
    # a whole torso blob left unexplained costs, and is judged afresh (WHOLE_TORSO): off for a rig's views, whose
    # 3-D identification did worse with it (tests/test_pose3d.py's plain jump: a shin 115 deg off at conf 0.85
    # where both views' 2-D chains were sure and right; bench.pose3d's takes 12.32 deg hard either way)
    whole_torso: bool = True
    # a foreshortened torso blob is scaled by its width (FORESHORTENED): off for a rig's views too, for the same
    # reason (the same jump, 2.5 -> 7.2 deg, the shin again; bench.pose3d's hard spin 13.13 -> 18.53)
    foreshortened: bool = True
    # the scale is at least a share of what the limbs' fabric widths give (LIMB_SCALE_FLOOR): on for offline runs,
    # solved both ways, where it gains; off live, whose forward pass it makes more often confidently wrong (corpus,
    # starts 0 / 1,3,5 / 2,4,7, built-in: 2.70 / 3.79 / 3.71 -> 4.95 / 5.38 / 5.64 %, calibrated 2.04 / 1.98 / 1.95
    # -> 2.31 / 2.38 / 2.27 %, for a mean of 24.43 / 29.15 / 26.59 -> 25.33 / 27.46 / 26.95 and 18.45 / 18.91 /
    # 18.71 -> 18.67 / 18.22 / 18.61 deg), and in a rig's views (bench.pose3d's plain 3.63 -> 3.73, hard 11.55 ->
    # 11.98)
    limb_scaled: bool = False
    states: dict[str, MemberState] = field(default_factory=dict)
    filters: dict[str, OneEuro] = field(default_factory=dict)
    scale_history: list[float] = field(default_factory=list)
    last_stamp: int | None = None
    torso_area: float = 0.0
    limb_widths: deque[float] = field(default_factory=lambda: deque(maxlen=LIMB_SCALE_FRAMES))  # `limb_scale`
    _limb_scale: float = 0.0  # their median, worked out once a frame
    last_hips: tuple[float, float] | None = None
    last_joints: dict[str, tuple[tuple[float, float], tuple[float, float]]] = field(default_factory=dict)
    actor_static: float = 0.0  # how static the actor's own blobs have been lately (a still actor: near 1)
    _fresh: bool = False  # solving a body found away from the tracked one: no continuity with its motion
    _challenge: tuple[int, tuple[float, float] | None] = (0, None)  # frames a body elsewhere fitted better, where
    facing: float = 1.0  # the actor's front (1) or back (-1) to the camera: which side its left limbs hang from
    _facing: float = 1.0  # the facing of the hypothesis being solved
    _sides: dict[int, tuple[list[float], list[tuple[float, float, float]]]] = field(default_factory=dict)  # `_sides_of`
    _terms: dict[tuple, tuple] = field(default_factory=dict)  # each (member, box, scale)'s joint-free cost terms
    _sightings: dict[tuple, tuple] = field(default_factory=dict)  # this frame's `_member` results of a blob
    _predicted: dict[tuple, float | None] = field(default_factory=dict)  # this frame's `_predict`s (no commit)
    _bodies: list[Hypothesis] = field(default_factory=list)  # every body tried this frame: the chosen one's rivals

    def __post_init__(self) -> None:
        for n in self.body.members:
            self.states[n] = MemberState()
            self.filters[n] = OneEuro(self.min_cutoff, self.beta, self.d_cutoff)
        self._markers = sum(self.body.marker_counts().values())
        self.chains = self._chains()
        self.layouts = [self._layout(chain) for chain in self.chains]
        self._fold_weights = {n: self._fold_weight(n) for n in self.body.members}  # the body's: once

    def _chains(self) -> list[list[str]]:
        """Marked members grouped into the chains that share reused colours."""
        root = self.body.root
        limbs = [n for n in self.body.order if n != root and self.body.members[n].colour]
        groups: list[set[str]] = []
        for n in limbs:
            colour = self.body.members[n].colour
            linked = {g for g in range(len(groups)) if any(self.body.members[m].colour == colour
                                                           or self._same_limb(m, n) for m in groups[g])}
            merged = {n}.union(*(groups[g] for g in linked)) if linked else {n}
            groups = [g for i, g in enumerate(groups) if i not in linked] + [merged]
        return [[n for n in self.body.order if n in g] for g in groups]

    def _layout(self, chain: list[str]) -> tuple[dict[str, int], list[list[int]], list[list[int]]]:
        """A chain's shape, fixed by the body: each member's position, the positions of its ancestors in the
        chain, and its limbs (a member and its descendants in the chain)."""
        members = self.body.members
        pos = {n: i for i, n in enumerate(chain)}
        ancestors = []
        for n in chain:
            up, f = [], members[n].father
            while f is not None:
                if f in pos:
                    up.append(pos[f])
                f = members[f].father
            ancestors.append(up)
        limbs: list[list[int]] = []
        for i in range(len(chain)):
            home = next((limb for limb in limbs if any(a in limb for a in ancestors[i])), None)
            if home is None:
                limbs.append([i])
            else:
                home.append(i)
        return pos, ancestors, limbs

    def _same_limb(self, a: str, b: str) -> bool:
        m = self.body.members
        return m[a].father == b or m[b].father == a

    # -- geometry helpers ----------------------------------------------------------
    def _scale(self, torso_box: MarkerBox | None, commit: bool = False, own: bool = False,
               angle: float | None = None) -> float:
        """The body's scale (pixels per model unit) from the torso blob's recent sizes (`own`: its own)."""
        history = self.scale_history
        if torso_box is not None:
            seen = self._torso_scale(torso_box, angle)
            if own:
                if commit:
                    self.scale_history = [seen]
                return self._bounded(seen)
            history = [*history, seen][-60:]
            if commit:
                self.scale_history = history
        if not history:  # no torso seen yet: the limbs' floor, if any
            return self._bounded(0.0) or 1.0
        ranked = sorted(history)
        kept = ranked[int(0.8 * (len(ranked) - 1))]  # occlusion only shortens the blob
        if torso_box is not None and not commit and abs(math.log(history[-1] / kept)) > math.log(1.4):
            return self._bounded(history[-1])  # a blob of another size than the torso so far: judged at its own scale
        return self._bounded(kept)

    def _bounded(self, scale: float) -> float:
        """`scale`, at least LIMB_SCALE_FLOOR of `limb_scale`."""
        return max(scale, LIMB_SCALE_FLOOR * self.limb_scale())

    def limb_scale(self) -> float:
        """The scale the recent chosen bodies' limb fabrics give by their widths (0: none yet, or off): a
        fabric's width holds however its member turns, where the torso blob's length does not."""
        return self._limb_scale

    def _note_limb_widths(self, assigned: dict[str, int], boxes: list[MarkerBox]) -> None:
        if not self.limb_scaled:
            return
        widths = [min(boxes[i].size) / self._fabric_width(name, 1.0) for name, i in assigned.items()
                  if name != self.body.root]
        if len(widths) >= LIMB_SCALE_LIMBS:
            self.limb_widths.append(float(np.median(widths)))
            self._limb_scale = float(np.median(self.limb_widths))

    def _torso_scale(self, box: MarkerBox, angle: float | None) -> float:
        """One torso blob's scale: its length over the fabric's, unless, the torso's direction known, its
        extent along that is under FORESHORTENED of what its extent across gives over the fabric's width:
        then the latter (a torso leaning towards the camera is short on screen but as wide as ever)."""
        torso = self.body.members[self.body.root]
        span = (MARKER_SPAN[1] - MARKER_SPAN[0]) * torso.length
        by_length = box.length / span
        if angle is None or not self.foreshortened:
            return by_length
        d = math.radians(angle - abs_angle(*box.axis))  # length and width lie along and across the principal axis
        c, s = abs(math.cos(d)), abs(math.sin(d))
        along, across = box.length * c + box.width * s, box.length * s + box.width * c
        by_width = across / self._fabric_width(self.body.root, 1.0)
        return by_width if along / span < FORESHORTENED * by_width else by_length

    def _sides_of(self, box: MarkerBox) -> tuple[list[float], list[tuple[float, float, float]]]:
        """`side_angles(box)`, and each with its direction: worked out once a frame for all its hypotheses."""
        got = self._sides.get(id(box))
        if got is None:
            angles = side_angles(box)
            got = self._sides[id(box)] = (angles, [(a, *direction(a)) for a in angles])
        return got

    def _root_angle(self, box: MarkerBox, prior: float | None) -> float:
        """The torso: the side nearest its previous angle (it never turns 90 degrees in a frame, and arms in
        front cut its blob into any shape); at first, the long side that points up."""
        sides = self._sides_of(box)[0]
        if prior is not None:
            return _closest(sides, prior)
        return _closest(sides[:2] if box.length / max(1.0, box.width) >= ELONGATED else sides, 0.0)

    def _direction_costs(self, name: str, box: MarkerBox, joint: tuple[float, float], scale: float,
                         predicted: float | None) -> list[tuple[float, float, float, float]]:
        """(cost, angle, its direction) of every direction `box` allows as member `name` hanging from `joint`.

        The directions: its long sides, its short sides for a marker wider than long (the visible stub
        of a mostly hidden one, or one seen end-on), the joint-to-centroid line for a square one. Each
        is scored by how well the blob then lies along the member from its joint, by the box's shape,
        and by continuity with the `predicted` angle (`_prior`). So a near-square stub takes the side that
        agrees with the chain and the motion, not the one nearest a joint estimate that may be off by a few
        pixels; and how far apart the best and the opposite direction score says how sure it is.
        """
        length = self.body.members[name].length * scale
        cx, cy = box.centroid
        vx, vy = cx - joint[0], cy - joint[1]
        expected = 0.5 * length
        terms_key = (name, id(box), scale)
        terms = self._terms.get(terms_key)
        if terms is None:  # what does not depend on the joint: the same for every hypothesis of the frame
            ratio = box.length / max(1.0, box.width)
            sides = self._sides_of(box)[1]
            short_cost = SHORT_SIDE_COST * min(1.0, max(0.0, (ratio - 1.0) / 0.5))
            area_ratio = box.area / max(1.0, self._fabric_area(name, scale))
            stub = area_ratio < 0.6  # most of the marker hidden: its sides still follow the member, its centroid
            shared = STATIC_COST * max(0.0, box.static - self.actor_static) + _ragged_cost(box)
            shared += 0.6 if area_ratio > 2.5 or area_ratio < 0.08 else 0.0
            terms = self._terms[terms_key] = (
                [(*sides[0], 0.0), (*sides[1], 0.0), (*sides[2], short_cost), (*sides[3], short_cost)],
                ratio < 1.1 and not stub, 1.5 if stub else 0.5, shared)  # a stub: lean on the motion so far
        candidates, aim, continuity, shared = terms
        if aim and math.hypot(vx, vy) > 1e-6:  # a square blob sits too near the joint to aim by
            toward = abs_angle(vx, vy)
            candidates = [*candidates, (toward, *direction(toward), 0.0)]
        out = []
        far, near = REACH * expected, 0.15 * expected
        for angle, dx, dy, cost in candidates:  # the hot loop of the solver: plain arithmetic, no calls
            along = vx * dx + vy * dy
            cost += abs(vx * dy - vy * dx) / length
            over, short = along - far, near - along  # at most one of them positive (near < far)
            if over > 0.0:
                cost += over / length
            elif short > 0.0:
                cost += short / length
            if predicted is not None:
                turn = angle - predicted
                if not -180.0 < turn <= 180.0:
                    turn = wrap(turn)
                turn = (turn / 60) ** 2
                cost += continuity * (turn if turn < 1.0 else 1.0)
            out.append((cost + shared, angle, dx, dy))
        return out

    def _fold_weight(self, name: str) -> float:
        """The cost of a limb lying folded back along its father (`_fold`): an elbow or knee bent past FOLD_FROM
        in the picture is rare in motion capture (the corpus's visible forearms 0.3-1.1 % of frames past 160 deg,
        shins 2 %: kneeling, a kick), a fold read wrong common (the solver's forearms past 150 deg were wrong in
        3 of 4). Arms (a father hung from the root's upper half) pay FOLD_COST, legs FOLD_LEG_COST. Measured
        both ways against none: calibrated 18.49 -> 17.65 deg, built-in 25.96 -> 25.00, the plain mocap clips
        5.74 -> 5.68 (the kick 9.8 -> 13.6: its folds are real); from 150 deg: 17.05, but built-in 28.70."""
        father = self.body.members[name].father
        if father is None or father == self.body.root:
            return 0.0
        arm = self.body.members[father].fixation > 0.5 * self.body.members[self.body.root].length
        return FOLD_COST if arm else FOLD_LEG_COST

    def _prior(self, name: str, father_now: float | None) -> float | None:
        """The angle a sighting of `name` is judged continuing: none for a member long unseen, or for a body
        found afresh (its motion so far belongs to what was tracked)."""
        if self._fresh or self.states[name].missing >= 5:
            return None
        return self._predict(name, father_now)

    def _member(self, name: str, idx: int | None, boxes: list[MarkerBox], joint: tuple[float, float] | None,
                scale: float, father_now: float | None) -> tuple[float, float | None, tuple | None, bool]:
        """Cost, angle, (joint, end) and seen-ness of member `name` as blob `idx` (None: unseen) hanging from
        `joint`, its father at `father_now`.

        The hypotheses of a frame often hang the same blob at the same joint (measured on the corpus and
        the fake camera's clips: a seventh to a third of the sightings costed), so a sighting is costed once
        a frame, kept on all it depends on; its continuity prior (`_prior`) stands for the father's angle
        and `_fresh`.
        """
        if idx is None or joint is None:
            angle = self._predict(name, father_now)
            ends = None
            if joint is not None and angle is not None:
                length = self.body.members[name].length * scale
                dx, dy = direction(angle)
                ends = (joint, (joint[0] + dx * length, joint[1] + dy * length))
            return (MISSING_COST if idx is None else 2.0), angle, ends, False
        predicted = self._prior(name, father_now)
        fold = self._fold_weights[name] if father_now is not None else 0.0
        key = (name, idx, joint, scale, predicted, father_now if fold else None)
        got = self._sightings.get(key)
        if got is None:
            box = boxes[idx]
            costs = self._direction_costs(name, box, joint, scale, predicted)
            if fold:
                costs = [(c + fold * _fold(angle, father_now), angle, dx, dy) for c, angle, dx, dy in costs]
            cost, angle, dx, dy = min(costs, key=_first)
            length = self.body.members[name].length * scale
            end = _seen_end(box, (dx, dy), joint, length, self._fabric_width(name, scale))
            got = self._sightings[key] = (cost, angle, (joint, end or (joint[0] + dx * length, joint[1] + dy * length)),
                                          True)
        return got

    def _sighting_conf(self, name: str, box: MarkerBox, joint: tuple[float, float], scale: float,
                       father_now: float | None, other_joint: tuple[float, float] | None = None) -> float:
        """How sure a sighting is: below 0.5 where the opposite direction scores nearly as well (a folded
        limb, a blob end-on), also from `other_joint` (where its father may end instead), or the blob fits
        the member poorly; a wrong answer must not read as sure."""
        prior = self._prior(name, father_now)
        costs = self._direction_costs(name, box, joint, scale, prior)
        best_cost, best_angle = min(costs, key=_first)[:2]
        opposite = min((c[0] for c in costs if abs(wrap(c[1] - best_angle)) > 90), default=math.inf)
        sure_way = 0.3 + 0.7 * min(1.0, (opposite - best_cost) / FLIP_MARGIN)
        if other_joint is not None and abs(wrap(min(self._direction_costs(name, box, other_joint, scale, prior),
                                                    key=_first)[1] - best_angle)) > 90:
            sure_way = min(sure_way, OTHER_END_CONF)  # hung where its father may end instead, it turns round
        return min(sure_way, _fit_conf(best_cost, FIT_GOOD, FIT_POOR))

    # -- solving -------------------------------------------------------------------
    def solve(self, boxes: list[MarkerBox], stamp_ns: int) -> Solution:
        dt = (stamp_ns - self.last_stamp) / 1e9 if self.last_stamp is not None else 0.0
        self.last_stamp = stamp_ns
        self._new_frame()
        by_colour = self._shortlist(boxes)
        torso_colour = self.body.members[self.body.root].colour
        candidates: list[int | None] = []
        if torso_colour:  # the likeliest by the motion so far, and the biggest: a lost track is found again
            biggest = [i for i, b in enumerate(boxes) if b.colour == torso_colour][:TORSO_CANDIDATES - 1]
            for i in by_colour.get(torso_colour, [])[:TORSO_CANDIDATES - 1] + biggest:
                if i not in candidates:
                    candidates.append(i)
            by_colour[torso_colour] = [*candidates, *(i for i in by_colour.get(torso_colour, []) if i not in candidates)]
        # every torso candidate is tried with the limbs it implies: a green sofa has no arms around it
        tried = sorted((self._hypothesis(i, boxes, by_colour) for i in candidates or [None]), key=lambda h: h.cost)
        if tried[0].cost > RETRY_COST:  # a poor fit: perhaps the torso so far was not the torso
            for h in list(tried):
                if (h.partial or h.bigger) and h.candidate is not None \
                        and boxes[h.candidate].area <= TRUST_BIGGER * max(self.torso_area, 1.0):
                    tried.append(self._hypothesis(h.candidate, boxes, by_colour, trust=True))
            tried.sort(key=lambda h: h.cost)
        best = tried[0]
        squarish = best.torso is not None and boxes[best.torso].length < ELONGATED * boxes[best.torso].width
        if best.torso is not None and (best.cost > RETRY_COST or squarish or self.states[self.body.root].angle is None):
            # a poor fit, or a square blob (bent towards the camera): perhaps the torso's direction is wrong;
            # each side of the best torso blobs is tried with the limbs, so a wrong start does not lock in
            for h in tried[:2]:
                if h.torso is None:
                    continue
                for side in self._sides_of(boxes[h.torso])[0]:
                    if abs(wrap(side - h.raw[self.body.root])) > 1:
                        other = self._hypothesis(h.torso, boxes, by_colour, side, h.trusted)
                        best = other if other.cost < best.cost else best
        if best.cost > FACING_RETRY_COST and best.torso is not None:  # a poor fit: perhaps the actor turned round
            turned = self._hypothesis(best.candidate, boxes, by_colour, best.side, best.trusted, -best.facing)
            best = turned if turned.cost + TURN_ROUND_COST < best.cost else best
        lost, blob, trusted = best.torso, best.candidate, best.trusted
        if lost is None:  # the torso kept as predicted: is a whole one in view?
            whole = [i for i in candidates if i is not None and self._whole_torso(boxes[i], self.torso_area)]
            lost = blob = max(whole, key=lambda i: boxes[i].area) if whole else None
            trusted = False
        if best.cost > LOST_COST and lost is not None and len(boxes) <= LOST_CLUTTER * self._markers:
            # a body fitting this badly may be the actor tracked wrong (a torso taken across, held by the motion
            # so far, or kept as predicted beside a whole torso blob): that blob judged afresh, each side, either
            # facing (a body tracked the wrong way round fits its limbs only turned: calibrated 13.64 -> 13.00 deg,
            # live 22.23 -> 20.78, confidently gross 2.96 -> 2.25 %, swaps 237 -> 256), challenges it as a body
            # found elsewhere does. Not in a room full of the markers' colours, where a body found afresh is
            # mostly found wrong (measured on the corpus: built-in filters over photos keep 30-39 candidates a
            # frame)
            tried += [self._hypothesis(blob, boxes, by_colour, side, trusted, facing, afresh=True)
                      for side in self._sides_of(boxes[lost])[0] for facing in (None, -self.facing)]
        best = self._challenged(best, tried)
        self.facing = self._facing = best.facing  # the frame's joints (_finish) hang as the chosen body's do
        if best.torso is not None:
            box = boxes[best.torso]
            if best.trusted:
                self.torso_area = box.area
            elif not best.partial:
                self.torso_area = max(self.torso_area * 0.98, box.area)
            self._scale(box, commit=True, own=best.trusted, angle=best.raw.get(self.body.root))
        self.last_hips = best.hips
        if best.assigned:  # an actor standing still is as static as the room: only more static than it is suspect
            seen = [boxes[i].static for i in best.assigned.values()]
            self.actor_static = 0.5 * self.actor_static + 0.5 * sum(seen) / len(seen)
        sure = self._sureness(best, boxes)
        self._note_limb_widths(best.assigned, boxes)
        self._new_frame()  # what was kept holds for the state so far, which _finish moves on
        sol = self._finish(best.raw, sure, best.assigned, best.joints, best.hips, best.scale, dt)
        sol.cost = best.cost
        return sol

    def afresh(self) -> SkeletonSolver:
        """A solver configured as this one, knowing of the motion so far only the actor's size (its torso blob's
        area). The backward pass starts from the clip's end so: blind, it took the biggest blob of the torso's
        colour for the torso (kick_cat's green sofa, 10x the actor's torso, for the whole clip: 40.1 -> 11.4 deg;
        crawl_astronaut's floor mat, 56.4 -> 37.7; built-in filters 19.80 -> 17.88, calibrated unchanged). The
        recent scales too made it worse (calibrated 12.75 -> 12.88)."""
        new = SkeletonSolver(self.body, self.min_cutoff, self.beta, self.d_cutoff, self.smoothing, self.whole_torso,
                             self.foreshortened, self.limb_scaled)
        new.torso_area = self.torso_area
        return new

    def _new_frame(self) -> None:
        """Forget what was worked out once per frame (keyed on the frame's boxes and the solver's state)."""
        self._sides, self._terms, self._sightings, self._predicted = {}, {}, {}, {}
        self._bodies = []

    def _challenged(self, best: Hypothesis, tried: list[Hypothesis]) -> Hypothesis:
        """The tracked body, unless a body found elsewhere has fitted better (but for the price of being found
        anew) for CHALLENGE_FRAMES frames running, in one place: then the track was lost, and that is the
        actor. One frame's better fit elsewhere is a coincidence; several in a row are not."""
        if best.fresh:
            self._challenge = (0, None)
            return best
        fresh = [h for h in tried if h.fresh]
        challenger = min(fresh, key=lambda h: h.cost) if fresh else None
        if challenger is None or challenger.cost - REDETECT_COST >= best.cost - CHALLENGE_MARGIN:
            self._challenge = (0, None)
            return best
        count, where = self._challenge
        torso_len = self.body.members[self.body.root].length * challenger.scale
        count = count + 1 if where is not None and math.dist(where, challenger.hips) < 0.5 * torso_len else 1
        if count >= CHALLENGE_FRAMES:
            self._challenge = (0, None)
            return challenger
        self._challenge = (count, challenger.hips)
        return best

    def _sureness(self, h: Hypothesis, boxes: list[MarkerBox]) -> dict[str, float]:
        """The confidence of each sighting of the chosen body: the torso's by the whole body's fit (a torso
        taken across or upside down fits its limbs badly: measured on the corpus, every wrong torso cost over
        4, most over 6), a limb's by its own blob and no more than the body's: a limb hung on a body that
        fits badly is not sure however well its blob fits (measured on the corpus, built-in filters: a third
        of the sure limbs of bodies costing over 5 were more than 45 deg off, against 1-7 % below). A body
        found anew rivals the torso without its price: fitting better than the tracked body, it makes the
        tracked torso unsure while the challenge runs (kick_cat: a torso read across its square blob, 90 deg
        off, had conf 1.0 for frames on end)."""
        out = {}
        body_fit = _fit_conf(h.cost, BODY_FIT_GOOD, BODY_FIT_POOR)
        if h.raw.get(self.body.root) is not None:  # its own blob, or a small one giving only its lean
            out[self.body.root] = body_fit
        for name, idx in h.assigned.items():
            father = self.body.members[name].father
            if father is not None and name in h.joints:
                sighting = self._sighting_conf(name, boxes[idx], h.joints[name][0], h.scale, h.abs_now.get(father),
                                               self._other_joint(name, h, boxes))
                out[name] = min(sighting, body_fit)
        for name in out:  # a member a body fitting nearly as well puts elsewhere is not sure where it is
            angle = h.abs_now.get(name)
            if angle is None:
                continue
            price = REDETECT_COST if name == self.body.root else 0.0
            rival = min((r.cost - (price if r.fresh else 0.0) for r in self._bodies if r.abs_now is not h.abs_now
                         and r.abs_now.get(name) is not None and abs(wrap(r.abs_now[name] - angle)) > 45),
                        default=math.inf)
            out[name] = min(out[name], 0.3 + 0.7 * min(1.0, max(0.0, rival - h.cost) / RIVAL_MARGIN))
        return out

    def _other_joint(self, name: str, h: Hypothesis, boxes: list[MarkerBox]) -> tuple[float, float] | None:
        """Where `name` would join its father if the father ended where its fabric does not show (a limb
        folded over it, or turned towards the camera): None where the father's end is not in doubt."""
        father = self.body.members[name].father
        if father is None or father not in h.assigned or father == self.body.root or father not in h.joints:
            return None
        angle, (joint, _end) = h.abs_now.get(father), h.joints[father]
        if angle is None:
            return None
        length = self.body.members[father].length * h.scale
        other = _other_end(boxes[h.assigned[father]], direction(angle), joint, length,
                           self._fabric_width(father, h.scale))
        return None if other is None else self._hang(name, angle, (joint, other), h.scale)

    def _whole_torso(self, box: MarkerBox, area_ref: float) -> bool:
        """A torso-colour blob the size the torso has had (not a scrap of it or of the room, nor a sofa), where
        the rule is on (`whole_torso`)."""
        return self.whole_torso and bool(area_ref) and WHOLE_TORSO[0] <= box.area / area_ref <= WHOLE_TORSO[1]

    def _fabric_width(self, name: str, scale: float) -> float:
        """Pixels across member `name`'s fabric, facing the camera, at `scale`."""
        return MARKER_WIDTH * self.body.members[name].width * scale

    def _fabric_area(self, name: str, scale: float) -> float:
        """Pixels of member `name`'s fabric, whole and facing the camera, at `scale`."""
        m = self.body.members[name]
        return (MARKER_SPAN[1] - MARKER_SPAN[0]) * (m.length * scale) * MARKER_WIDTH * m.width * scale

    def _shortlist(self, boxes: list[MarkerBox]) -> dict[str, list[int]]:
        """Per colour, the candidate blobs worth a place in the search, best first: near where that colour's
        members were last frame, of a size a fabric of the body's scale can have, not the room's still things.
        A room can hold many blobs of a colour (a flag's stripes, a cushion); the search is exhaustive only
        over these few."""
        by_colour: dict[str, list[int]] = {}
        for i, b in enumerate(boxes):
            by_colour.setdefault(b.colour, []).append(i)
        counts = self.body.marker_counts()
        scale = self._scale(None)
        torso_len = self.body.members[self.body.root].length * scale
        out: dict[str, list[int]] = {}
        for colour, idxs in by_colour.items():
            room = counts.get(colour, 0) + SHORTLIST_SPARE
            if len(idxs) <= room:
                out[colour] = idxs
                continue
            members = [n for n, m in self.body.members.items() if m.colour == colour]
            biggest = max(self._fabric_area(n, scale) for n in members)

            def score(i: int, members: list[str] = members, biggest: float = biggest) -> float:
                b = boxes[i]
                size = b.area / biggest
                cost = max(0.0, math.log(size / 2.5)) + max(0.0, math.log(0.05 / size)) + b.static
                near = [self.last_joints[n] for n in members if n in self.last_joints]
                if near:  # bounded: last frame's solution may be the wrong one
                    cost += 0.5 * min(2.0, min(_to_segment(b.centroid, j, e) for j, e in near) / max(torso_len, 1.0))
                elif self.last_hips is not None:
                    cost += max(0.0, math.dist(b.centroid, self.last_hips) / max(2.5 * torso_len, 1.0) - 1.0)
                return cost

            likely = sorted(idxs, key=score)[:room]
            out[colour] = likely + [i for i in idxs[:2] if i not in likely]  # and the two biggest, always
        return out

    def _hypothesis(self, torso_idx: int | None, boxes: list[MarkerBox], by_colour: dict[str, list[int]],
                    side: float | None = None, trust: bool = False, facing: float | None = None,
                    afresh: bool = False) -> Hypothesis:
        """The whole body solved around one torso candidate (or none), its direction the side nearest the
        previous one or `side`, with its cost; no state changes. `trust`: the candidate is taken as the
        whole torso at its own scale, whatever the torso looked like so far (which may have been wrong).
        `facing`: front or back to the camera (the last frame's unless given)."""
        self._facing = self.facing if facing is None else facing
        body = self.body
        root = body.root
        torso_box = boxes[torso_idx] if torso_idx is not None else None
        cost = 0.0
        partial = across = bigger = False
        area_ref = torso_box.area if trust and torso_box is not None else self.torso_area
        if torso_box is not None:
            cost += STATIC_COST * max(0.0, torso_box.static - self.actor_static) + _ragged_cost(torso_box)
            if area_ref:
                ratio = torso_box.area / area_ref
                cost += max(0.0, 0.4 - ratio) * 3 + min(1.5, max(0.0, ratio - 2.0))  # far smaller or bigger
                bigger = ratio > 2.0
                partial = ratio < 0.75
                if partial:  # the torso kept as predicted: seeing it is better, the more so the longer unseen
                    cost += PARTIAL_COST * (1 + min(10, self.states[root].missing) / 2)
                    if any(self._whole_torso(boxes[i], area_ref)
                           for i in by_colour.get(body.members[root].colour, []) if i != torso_idx):
                        cost += UNEXPLAINED_TORSO_COST  # ...beside a whole torso blob it leaves unexplained
        raw: dict[str, float | None] = {}
        assigned: dict[str, int] = {}
        use_box = torso_box if not partial else None  # mostly hidden (arms in front): keep the predicted torso
        if use_box is not None:
            prior = self.states[root].angle if not afresh else None
            raw[root] = self._root_angle(use_box, prior) if side is None else side
            ratio = use_box.length / max(1.0, use_box.width)
            whole = ratio >= 1.3 and use_box.area >= 0.8 * area_ref  # a clean torso: its long axis holds
            across = min(abs(wrap(raw[root] - a)) for a in self._sides_of(use_box)[0][:2]) > 45
            if side is not None and not (whole and not across):  # a turn, or at the start not pointing up,
                turn = wrap(side - prior) if prior is not None else wrap(side)  # costs: the limbs must show it
                cost += TORSO_TURN_COST * min(1.0, (turn / 90) ** 2)
            if across:  # across a clearly elongated blob
                cost += SHORT_SIDE_COST * min(1.0, max(0.0, (ratio - 1.0) / 0.5)) * (2.0 if whole else 1.0)
            assigned[root] = torso_idx
        joints: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {}
        torso_angle = raw.get(root) if raw.get(root) is not None else self._predict(root, None)
        if partial and torso_box is not None and torso_angle is not None and side is None \
                and torso_box.length >= PARTIAL_ALONG * torso_box.width:
            # bent towards the camera, or half hidden: the blob is small, but its long axis still says
            # which way the torso leans (near the forecast: a hidden half may cut it at any angle)
            seen = self._root_angle(torso_box, torso_angle)
            if abs(wrap(seen - torso_angle)) < PARTIAL_TURN:
                torso_angle = raw[root] = seen
        scale = self._scale(use_box, own=trust, angle=raw.get(root))
        if trust and use_box is not None:  # smaller than the limbs allow (LIMB_SCALE_FLOOR): perhaps a stub
            seen = self._torso_scale(use_box, raw.get(root))
            if seen < scale:
                cost += STUB_COST * min(1.0, math.log(scale / seen) / math.log(2))
        torso_len = body.members[root].length * scale
        half_hidden = torso_box is not None and area_ref and torso_box.area < 0.92 * area_ref
        torso_end = None
        if torso_box is not None and torso_angle is not None and not (half_hidden and self.last_hips):
            dx, dy = direction(torso_angle)
            mid = 0.5 * (MARKER_SPAN[0] + MARKER_SPAN[1]) * torso_len
            if use_box is not None and (seen := _seen_end(use_box, (dx, dy), use_box.centroid, mid)):
                mid = math.dist(use_box.centroid, seen)  # bent towards the camera: shorter on screen
                torso_end = seen
            hips = (torso_box.centroid[0] - dx * mid, torso_box.centroid[1] - dy * mid)
        elif self.states[root].angle is not None and self.last_hips:
            hips = self.last_hips
        else:
            hips = (body.position[0], body.position[1])
        self._fresh = False
        if self.last_hips is not None and self.states[root].angle is not None:
            jump = math.hypot(hips[0] - self.last_hips[0], hips[1] - self.last_hips[1]) / max(torso_len, 1.0)
            # the hips move a fraction of the torso's length a frame; a body found elsewhere is judged
            # afresh, without the motion so far (which belongs to what was tracked until now)
            self._fresh = afresh or jump > REDETECT_JUMP
            cost += REDETECT_COST if self._fresh else (jump / 0.5) ** 2
        if torso_angle is not None:
            dx, dy = direction(torso_angle)
            joints[root] = (hips, torso_end or (hips[0] + dx * torso_len, hips[1] + dy * torso_len))
        abs_now: dict[str, float | None] = {root: torso_angle}
        for chain, layout in zip(self.chains, self.layouts, strict=True):
            picked, chain_cost = self._solve_chain(chain, layout, boxes, by_colour, abs_now, joints, scale)
            cost += chain_cost
            for name, (idx, angle) in picked.items():
                if idx is not None:
                    raw[name] = angle
                    assigned[name] = idx
        fresh, self._fresh = self._fresh, False
        h = Hypothesis(cost, torso_idx if use_box is not None else None, partial, raw, assigned, joints, hips,
                       scale, abs_now, torso_idx, trust, bigger, fresh, side, self._facing)
        self._facing = self.facing
        self._bodies.append(h)
        return h

    def _joint_of(self, name: str, abs_now: dict[str, float | None],
                  joints: dict[str, tuple[tuple[float, float], tuple[float, float]]], scale: float
                  ) -> tuple[float, float] | None:
        m = self.body.members[name]
        if m.father is None or m.father not in joints:
            return None
        fa = abs_now.get(m.father)
        return self._hang(name, fa, joints[m.father], scale) if fa is not None else None

    def _hang(self, name: str, father_angle: float,
              father_joints: tuple[tuple[float, float], tuple[float, float]], scale: float) -> tuple[float, float]:
        """Where member `name` joins its father, seen at `father_angle` from joint to end `father_joints`."""
        m = self.body.members[name]
        (fj, fe), (dx, dy) = father_joints, direction(father_angle)
        # along the father as it is seen, joint to end (a forearm hangs where its upper arm's fabric ends)
        k = m.fixation / max(self.body.members[m.father].length, 1e-9)
        off = m.offset * scale * self._facing
        return (fj[0] + (fe[0] - fj[0]) * k - dy * off, fj[1] + (fe[1] - fj[1]) * k + dx * off)

    def _solve_chain(self, chain: list[str], layout: tuple[dict[str, int], list[list[int]], list[list[int]]],
                     boxes: list[MarkerBox], by_colour: dict[str, list[int]],
                     abs_now: dict[str, float | None],
                     joints: dict[str, tuple[tuple[float, float], tuple[float, float]]], scale: float
                     ) -> tuple[dict[str, tuple[int | None, float | None]], float]:
        """Every assignment of blobs to the chain's members, each blob used once; the cheapest wins.

        A member's cost, angle and joints depend only on its own blob and the joint it hangs from, so each
        is worked out once per frame (`_member`). The chain's limbs are independent but for sharing blobs:
        each limb's assignments are costed on their own, then combined best-first, each blob used once.
        """
        members = self.body.members
        pos, ancestors, limbs = layout

        def hang(i: int, father_result: tuple | None) -> tuple[tuple[float, float] | None, float | None]:
            """Where chain position `i` joins its father, and the father's angle, given the father's result
            where the father is in the chain."""
            name = chain[i]
            if father_result is not None:
                _c, f_angle, f_joints, _seen = father_result
                return (self._hang(name, f_angle, f_joints, scale) if f_joints and f_angle is not None else None), f_angle
            father = members[name].father
            return self._joint_of(name, abs_now, joints, scale), (abs_now.get(father) if father else None)

        def limb_choices(limb: list[int]) -> list[tuple[float, tuple, set, tuple]]:
            """Every assignment of blobs to the limb (each blob once) worth having, with its cost and its
            members' results, cheapest first. Walked depth-first from the limb's top.

            The first assignment walked leaves the whole limb unseen: it uses no blob, so it goes with any
            other limbs' assignments, and one costing more can never win (the unseen limb, sorted before it,
            is cheaper with the same others), so it is dropped, and so is a branch of the walk already
            costing more (costs are never negative). A member with nothing hanging from it in the limb (a
            forearm) costs at most MISSING_COST unseen, whatever else is picked: an assignment giving it a
            blob that costs more can never win (leaving it unseen is cheaper and uses fewer blobs), so it is
            dropped, and a blob too far from its joint for any direction to cost less is not costed at all."""
            options = [[None, *by_colour.get(members[chain[i]].colour, [])] for i in limb]
            at = {i: k for k, i in enumerate(limb)}
            father_at = [at.get(pos.get(members[chain[i]].father, -1), -1) for i in limb]
            leaf = [not any(i in ancestors[j] for j in limb) for i in limb]
            picks: list[int | None] = [None] * len(limb)
            results: list[tuple | None] = [None] * len(limb)
            scored: list[tuple[float, tuple, set, tuple]] = []
            unseen = math.inf  # the limb's cost left unseen, once walked

            def walk(k: int, total: float) -> None:
                nonlocal unseen
                if k == len(limb):
                    if not scored:
                        unseen = total
                    scored.append((total, tuple(picks), {b for b in picks if b is not None}, tuple(results)))
                    return
                i = limb[k]
                name, is_leaf, taken = chain[i], leaf[k], picks[:k]
                joint, f_angle = hang(i, results[father_at[k]] if father_at[k] >= 0 else None)
                length = members[name].length * scale
                for b in options[k]:
                    if b is not None:
                        if b in taken or (is_leaf and joint is None):
                            continue
                        # along + off the member's line >= distance - REACH x half its length, for any
                        # direction: a blob this far from its joint costs more than `budget` (a leaf's
                        # MISSING_COST, or what the limb may still cost before its unseen one wins)
                        budget = min(MISSING_COST, unseen - total) if is_leaf else unseen - total
                        if joint is not None and math.dist(boxes[b].centroid, joint) > (budget + 0.5 * REACH) * length + 1e-6:
                            continue
                    r = self._member(name, b, boxes, joint, scale, f_angle)
                    if (is_leaf and b is not None and r[0] > MISSING_COST) or total + r[0] > unseen:
                        continue
                    picks[k], results[k] = b, r
                    walk(k + 1, total + r[0])
                picks[k] = None

            walk(0, 0.0)
            scored.sort(key=_first)
            return scored

        choices = [limb_choices(limb) for limb in limbs]
        floor = [sum(c[0][0] for c in choices[k:]) for k in range(len(choices))] + [0.0]
        best_cost, best_parts = math.inf, [c[0] for c in choices]

        def combine(k: int, cost: float, used: set, parts: list) -> None:
            nonlocal best_cost, best_parts
            if k == len(choices):
                best_cost, best_parts = cost, list(parts)
                return
            for part in choices[k]:
                c, _picks, blobs, _results = part
                if cost + c + floor[k + 1] >= best_cost:
                    break  # sorted: nothing further in this limb can do better
                if not blobs & used:
                    combine(k + 1, cost + c, used | blobs, [*parts, part])

        combine(0, 0.0, set(), [])
        chosen: list[tuple[int | None, tuple]] = [(None, ())] * len(chain)
        for limb, (_c, picks, _blobs, results) in zip(limbs, best_parts, strict=True):
            for i, b, r in zip(limb, picks, results, strict=True):
                chosen[i] = (b, r)
        best: dict[str, tuple[int | None, float | None]] = {}
        for name, (b, (_c, angle, ends, seen)) in zip(chain, chosen, strict=True):
            best[name] = (b, angle) if seen else (None, None)
            abs_now[name] = angle
            if ends is not None:
                joints[name] = ends
        return best, best_cost

    def _predict(self, name: str, father_now: float | None, commit: bool = False) -> float | None:
        """Where a member unseen since its last sighting is now (one more frame on): its angle to its
        father kept (a hidden forearm moves with its upper arm), changing as the forecast from its own
        past says (forecast.py); its own angle for the root. The forecast is made once a gap has begun
        (`commit`: the member is missing in this frame's solution). Without `commit`, a pure function of
        the state so far: the hypotheses ask the same many times a frame, so each answer is kept."""
        if not commit:
            key = (name, father_now)
            if key not in self._predicted:
                self._predicted[key] = self._predict_now(name, father_now, False)
            return self._predicted[key]
        return self._predict_now(name, father_now, True)

    def _predict_now(self, name: str, father_now: float | None, commit: bool) -> float | None:
        s = self.states[name]
        if s.angle is None or s.seen_angle is None:
            return None
        ahead = s.missing + 1
        has_father = self.body.members[name].father is not None
        if has_father and (father_now is None or s.rel is None):  # no father to hang from: fading velocity
            return wrap(s.seen_angle + s.velocity * kept_velocity(ahead))
        if s.gap_future is None:
            if not commit:  # a hypothesis while solving, not yet a gap: this frame's velocity will do
                return wrap(s.seen_angle + s.velocity) if not has_father else wrap(father_now + s.rel + s.rel_velocity)
            _rule, s.gap_future = forecast_gap(np.asarray(s.history), MAX_GAP)
        base = father_now + s.rel if has_father else s.seen_angle
        return wrap(base + float(s.gap_future[min(ahead, MAX_GAP) - 1]))

    def _finish(self, raw: dict[str, float | None], sure: dict[str, float], assigned: dict[str, int],
                joints: dict[str, tuple[tuple[float, float], tuple[float, float]]],
                hips: tuple[float, float], scale: float, dt: float) -> Solution:
        abs_out: dict[str, float | None] = {}
        conf: dict[str, float] = {}
        for name in self.body.order:
            m = self.body.members[name]
            s = self.states[name]
            seen = raw.get(name)
            if m.colour is None:  # unmarked: rigid with its father at the rest angle
                father = abs_out.get(m.father) if m.father else None
                value = wrap(father + m.angle) if father is not None else None
                abs_out[name] = value
                conf[name] = conf.get(m.father, 0.0) * 0.5 if m.father else 0.0
                continue
            father_now = None
            if m.father is not None:
                father_now = self.states[m.father].angle if self.body.members[m.father].colour else abs_out[m.father]
            if seen is not None:
                rel = wrap(seen - father_now) if father_now is not None else None
                if s.angle is not None and s.missing == 0:
                    s.velocity = 0.5 * s.velocity + 0.5 * wrap(seen - s.angle)
                    if rel is not None and s.rel is not None:
                        s.rel_velocity = 0.5 * s.rel_velocity + 0.5 * wrap(rel - s.rel)
                elif s.angle is not None:
                    s.velocity = s.rel_velocity = 0.0
                s.angle, s.seen_angle, s.rel, s.missing, s.gap_future = seen, seen, rel, 0, None
                s.conf = sure.get(name, 1.0)
                s.history.append(rel if rel is not None else (seen if m.father is None else math.nan))
            elif s.angle is not None:
                s.angle = self._predict(name, father_now, commit=True)
                s.missing += 1
                s.history.append(math.nan)
                s.conf *= 0.5
            if s.angle is None:
                abs_out[name] = None
                conf[name] = 0.0
                continue
            # the filter passes the first sample (dt == 0) through and starts from it
            abs_out[name] = self.filters[name](s.angle, dt) if self.smoothing else s.angle
            conf[name] = round(s.conf, 4)
        out_joints = self._fk_joints(abs_out, hips, scale)
        self.last_joints = out_joints
        return Solution(abs_out, conf, out_joints, hips, assigned)

    def _fk_joints(self, abs_out: dict[str, float | None], hips: tuple[float, float], scale: float
                   ) -> dict[str, tuple[tuple[float, float], tuple[float, float]]]:
        joints: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {}
        for name in self.body.order:
            a = abs_out.get(name)
            if a is None:
                continue
            joint = hips if self.body.members[name].father is None else self._joint_of(name, abs_out, joints, scale)
            if joint is None:
                continue
            dx, dy = direction(a)
            length = self.body.members[name].length * scale
            joints[name] = (joint, (joint[0] + dx * length, joint[1] + dy * length))
        return joints
