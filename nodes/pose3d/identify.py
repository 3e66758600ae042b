"""Which blob of each view is which member: chosen jointly across the views, by the body's 3-D geometry.

A view's 2-D chain tells its blobs apart from that view alone, and where the actor is seen from the side,
limbs overlap or point at a camera it takes one fabric for its twin (a red upper arm for the other side's red
forearm), a scrap for the fabric, a box's short side for the member's axis, or the member the wrong way round.
Calibrated views settle most of that. Each member gets as options every combination of its colour's blobs
across the views (each view's blob, read along one of its sides, or none), and a beam search down the chain,
a level at a time (the torso; the hips; the shoulders; the shins and forearms), scores each option given the
options its ancestors took, a blob going to one member only:

- the views must see one fabric: each blob crosses the epipolar line of the other's centre (occlusion
  shortens a fabric differently in each view and moves its centre along it, never off that line);
- the chain: the fabric's centre half its bone from its joint (the end of its father as placed; a shoulder
  or hip where its place in the torso's frame puts it), its axis through that joint in every view's plane;
  seen by one view only, the centre lies on that view's ray, half a bone from the joint, nearer or further
  (both are options: the member's children and the forecast choose);
- the motion: near the member's forecast direction and place, as far as those were sure;
- each view's 2-D chain is a prior (a bonus for the blob it chose, and its reading of the axis), not the
  answer; missing a view costs.

Arrays in, arrays out: `search` knows no messages (`view_blobs` turns a view's boxes and pose into arrays).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property, lru_cache
from itertools import accumulate, pairwise, product
from typing import NamedTuple

import numpy as np

from body.model import MARKER_SPAN, BodyModel
from body.rig import rest_direction
from cameras import Camera
from messages import BodyPose, MarkerBox, centre_key

FULL_PX = 25.0  # a fabric this long on screen fixes its plane to about a degree: full weight
SHORT_MAX = 1.8  # a box this much longer than wide or more: its short side is never its member's axis
SIDE_COST = 3.0  # for taking a box's short side as the axis, as it nears SHORT_MAX
CHAIN_SIDE = 1.0  # for taking a side other than the 2-D chain's
ALIKE = np.cos(np.radians(15.0))  # a side this close to the chain's axis is that axis
MIN_CONF_2D = 0.1  # a 2-D chain's sightings below this are no prior
MISS = 2.5  # for each view an option leaves its member unseen in
BONUS = 1.0  # for each view whose 2-D chain gave the blob to this member (times its confidence)
EPI_PX, EPI_CAP, EPI_MAX = 4.0, 9.0, 30.0  # a blob off the epipolar line of its other sighting: scale, cap, cut-off
MOTION_CAP = 1.5  # what the turn or the move from the forecast can cost at most (each)
TURN_RAD = np.radians(30.0)  # a direction's turn from the forecast that costs 1
MOVE_M = 0.12  # a fabric centre's move from the forecast that costs 1
PLANE_RAD = np.radians(5.0)  # an axis this far out of a full-weight view plane costs 1 (plus its joint's doubt)
PRIOR = 0.004  # the forecast's weight against a full-weight plane in a direction (0.1 deg per 25 deg of turn)
JOINT_M = 0.04  # how far a joint carried down the chain (an elbow) may be from where it is
ONE_M, HIDDEN_M = 0.08, 0.12  # ... the end of a father one view placed; of one placed by the forecast
ATTACH_M = 0.05, 0.2  # ... a shoulder or hip placed in the torso's frame (or its twin's, mirrored); never seen yet
CHAIN_CAP = 8.0  # what a chain that does not fit can cost at most: the father may be the one misplaced
CHAIN_UNKNOWN = 2.0  # for a blob of a member whose joint is unknown (its father never seen): what it might cost
FIXED = 0.05  # the planes' second eigenvalue from which the lines and the forecast no longer move their direction
TOP = 4  # each member's options kept in each partial body, to combine with its level's others
OPTIONS = 16  # a member's options searched: the likeliest on their own (views missed, disagreement, priors)
BEAM = 24  # partial bodies kept from one level to the next
VISIBLE_COST = 1.0  # for a placement of a member one view sees where another view would have seen its fabric ...
VISIBLE_PX = 6.0  # ... this far inside its frame and off its boxes
STRETCH_COST = 3.0  # for a reading of blobs two views see whose stretches along its axis agree worse than another's ...
STRETCH_IOU = 0.3  # ... by this much (their intersection over their union): the whole of it, in proportion below
STEEP = np.cos(np.radians(20.0))  # a view's end rays meet an axis at least this steeply: its stretch on it is known
ON_SCREEN = 0.75  # a member one view sees: the share of its tilt along the ray its length on screen says (the rest:
# the line from its joint)
_EYE = np.eye(3)
_YZX, _ZXY = np.array([1, 2, 0]), np.array([2, 0, 1])  # the components a cross product pairs
_DEG = np.radians(1.0)


@dataclass(frozen=True)
class Blobs:
    """One view's candidate fabrics: one row per way of reading a blob's axis (a box's long side, its short
    side, the 2-D chain's fabric)."""

    blob: np.ndarray  # (K,) int: which blob of the view (rows of one blob are one fabric: one member takes it)
    colour: np.ndarray  # (K,) int: index into the layout's colours
    uv: np.ndarray  # (K, 3, 2) pixels: the centre, then the axis's two ends (joint side first where a chain gave it)
    weight: np.ndarray  # (K,) how well its axis fixes its plane, 0..1
    cost: np.ndarray  # (K,) for reading the axis this way (a short side, against the chain's)
    member: np.ndarray  # (K,) int: the member the view's 2-D chain gave the blob, -1 none
    conf: np.ndarray  # (K,) that chain's confidence in it
    cover: np.ndarray | None = None  # (B, 5, 2) pixels: every box of the view (any colour), its centre and its
    # sides' middles (across its width, then its height): where a fabric behind it is hidden (None: not known)


@dataclass(frozen=True)
class Layout:
    """The body's marked members (every father before its children), as arrays, and the order the search places
    them in: the hips before the shoulders, as the legs, seen best, tell how the body has turned."""

    names: list[str]
    colours: list[str]
    colour: np.ndarray  # (M,) int
    father: np.ndarray  # (M,) int, -1: the root, or a father without a marker
    share: np.ndarray  # (M,) where a root child hangs on the root's axis (root lengths from its centre); NaN else
    twin: np.ndarray  # (M,) int: its twin on the other side (the other shoulder's upper arm), -1 none
    lateral: np.ndarray  # (M,) a root child with a twin: +1 on the side the root frame's side axis points to, -1
    rest: np.ndarray  # (M, 3) the rest pose's direction: which way a member points before anything is known
    levels: list[list[int]]  # the members placed together: the root; its children, hung alike (the hips, then the
    # shoulders); their children; ...

    @classmethod
    def of(cls, body: BodyModel) -> Layout:
        names: list[str] = []

        def visit(name: str) -> None:
            if body.members[name].colour:
                names.append(name)
            for c in sorted(body.children(name), key=lambda c: body.members[c].fixation):
                visit(c)

        visit(body.root)
        twins = body_twins(body)
        index = {n: i for i, n in enumerate(names)}
        colours = sorted({body.members[n].colour or "" for n in names})
        rest: dict[str, float] = {}
        for n in body.order:
            rest[n] = body.members[n].angle + rest.get(body.members[n].father or "", 0.0)
        m = [body.members[n] for n in names]
        share = [x.fixation / body.members[body.root].length - 0.5 if x.father == body.root and body.root in index
                 else np.nan for x in m]
        return cls(names, colours, np.array([colours.index(x.colour or "") for x in m], dtype=int),
                   np.array([index.get(x.father or "", -1) for x in m], dtype=int), np.array(share),
                   np.array([index.get(twins.get(n, ""), -1) for n in names], dtype=int),
                   np.array([np.sign(x.offset) if n in twins and np.isfinite(s) else 0.0
                             for n, x, s in zip(names, m, share, strict=True)]),
                   np.stack([rest_direction(rest[n]) for n in names]).reshape(-1, 3), _levels(body, names))

    @cached_property
    def hangs(self) -> list[_Hang]:
        """Each level's members as `search` hangs them: what no frame changes, worked out once."""
        out = []
        for k, group in enumerate(self.levels):
            ms = np.asarray(group, dtype=int)
            fs = self.father[ms]
            share = self.share[ms]
            colours = self.colour[ms].tolist()
            later = [m for g in self.levels[k + 1:] for m in g]
            out.append(_Hang(ms, fs, fs >= 0, np.nonzero((fs >= 0) & np.isfinite(share))[0],
                             np.where(np.isfinite(share), share, 0.5), len(set(colours)) == len(colours),
                             bool(set(colours) & set(self.colour[later].tolist())),
                             bool(np.isfinite(self.share[later]).any()), not later))
        return out


class _Hang(NamedTuple):
    """A level's members (`Layout.levels`) and how each hangs."""

    members: np.ndarray  # (G,) int
    fathers: np.ndarray  # (G,) int, -1: none placed (the root)
    hung: np.ndarray  # (G,) bool: it has a father
    rooted: np.ndarray  # (G',) int: which of them are root children (placed in the root's frame)
    along: np.ndarray  # (G,) where on the father its joint is, in father lengths from its centre (0.5: its end)
    apart: bool  # no two of them share a colour: no blob can be given to two of them
    shared: bool  # a later level's member has one of their colours: the blobs they took are taken
    turns: bool  # a later level has root children: how these turned the body is wanted
    last: bool  # the last level: only the best body is wanted of it


def _levels(body: BodyModel, names: list[str]) -> list[list[int]]:
    """The root; its children hung at one place on it, place by place from its base; then each generation."""
    depth: dict[str, int] = {}
    for n in body.order:
        depth[n] = depth[body.members[n].father] + 1 if body.members[n].father else 0
    hung = sorted({body.members[n].fixation for n in names if depth[n] == 1})
    level = {n: 0 if depth[n] == 0 else 1 + hung.index(body.members[n].fixation) if depth[n] == 1 else
             len(hung) + depth[n] - 1 for n in names}
    return [[i for i, n in enumerate(names) if level[n] == k] for k in sorted(set(level.values()))]


def body_twins(body: BodyModel) -> dict[str, str]:
    """Each member's twin on the other side of the body (the other shoulder's upper arm, its forearm): hung
    alike from its father's twin (or the same father, on the other side), as long."""
    out: dict[str, str] = {}
    for n in body.order:
        m = body.members[n]
        for k, o in body.members.items():
            if k != n and m.father and o.father in (m.father, out.get(m.father)) and o.length == m.length and \
                    o.fixation == m.fixation and o.offset == -m.offset and (o.father != m.father or m.offset):
                out[n] = k
    return out


@dataclass
class Found:
    """The body `search` chose: per marked member."""

    pick: np.ndarray  # (M, V) int: the blob (`Blobs.blob`: the box) each view gives it, -1 none
    centre: np.ndarray  # (M, 3) its fabric's centre (NaN: unknown)
    direction: np.ndarray  # (M, 3) unit, joint to free end (NaN: unknown)
    joint: np.ndarray  # (M, 3) where it hangs, as the search placed it (NaN: the root, or unknown)
    cost: np.ndarray  # (M,) its option's cost beyond the views it misses and the priors: how well it fits
    ends: np.ndarray  # (M, V, 2, 3) the world rays through the ends of each view's blob's axis (NaN: none)
    guessed: np.ndarray  # (M,) bool: two views see it, hung from a lost father's joint (`_joints`): no chain checks it
    loose: np.ndarray  # (M,) bool: ... and its planes leave its axis free (the forecast, held since, turned it)


def unit(v: np.ndarray) -> np.ndarray:
    """NaN for a zero vector: under `search`'s np.errstate (its own, three microseconds a call, was not free)."""
    return v / np.sqrt((v * v).sum(-1, keepdims=True))


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of 3-vectors without its axis plumbing (which cost a third of a search, called as often as here),
    the components gathered at once (on strided component views each product cost three times as much)."""
    return a.take(_YZX, axis=-1) * b.take(_ZXY, axis=-1) - a.take(_ZXY, axis=-1) * b.take(_YZX, axis=-1)


def _empty_blobs() -> Blobs:
    z = np.zeros(0)
    return Blobs(z.astype(int), z.astype(int), np.zeros((0, 3, 2)), z, z, z.astype(int), z)


def view_blobs(layout: Layout, pose: BodyPose | None, boxes: Sequence[MarkerBox] | None) -> Blobs:
    """A view's candidates: its boxes (`/NAME/markers`) where it has them, else its 2-D chain's fabrics. A box's
    sides are straight fabric edges, true to a degree, but which of them is the member's axis is what a chain
    gets wrong on a short or wide blob (a limb end-on, the torso square to the camera): each box gives its
    long side, its short side unless it is clearly long (a short side costs more the longer the box) and the
    chain's fabric where the chain used that box (its own axis: free, the sides then cost `CHAIN_SIDE`)."""
    index = {n: i for i, n in enumerate(layout.names)}
    fabrics: dict[tuple[float, float], tuple[int, float, tuple[tuple[float, float], tuple[float, float]]]] = {}
    for mp in pose.members if pose is not None else ():
        if mp.fabric is not None and mp.name in index and mp.conf >= MIN_CONF_2D:
            (x0, y0), (x1, y1) = mp.fabric
            fabrics[centre_key(0.5 * (x0 + x1), 0.5 * (y0 + y1))] = (index[mp.name], mp.conf, mp.fabric)
    if boxes is None:
        if not fabrics:
            return _empty_blobs()
        m, q, f = (np.array(x) for x in zip(*fabrics.values(), strict=True))
        length = np.linalg.norm(f[:, 1] - f[:, 0], axis=-1)
        return Blobs(np.arange(len(m)), layout.colour[m], np.concatenate([f.mean(1, keepdims=True), f], axis=1),
                     np.minimum(1.0, length / FULL_PX) ** 2 * (0.3 + 0.7 * q), np.zeros(len(m)), m, q)
    colour_ix = {c: i for i, c in enumerate(layout.colours)}
    a = np.radians([b.angle_deg for b in boxes])  # minAreaRect: its width runs along angle_deg
    cos, sin = np.cos(a).tolist(), np.sin(a).tolist()
    # plain floats from here: numpy calls on 2-vectors, a dozen a box, were most of this function's time
    cover = np.array([_cover(b, ca, sa) for b, ca, sa in zip(boxes, cos, sin, strict=True)]).reshape(-1, 5, 2)
    kept = [(k, colour_ix[b.colour], b, ca, sa) for (k, b), ca, sa in zip(enumerate(boxes), cos, sin, strict=True)
            if b.colour in colour_ix]
    rows: list[tuple[int, int, float, float, float, float, float, float, int, float]] = []
    for k, c, b, ca, sa in kept:
        got = fabrics.get(centre_key(*b.center))
        m, q = (got[0], got[1]) if got is not None else (-1, 0.0)
        sides = [((ca, sa), b.size[0]), ((-sa, ca), b.size[1])]
        if sides[1][1] > sides[0][1]:
            sides.reverse()
        elong = sides[0][1] / max(sides[1][1], 1e-6)
        axes = [(sides[0][0], sides[0][1], 0.0)]
        if elong < SHORT_MAX:
            axes.append((sides[1][0], sides[1][1], SIDE_COST * (elong - 1) / (SHORT_MAX - 1)))
        if got is not None:
            (x0, y0), (x1, y1) = got[2]
            dx, dy = x1 - x0, y1 - y0
            n = math.sqrt(dx * dx + dy * dy)
            chain = (dx / max(n, 1e-9), dy / max(n, 1e-9))
            axes = [(chain, n, 0.0)] + [(u, s, x + CHAIN_SIDE) for u, s, x in axes
                                        if abs(u[0] * chain[0] + u[1] * chain[1]) < ALIKE]
        for (ux, uy), length, cost in axes:
            h = 0.5 * length
            rows.append((k, c, *b.center, h * ux, h * uy, min(1.0, length / FULL_PX) ** 2, cost, m, q))
    if not rows:
        return replace(_empty_blobs(), cover=cover)
    table = np.array(rows)  # one array, its columns sliced: cheaper than one array a field
    ints = table[:, [0, 1, 8]].astype(int)
    centre, half = table[:, 2:4], table[:, 4:6]
    return Blobs(ints[:, 0], ints[:, 1], np.stack([centre, centre - half, centre + half], axis=1), table[:, 6],
                 table[:, 7], ints[:, 2], table[:, 9], cover)


def _cover(box: MarkerBox, ca: float, sa: float) -> tuple[tuple[float, float], ...]:
    """`Blobs.cover`'s row of a box whose angle has cosine `ca` and sine `sa` (minAreaRect's width along it)."""
    (x, y), (w, h) = box.center, box.size
    ax, ay, bx, by = 0.5 * w * ca, 0.5 * w * sa, -0.5 * h * sa, 0.5 * h * ca
    return (x, y), (x - ax, y - ay), (x + ax, y + ay), (x - bx, y - by), (x + bx, y + by)


# the columns of a view's packed rows (`_View.floats`): one gather per view gives an option all its measures
_XY, _RAYS, _NORMAL = slice(0, 6), slice(6, 15), slice(15, 18)
_WEIGHT, _COST, _CONF = 18, 19, 20


@dataclass
class _View:
    """A view's blobs as rays: what the search measures with (one undistortion per view and frame), packed in
    rows that an option gathers at once (tiny numpy calls per field and view were most of a search's time)."""

    blobs: Blobs
    rays: np.ndarray  # (K, 3, 3) world unit rays of the ideal normalised centre and axis ends
    floats: np.ndarray  # (K + 1, 21): xy (3, 2), rays (3, 3), the unit normal of the axis's plane with the camera
    # centre (3), the plane's weight (0 where the axis is a point), the reading's cost, its 2-D chain's conf; the
    # last row is what an option the view does not see gets: row 0's measures (no weight, cost or conf)
    ints: np.ndarray  # (K + 1, 2): the blob in the search's flat numbering, its 2-D chain's member; last: none
    regions: np.ndarray | None  # (5, B, 4) `Blobs.cover` as `_lookouts`' rows: where a point is on each box


def _views(cameras: Sequence[Camera], blobs: Sequence[Blobs]) -> tuple[list[_View], int]:
    """Each view's rows, and the number of blobs of all views (the flat numbering's "none")."""
    measured, offset = [], 0
    for cam, b in zip(cameras, blobs, strict=True):
        K = len(b.blob)
        # the lens undone once a view, for the blobs' points and its boxes' (centres and sides' middles) alike
        flat = cam.normalise(b.uv.reshape(-1, 2) if b.cover is None else
                             np.concatenate([b.uv.reshape(-1, 2), b.cover.reshape(-1, 2)]))
        xy = flat[:3 * K].reshape(K, 3, 2)
        rays = cam.rays_normalised(xy)
        n = cross3(rays[:, 1], rays[:, 2])
        size = np.sqrt((n * n).sum(-1))
        rows = np.zeros((K + 1, _CONF + 1))  # filled in place: cheaper than concatenating the pieces
        rows[:K, _XY], rows[:K, _RAYS] = xy.reshape(K, 6), rays.reshape(K, 9)
        rows[:K, _NORMAL] = n / np.maximum(size, 1e-12)[:, None]
        rows[:K, _WEIGHT], rows[:K, _COST], rows[:K, _CONF] = np.where(size > 1e-9, b.weight, 0.0), b.cost, b.conf
        if K:
            rows[K, :_WEIGHT] = rows[0, :_WEIGHT]
        regions = None if b.cover is None else _box_rows(flat[3 * K:].reshape(-1, 5, 2), VISIBLE_PX / cam.K[0, 0])
        measured.append((b, rays, rows, offset, regions))
        offset += int(b.blob.max()) + 1 if K else 0
    out = []
    for b, rays, rows, first, regions in measured:
        ints = np.empty((len(rows), 2), dtype=int)
        ints[:-1, 0], ints[:-1, 1], ints[-1] = b.blob + first, b.member, (offset, -1)
        out.append(_View(b, rays, rows, ints, regions))
    return out, offset


_SIDES, _SIGNS = [0, 0, 1, 1], np.array([-1.0, 1.0, -1.0, 1.0])  # a box's rows: z - L, z + L, alike with its other side


def _box_rows(c: np.ndarray, slack: float) -> np.ndarray:
    """(5, B, 4): `_lookouts`' rows of boxes given by their centres and sides' middles `c` (B, 5, 2) (`Blobs.cover`,
    ideal normalised), `slack` out: a point (x, y, z) in the camera is on one where z >= 0 and |L| <= z,
    L = (x - cx z) ax + (y - cy z) ay ((ax, ay): a side's half over its length squared, 1 at its edge), and alike
    with its other side."""
    half = 0.5 * (c[:, 2::2] - c[:, 1::2])  # (B, 2 sides, 2)
    size = np.sqrt((half * half).sum(-1, keepdims=True))
    a = (half / (size * (size + slack))).take(_SIDES, axis=1) * _SIGNS[:, None]  # (B, 4, 2)
    out = np.zeros((5, len(c), 4))
    out[0, :, 2] = 1.0
    out[1:, :, :2] = a.transpose(1, 0, 2)
    out[1:, :, 2] = 1.0 - (a * c[:, :1]).sum(-1).T
    return out


@lru_cache(maxsize=16)
def _rig(cameras: tuple[Camera, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cameras' R (V, 3, 3), t (V, 3) and what each sees, (V, 5, 4): `_lookouts`' rows of its image (its
    extent in ideal normalised coordinates at its edges' middles, `VISIBLE_PX` in: x0, y0, x1, y1)."""
    frames = []
    for cam in cameras:
        w, h, m = cam.width, cam.height, VISIBLE_PX
        n = cam.normalise(np.array([[m, 0.5 * h], [w - m, 0.5 * h], [0.5 * w, m], [0.5 * w, h - m]]))
        x0, y0, x1, y1 = n[0, 0], n[2, 1], n[1, 0], n[3, 1]
        frames.append([[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, -x0, 0.0], [0.0, 1.0, -y0, 0.0], [-1.0, 0.0, x1, 0.0],
                       [0.0, -1.0, y1, 0.0]])
    return np.stack([c.R for c in cameras]), np.stack([c.t for c in cameras]), np.array(frames)


class _Lookout(NamedTuple):
    """For each option one view sees, the stretches of its ray (metres from that view's camera) that each other
    view (O, V-1: view `view + k`, k = 1 .. V-1) sees in its frame, and those behind each of its boxes: worked out
    once a frame and blob (a ray's points fall on a line in another image, so each stretch is where a few linear
    inequalities hold); what a placement costs, level by level, is then two comparisons a stretch."""

    asked: np.ndarray  # (O, V-1) bool: the option is seen by one view and this other view's boxes are known
    lo: np.ndarray  # (O, V-1, 1 + B) from: the stretch in its frame (in front of it), then those behind its boxes
    hi: np.ndarray  # (O, V-1, 1 + B) to (from > to: none, as for a padded box)


def _lookouts(cameras: Sequence[Camera], views: Sequence[_View], opt: _Options, once: np.ndarray) -> _Lookout:
    """`_Lookout` of the options (`once`: seen by one view alone; the others are never asked), from the stretches
    of each view's blobs' rays (the options of one blob, several members' and nearer or further, share its ray)."""
    V = len(views)
    R, t, frame = _rig(tuple(cameras))
    # each view's frame, then its boxes (padded to the most a view has with boxes nowhere: -1 >= 0): (V, 5, 1 + B, 4)
    C = np.zeros((V, 5, 1 + max([0] + [v.regions.shape[1] for v in views if v.regions is not None]), 4))
    C[:, :, 0], C[:, 0, 1:, 3] = frame, -1.0
    for k, v in enumerate(views):
        if v.regions is not None:
            C[k, :, 1:1 + v.regions.shape[1]] = v.regions
    # the rows in world coordinates: a (R X + t) + d = (a R) X + (a t + d)
    W, w = C[..., :3] @ R[:, None], (C[..., :3] @ t[:, None, :, None])[..., 0] + C[..., 3]
    rays = np.zeros((V, max([1] + [len(v.rays) for v in views]), 3))  # each view's blobs' rays (padded)
    for k, v in enumerate(views):
        rays[k, :len(v.rays)] = v.rays[:, 0]
    other = (np.arange(V)[:, None] + np.arange(1, V)) % V  # (V, V-1)
    Wo, wo = W.take(other, axis=0), w.take(other, axis=0)  # (V, V-1, 5, 1 + B, 3), (V, V-1, 5, 1 + B)
    p = (np.einsum("vwjbi,vi->vwjb", Wo, np.stack([c.centre for c in cameras])) + wo)[:, None]
    q = np.einsum("vwjbi,vki->vkwjb", Wo, rays)  # along each ray, p + q t >= 0: (V, K, V-1, 5, 1 + B)
    at = -p / q
    lo = np.where(((q == 0) & (p < 0)).any(axis=3), np.inf, np.where(q > 0, at, -np.inf).max(axis=3))
    hi = np.where(q < 0, at, np.inf).min(axis=3)
    view, row = np.maximum(opt.view, 0), opt.pick[np.arange(len(once)), opt.view]
    boxed = np.array([v.regions is not None for v in views])
    asked = once[:, None] & boxed.take((opt.view[:, None] + np.arange(1, V)) % V)
    lo, hi = lo[view, row], hi[view, row]  # (O, V-1, 1 + B)
    lo[:, :, 0] = np.where(asked, lo[:, :, 0], np.inf)  # not asked: that view sees it nowhere
    return _Lookout(asked, lo, hi)


def _missed(look: _Lookout, depth: np.ndarray) -> np.ndarray:
    """(U, O): for each option one view sees, placed `depth` (U, O) metres along its ray (NaN: nowhere),
    `VISIBLE_COST` per other view that would have seen its fabric there, in its frame and on none of its boxes
    (views whose boxes are not known are not asked): of its two placements on the ray, the one hidden from the
    other camera."""
    t = depth[..., None, None]
    on = (t >= look.lo) & (t <= look.hi)  # (U, O, V-1, 1 + B)
    return VISIBLE_COST * (on[..., 0] & ~on[..., 1:].any(-1)).sum(-1)


def _meet(origin: np.ndarray, ray: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """(O, 3): the point nearest the seen rays ((V, 3) origins, (O, V, 3) unit rays, (O, V) seen) in least
    squares, where two or more are seen (else NaN): a 3x3 solve per option, cheaper than a DLT's SVD."""
    P = np.where(seen[..., None, None], _EYE - ray[..., :, None] * ray[..., None, :], 0.0)  # (O, V, 3, 3)
    A, b = P.sum(axis=1), np.einsum("ovij,vj->oi", P, origin)
    two = seen.sum(axis=1) >= 2
    A[~two] = _EYE
    return np.where(two[:, None], np.linalg.solve(A, b[..., None])[..., 0], np.nan)


@lru_cache(maxsize=64)
def _essential(a: Camera, b: Camera) -> np.ndarray:
    """E with x_b^T E x_a = 0 for one world point's ideal normalised images x_a, x_b (homogeneous)."""
    R = b.R @ a.R.T
    t = b.t - R @ a.t
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ R


def _off_line(E: np.ndarray, centre: np.ndarray, seg: np.ndarray, f: np.ndarray) -> np.ndarray:
    """How far (pixels of focal length `f` (P,)) blob segments (P, O, 2 ends, 2) pass from the epipolar lines
    (`E` (P, 3, 3): each pair of views') of other views' blob centres (P, O, 2): 0 where a segment crosses its
    line. All pairs of views in one batch."""
    line = np.matmul(centre, E[:, :, :2].transpose(0, 2, 1)) + E[:, None, :, 2]  # (P, O, 3)
    line = line / np.maximum(np.sqrt(line[..., :1] ** 2 + line[..., 1:2] ** 2), 1e-12)
    ends = np.einsum("...ei,...i->...e", seg, line[..., :2]) + line[..., 2:3]  # signed, both ends
    return f[:, None] * np.where(ends[..., 0] * ends[..., 1] <= 0, 0.0, np.abs(ends).min(axis=-1))


class _Options(NamedTuple):
    """Combinations of one colour's blobs across the views (each view's row, or none); one seen once is there
    twice, its fabric nearer and further along its ray."""

    pick: np.ndarray  # (O, V) int: the row of each view's `Blobs`, -1 none
    flat: np.ndarray  # (O, V) int: the blob in the search's flat numbering (the last number: none)
    n: np.ndarray  # (O,) views seen in
    centre: np.ndarray  # (O, 3) triangulated where seen twice or more, else NaN
    base: np.ndarray  # (O,) views missed, the views' disagreement, the readings' costs (inf: not one fabric)
    planes: np.ndarray  # (O, 3, 3) sum of weight n n^T: the planes' part of the direction's eigenproblem
    axis: np.ndarray  # (O, 3) the planes' own direction where they fix it (two planes well apart), else NaN
    origin: np.ndarray  # (O, 3) the camera of an option seen once
    ray: np.ndarray  # (O, 3) ... and its centre's ray
    depth: np.ndarray  # (O,) seen once: the nearer (-1) or further (1) of the two points half a bone away
    member: np.ndarray  # (O, V) the member each view's 2-D chain gave its blob (-1: none, or unseen)
    conf: np.ndarray  # (O, V) ... and that chain's confidence
    chord: np.ndarray  # (O, V, 3) each view's blob axis, joint side to free end where a chain gave it, as rays
    view: np.ndarray  # (O,) int: the view that sees it (the first, if several; -1 none)
    spread: np.ndarray  # (O,) seen once: the angle (rad) between the rays through its fabric's two ends, else NaN
    ends: np.ndarray  # (O, V, 2, 3) each view's unit rays through its blob's axis's two ends (unseen: its row 0's)


def _combinations(views: list[_View], colours: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Every combination of each colour's rows across the views (pick (O, V), -1: unseen; the first view's row
    varying slowest), one seen once twice (depth (O,): -1 nearer, 1 further, 0 seen twice or more or never),
    colour after colour (each one's grid, then its ones seen once again), and which of them are each colour's.
    In plain Python: a few hundred small tuples, where numpy's calls cost more than the work."""
    rows: list[list[list[int]]] = [[[-1] for _ in range(colours)] for _ in views]
    for v, view in enumerate(views):
        for i, c in enumerate(view.blobs.colour.tolist()):
            rows[v][c].append(i)
    picks: list[tuple[int, ...]] = []
    depths: list[int] = []
    spans = []
    for c in range(colours):
        grid = list(product(*(r[c] for r in rows)))
        seen = [len(g) - g.count(-1) for g in grid]
        once = [g for g, n in zip(grid, seen, strict=True) if n == 1]
        spans.append(np.arange(len(picks), len(picks) + len(grid) + len(once)))
        picks += grid + once
        depths += [-1 if n == 1 else 0 for n in seen] + [1] * len(once)
    return np.array(picks, dtype=int).reshape(-1, len(views)), np.array(depths, dtype=int), spans


def _options(cameras: Sequence[Camera], views: list[_View], layout: Layout, order: Sequence[int]
             ) -> tuple[_Options, list[int]]:
    """Each member's options (`order`: the members, level by level), one after the other, and how many each
    has: its colour's combinations, at most `OPTIONS` of them, the likeliest on their own (views missed,
    disagreement, priors; the one seen nowhere always among them). Which those are no partial body changes, so
    they are chosen, and only they measured (triangulated, their planes solved), once a frame, in one batch."""
    V, M = len(views), len(layout.names)
    pick, depth, of_colour = _combinations(views, len(layout.colours))
    seen = pick >= 0
    n = seen.sum(axis=1)
    rows = np.stack([v.floats.take(pick[:, i], axis=0) for i, v in enumerate(views)], axis=1)  # (O, V, 21)
    ints = np.stack([v.ints.take(pick[:, i], axis=0) for i, v in enumerate(views)], axis=1)  # (O, V, 2)
    xy = rows[..., _XY].reshape(*pick.shape, 3, 2)
    pairs = [(a, b) for a in range(V) for b in range(V) if a != b]
    ia, ib = [a for a, _ in pairs], [b for _, b in pairs]
    d = _off_line(np.stack([_essential(cameras[a], cameras[b]) for a, b in pairs]), xy[:, ia, 0].transpose(1, 0, 2),
                  xy[:, ib, 1:].transpose(1, 0, 2, 3), np.array([cameras[b].K[0, 0] for b in ib]))
    off = np.where((seen[:, ia] & seen[:, ib]).T, d, 0.0).sum(axis=0)  # pair by pair, in order
    base = MISS * (V - n) + np.minimum((off / EPI_PX) ** 2, EPI_CAP) + rows[..., _COST].sum(axis=1)
    base = np.where(off > EPI_MAX, np.inf, base)
    member, conf = ints[..., 1], rows[..., _CONF]
    colour = layout.colour.tolist()
    ranked = None
    chosen = []
    for m in order:
        idx = of_colour[colour[m]]
        if len(idx) > OPTIONS:
            if ranked is None:  # (M, O) each option's cost on its own, were it each member's
                conf_of = np.where(member[:, :, None] == np.arange(M), conf[:, :, None], 0.0).sum(axis=1)
                ranked = np.ascontiguousarray(np.where((n == 0)[:, None], -np.inf, base[:, None] - BONUS * conf_of).T)
            idx = idx.take(np.argpartition(ranked[m].take(idx), OPTIONS)[:OPTIONS])
        chosen.append(idx)
    k = np.concatenate(chosen)
    seen, rows, n = seen.take(k, axis=0), rows.take(k, axis=0), n.take(k)
    rays = rows[..., _RAYS].reshape(len(k), V, 3, 3)
    one = n == 1
    first = np.argmax(seen, axis=1)
    origins = np.stack([c.centre for c in cameras])
    # triangulated where two views or more see them (their planes' own direction: `_prior`)
    two = np.nonzero(n >= 2)[0]
    centre = np.full((len(k), 3), np.nan)
    planes = np.einsum("ov,ovi,ovj->oij", rows[..., _WEIGHT], rows[..., _NORMAL], rows[..., _NORMAL])
    if len(two):
        centre[two] = _meet(origins, rays[:, :, 0].take(two, axis=0), seen.take(two, axis=0))
    ints = ints.take(k, axis=0)
    chord = rays[:, :, 2] - rays[:, :, 1]
    mine = chord[np.arange(len(k)), first]
    return _Options(pick.take(k, axis=0), ints[..., 0], n, centre, base.take(k), planes, np.full((len(k), 3), np.nan),
                    np.where(one[:, None], origins.take(first, axis=0), np.nan),
                    np.where(one[:, None], rays[np.arange(len(k)), first, 0], np.nan), depth.take(k), ints[..., 1],
                    conf.take(k, axis=0), chord, np.where(n > 0, first, -1),
                    np.where(one, np.sqrt((mine * mine).sum(-1)), np.nan), rays[:, :, 1:]), [len(i) for i in chosen]


class _Prior(NamedTuple):
    """What an option is, whatever the partial body it is scored in (one row per option of `_options`): worked
    out once a frame, not once per level and body (numpy calls on small arrays were a search's whole cost)."""

    slot: np.ndarray  # (O,) its member's place in its level
    mine: np.ndarray  # (O, V) the confidence of each view whose 2-D chain gave its blob to this member, else 0
    alone: np.ndarray  # (O,) its cost on its own: `base` less those chains' bonus
    h: np.ndarray  # (O,) half its member's bone
    hh: np.ndarray  # (O,) ... squared
    h15: np.ndarray  # (O,) ... times 0.15: the chain's tolerance of the centre's distance, before the joint's doubt
    reach: np.ndarray  # (O,) ... at least 1 mm: what the joint's doubt is an angle of
    f: np.ndarray  # (O, 3) the member's forecast direction (NaN: none)
    f0: np.ndarray  # (O, 3) ... 0 where none
    ref: np.ndarray  # (O, 3) ... the rest pose's where none
    pull: np.ndarray  # (O, 3, 3) ... its faint pull on a direction (`_pull`)
    bare: np.ndarray  # (O, 3) a free member's direction from its planes and that pull (NaN for the others)
    g0: np.ndarray  # (O, 3) its fabric's forecast centre, 0 where none
    has_f: np.ndarray  # (O,) bool
    has_g: np.ndarray  # (O,) bool
    free: np.ndarray  # (O,) bool: its member hangs from nothing placed (the root): its turn is its planes' own
    loose: np.ndarray  # (O,) ... that turn (0 for the others)
    unknown: np.ndarray  # (O,) what its chain costs where its joint is unknown (0 for a free member)
    seen: np.ndarray  # (O,) bool: a view sees it
    unseen: np.ndarray  # (O,) bool: none does
    once: np.ndarray  # (O,) bool: one view does: its centre is on that view's ray
    nearer: np.ndarray  # (O,) bool: ... the nearer of the two points half a bone from its joint
    depth: np.ndarray  # (O,) ... -1 the nearer, 1 the further (`_Options.depth`, as floats)
    near: np.ndarray  # (O,) ... without a joint, how far along its ray it passes nearest its forecast centre (NaN:
    # no forecast, or the further)
    fixed: np.ndarray  # (O, 3) its centre where no joint moves it: triangulated; where unseen, the forecast
    trust0: np.ndarray  # (O,) how much its member holds to its forecast direction
    trust1: np.ndarray  # (O,) ... and place
    doubt: np.ndarray  # (O,) how far off its free end may be: what its children's joints inherit
    span: np.ndarray  # (O,) its fabric's length (the marker's share of its bone)


def _prior(layout: Layout, opt: _Options, sizes: Sequence[int], order: Sequence[int], lengths: np.ndarray,
           forecast: np.ndarray, centre: np.ndarray, trust: np.ndarray, origins: np.ndarray) -> tuple[_Options, _Prior]:
    """The options with their planes' own axes, and what each option is whatever the partial body (`origins`
    (V, 3): the cameras' centres)."""
    mem = np.repeat(np.asarray(order, dtype=int), sizes)
    mine = np.where(opt.member == mem[:, None], opt.conf, 0.0)
    h, f, g, free = 0.5 * lengths[mem], forecast[mem], centre[mem], layout.father[mem] < 0
    has_f, has_g = np.isfinite(f[:, 0]), np.isfinite(g[:, 0])
    ref = np.where(has_f[:, None], f, layout.rest[mem])
    pull = _pull(f, np.full(len(mem), PRIOR))
    n, nearer = opt.n, opt.depth < 0
    # one batch of eigenproblems: the options' own axes where two views or more see them (the planes of one view
    # fix no direction: their second eigenvalue is 0, to rounding); for the root, its unsigned axis (its planes
    # and the forecast, else the rest pose: how far it turned), and its direction where its planes leave it
    # loose (with the forecast only: it hangs from no joint, whatever the partial body)
    two, at = (n >= 2).nonzero()[0], free.nonzero()[0]
    axis, loose, bare = np.full((len(mem), 3), np.nan), np.zeros(len(mem)), np.full((len(mem), 3), np.nan)
    planes = opt.planes.take(at, axis=0)
    A = np.concatenate([opt.planes.take(two, axis=0), planes + _pull(ref.take(at, axis=0), np.full(len(at), PRIOR)),
                        (planes + 0.0) + pull.take(at, axis=0)])
    if len(A):
        lam, vec = np.linalg.eigh(A)
        axis[two] = np.where((lam[:len(two), 1] > FIXED)[:, None], vec[:len(two), :, 0], np.nan)
        d = np.where((A[len(two):].trace(axis1=1, axis2=2) > 1e-9)[:, None], vec[len(two):, :, 0], np.nan)
        alike = np.abs(np.where(np.isfinite(d[:len(at), 0]), np.einsum("oi,oi->o", d[:len(at)], ref[at]), 1.0))
        loose[at] = 2 * (1 - alike) * np.where(has_f[at], 1.0, 0.25)
        bare[at] = d[len(at):]
    slot = np.repeat([j for group in layout.levels for j in range(len(group))], sizes)
    alone = opt.base - BONUS * mine.sum(axis=1) + np.where(free, 0.0, _disagreeing(opt, axis, origins))
    return opt._replace(axis=axis), _Prior(
        slot, mine, alone, h, h * h, 0.15 * h, np.maximum(h, 1e-3), f,
        np.where(has_f[:, None], f, 0.0), ref, pull, bare, np.where(has_g[:, None], g, 0.0), has_f, has_g, free, loose,
        np.where(free, 0.0, CHAIN_UNKNOWN), n > 0, n == 0, n == 1, nearer, opt.depth.astype(float),
        np.where(nearer, np.einsum("oi,oi->o", g - opt.origin, opt.ray), np.nan),
        np.where((n == 0)[:, None], g, opt.centre), trust[mem, 0], trust[mem, 1],
        np.where(n >= 2, JOINT_M, np.where(n == 1, ONE_M, HIDDEN_M)), (MARKER_SPAN[1] - MARKER_SPAN[0]) * (2 * h))


def stretches(ends: np.ndarray, axis: np.ndarray, centre: np.ndarray, origins: np.ndarray,
              seen: np.ndarray | bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each view's stretch of an axis (through `centre` (N, 3) along the unit `axis` (N, 3)): (N, V) from and to,
    metres from the centre, where the rays `ends` (N, V, 2, 3) from the cameras at `origins` (V, 3) through its
    blob's two ends pass nearest it; NaN where the view is not `seen` (N, V), or its rays meet the axis too
    shallowly (`STEEP`) for where to be known. And (N,) the views' stretches' intersection over their union, NaN
    where fewer than two have one. One function for the search's readings (`_disagreeing`) and the solver's
    whole sightings (`Pose3dSolver._extents`): both judge the same geometry by the same rule. Under the caller's
    np.errstate (a shallow or unseen view divides by zero)."""
    a = np.einsum("ovei,oi->ove", ends, axis)
    rel = origins[:, None] - centre[:, None, None]  # (N, V, 1, 3)
    t = (np.einsum("ovei,oi->ove", rel, axis) - a * np.einsum("ovei,ovei->ove", rel, ends)) / (1 - a * a)
    ok = seen & (np.abs(a) <= STEEP).all(-1) & np.isfinite(t).all(-1)
    lo, hi = np.where(ok, t.min(-1), np.nan), np.where(ok, t.max(-1), np.nan)
    inter = np.where(ok, hi, np.inf).min(-1) - np.where(ok, lo, -np.inf).max(-1)
    union = np.where(ok, hi, -np.inf).max(-1) - np.where(ok, lo, np.inf).min(-1)
    return lo, hi, np.where(ok.sum(-1) >= 2, np.maximum(inter, 0.0) / np.maximum(union, 1e-9), np.nan)


def _disagreeing(opt: _Options, axis: np.ndarray, origins: np.ndarray) -> np.ndarray:
    """(O,) what an option two views see costs for its views' stretches of its axis agreeing worse than those
    of another reading of the same blobs (their boxes' other sides, the 2-D chains' axes): read right, both
    views' blob ends fall on the fabric's two ends; a box read along a wrong side puts the axis where they do
    not. The 2-D chain is the better judge alone (its reading was wrong in 8 % of the bench's blob pairs that some
    reading held; the stretches' best agreement picked wrong in 16 %), so only a clear difference counts, and
    only among one pair of blobs: a fabric partly hidden in one view shortens every reading's stretch
    there alike. Not for the root (`_prior`): counted there too, the bench's torso went to one view more often
    (`hard` coverage 64.2 against 64.6 %, plain 3.66 against 3.58 deg mean)."""
    iou = stretches(opt.ends, axis, opt.centre, origins, opt.pick >= 0)[2]
    two = np.isfinite(iou)
    iou = np.where(two, iou, -np.inf)
    group = np.unique(opt.flat, axis=0, return_inverse=True)[1].ravel()
    best = np.full(len(opt.flat), -np.inf)
    np.maximum.at(best, group, iou)
    return np.where(two, STRETCH_COST * np.minimum((best.take(group) - iou) / STRETCH_IOU, 1.0), 0.0)


def foreshortened(d: np.ndarray, ray: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(K, 3): the directions `d` (K, 3) of members one view sees, tilted along that view's `ray` (K, 3) as much
    as their fabric's length on screen says: `s` (K,) its span across the ray (its ends' rays' angle times its
    distance) over the fabric's length (from the member's: `_Prior.span`) is the sine of its tilt from the ray
    (>= 0), its side and way along the ray kept. Where its joint is a few cm off in depth (a shoulder placed in the
    torso's frame), the line from it to the fabric tilts the member by tens of degrees; its length on screen does
    not depend on where the joint is."""
    along = np.sqrt(1 - np.minimum(s, 1.0) ** 2)
    on = np.einsum("ki,ki->k", d, ray)
    along = ON_SCREEN * along + (1 - ON_SCREEN) * np.abs(on)
    return (np.sign(on) * along)[:, None] * ray + np.sqrt(1 - along * along)[:, None] * unit(d - on[:, None] * ray)


def _pull(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(K, 3, 3): weighted lines' part of a direction's eigenproblem (`_direction`): w (I - u u^T), `u` (K, 3)
    unit (NaN: no line), `w` (K,)."""
    ok = np.isfinite(u[:, 0])
    p = np.where(ok[:, None], u, 0.0)
    return np.where(ok, w, 0.0)[:, None, None] * (_EYE - p[:, :, None] * p[:, None, :])


def _direction(A: np.ndarray) -> np.ndarray:
    """(K, 3): the unit vector least inclined to weighted planes and closest to weighted lines, `A` (K, 3, 3)
    their eigenproblem (the planes' sum of w n n^T, plus the lines' `_pull`s); NaN where nothing fixes it."""
    d = np.linalg.eigh(A)[1][..., 0]
    return np.where((A.trace(axis1=1, axis2=2) > 1e-9)[:, None], d, np.nan)


def _distinct(J: np.ndarray, sj: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Each member's distinct joints in the partial bodies ((S, G, 3) and their doubts (S, G), bit for bit):
    (U, G) a body with each one (the last repeated for a member with fewer than U), (S, G) which one each body
    has; None where every body has its own. Bodies that hang a member alike score its options alike, and they
    are many (24 bodies, 3 to 11 elbows in them): a member's options are scored once per joint."""
    S, G = sj.shape
    if S <= 4:  # few bodies (the root's children's level): finding those alike costs more than it saves
        return None
    raw = np.concatenate([J, sj[..., None]], axis=-1).tobytes()
    w = 4 * J.itemsize
    keys = [raw[i:i + w] for i in range(0, len(raw), w)]  # body by body, member by member
    firsts, which = [], []
    for j in range(G):
        col = keys[j::G]
        ids = {k: i for i, k in enumerate(dict.fromkeys(col))}
        which.append([ids[k] for k in col])
        firsts.append([col.index(k) for k in ids])
    if all(len(x) == S for x in firsts):
        return None
    U = max(len(x) for x in firsts)
    return np.array([x + x[-1:] * (U - len(x)) for x in firsts]).T, np.array(which).T


@lru_cache(maxsize=256)
def _columns(counts: tuple[int, ...]) -> np.ndarray:
    """(prod(counts), len(counts)): every combination of one column of each member's, the members' columns side
    by side (the j-th member's `counts[j]` after those before it)."""
    grid = np.stack(np.meshgrid(*[np.arange(k) for k in counts], indexing="ij"), -1).reshape(-1, len(counts))
    return grid + np.cumsum([0, *counts[:-1]], dtype=int)


def search(cameras: Sequence[Camera], blobs: Sequence[Blobs], layout: Layout, lengths: np.ndarray,
           forecast: np.ndarray, centre: np.ndarray, trust: np.ndarray, local: np.ndarray, side: np.ndarray,
           lost: np.ndarray | None = None) -> Found:
    """The likeliest assignment of the views' blobs to the members. `lengths` (M,) metres; `forecast` (M, 3)
    each member's forecast direction and `centre` its fabric's forecast centre (NaN: unknown), `trust` (M, 2)
    how much to hold to each (0..1: what was sure a moment ago; a place one view gave, hardly); `local` (M, 3)
    where each root child's joint sits in the root's frame (`placed`; NaN: not known yet) and `side` (3,) the
    root frame's side axis a moment ago (NaN: unknown); `lost` (M,) bool: no view saw it a moment ago (None:
    none). The members of a level (`Layout.levels`: the hips, the shoulders, the forearms and shins) hang from
    members placed before, so they are scored together:
    each one's `TOP` likeliest options in each partial body, every combination of those. What an option is
    alone is worked out once a frame (`_prior`), and its score once per joint its member has in the partial
    bodies (`_distinct`), not once per body: the search's cost is its numpy calls, not their sizes."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return _search(cameras, blobs, layout, lengths, forecast, centre, trust, local, side,
                       np.zeros(len(layout.names), dtype=bool) if lost is None else lost)


def _search(cameras: Sequence[Camera], blobs: Sequence[Blobs], layout: Layout, lengths: np.ndarray,
            forecast: np.ndarray, centre: np.ndarray, trust: np.ndarray, local: np.ndarray, side: np.ndarray,
            lost: np.ndarray) -> Found:
    views, total = _views(cameras, blobs)
    V, M = len(views), len(layout.names)
    order = [m for group in layout.levels for m in group]
    every, sizes = _options(cameras, views, layout, order)
    every, prior = _prior(layout, every, sizes, order, lengths, forecast, centre, trust,
                          np.stack([c.centre for c in cameras]))
    look = _lookouts(cameras, views, every, prior.once)
    # where each root child's joint sits in the root's frame: its own place, or its twin's mirrored (NaN: unknown)
    known = np.isfinite(local).all(-1)
    own = np.where((known | (layout.twin < 0))[:, None], local, local.take(layout.twin, axis=0) * [1.0, -1.0, 1.0])
    # the beam: S partial bodies, each with what it made of the members so far
    cost = np.zeros(1)
    used = np.zeros((1, total + 1), dtype=bool)  # blobs taken; the last column is "none", never taken
    pick = np.full((1, M, V), -1)
    cen, dirn, joint = (np.full((1, M, 3), np.nan) for _ in range(3))
    fit, doubt = np.zeros((1, M)), np.zeros((1, M))  # each member's cost; how far off its free end may be
    guessed, loose = np.zeros((1, M), dtype=bool), np.zeros((1, M), dtype=bool)  # (`Found`)
    turned = np.zeros((1, 3))  # the root frame's side axis as the root children two views placed say (a sum)
    lo, first = 0, 0
    for group, hang in zip(layout.levels, layout.hangs, strict=True):
        G = len(group)
        counts = sizes[first:first + G]
        first, hi = first + G, lo + sum(counts)
        opt, p = _Options._make([x[lo:hi] for x in every]), _Prior._make([x[lo:hi] for x in prior])
        lk = _Lookout._make([x[lo:hi] for x in look])
        width, lo = hi - lo, hi
        who = p.slot  # each option's member, in the group
        Js, sjs, gs = _joints(hang, lengths, cen, dirn, doubt, turned, own, side, joint, lost)  # (S, G, 3), (S, G) x 2
        alike = _distinct(Js, sjs)
        if alike is None:
            J, sj, gj = Js.take(who, axis=1), sjs.take(who, axis=1), gs.take(who, axis=1)  # (U = S, O, ...)
        else:
            at = alike[0].take(who, axis=1)
            J, sj, gj = Js[at, who], sjs[at, who], gs[at, who]  # (U, O, ...)
        c, u, u0, dist, ok, fit_m, alone, along = _score(opt, p, J, sj)
        if lk.asked.any():
            alone = alone + _missed(lk, along)
        score = alone if alike is None else alone[alike[1].take(who, axis=1), np.arange(width)]
        score = np.where(used.take(opt.flat, axis=1).any(-1), np.inf, score)  # (S, O): each body's
        # each member's likeliest options in each body, and every combination of those
        top = TOP if G <= 2 else 2
        tops = [a + score[:, a:b].argsort(axis=1)[:, :top] for a, b in pairwise(accumulate(counts, initial=0))]
        combo = np.concatenate(tops, axis=1).take(_columns(tuple(t.shape[1] for t in tops)), axis=1)  # (S, C, G)
        S, C = combo.shape[:2]
        total_cost = (cost[:, None] + score.ravel().take(combo + (np.arange(S) * width)[:, None, None]).sum(-1)).ravel()
        if not hang.apart:  # two members of a level taking one blob
            ordered = np.sort(opt.flat.take(combo.reshape(S * C, G), axis=0).reshape(S * C, -1), axis=-1)
            taken = ((ordered[..., 1:] == ordered[..., :-1]) & (ordered[..., 1:] != total)).any(-1)
            total_cost = np.where(taken, np.inf, total_cost)
        keep = total_cost.argsort()[:1 if hang.last else BEAM]
        keep = keep[np.isfinite(total_cost.take(keep))]  # the options seen nowhere are always there
        s, cost = keep // C, total_cost.take(keep)
        # the kept bodies: each member's direction from its planes, its joint's line and the forecast, pointing
        # away from its joint (without one: as the 2-D chains had it, and the forecast or the rest pose)
        o = combo.reshape(S * C, G).take(keep, axis=0).ravel()  # (B G,)
        sb = s.repeat(G)
        at = (sb if alike is None else alike[1][sb, who.take(o)]) * width + o  # its row of the (U, O) arrays
        cs, Jb, seen = c.reshape(-1, 3).take(at, axis=0), J.reshape(-1, 3).take(at, axis=0), ok.ravel().take(at)
        d = opt.axis.take(o, axis=0)
        off_lost = (opt.n.take(o) >= 2) & gj.ravel().take(at)
        weak = np.isnan(d[:, 0]).nonzero()[0]
        if len(weak) and not hang.hung.any():  # hanging from nothing: from its planes and the forecast (`_prior`)
            d[weak] = p.bare.take(o.take(weak), axis=0)
        elif len(weak):  # once per distinct joint and option (the bodies share many)
            keys = at.take(weak).tolist()
            index = {k: i for i, k in enumerate(dict.fromkeys(keys))}
            aw, back = np.array(list(index)), np.array([index[k] for k in keys])
            ow = aw % width
            w_line = np.where(ok.ravel().take(aw), (_DEG * dist.ravel().take(aw) / (0.25 * sj.ravel().take(aw) + 0.005))
                              ** 2, 0.0)
            d[weak] = _direction(opt.planes.take(ow, axis=0) + _pull(u.reshape(-1, 3).take(aw, axis=0), w_line) +
                                 p.pull.take(ow, axis=0)).take(back, axis=0)
        d0 = np.where(np.isfinite(d), d, 0.0)
        vote = np.einsum("kv,kvi,ki->k", p.mine.take(o, axis=0), opt.chord.take(o, axis=0), d0)
        way = np.where(seen, np.einsum("ki,ki->k", d0, u0.reshape(-1, 3).take(at, axis=0)),
                       vote + 0.5 * np.einsum("ki,ki->k", d0, p.ref.take(o, axis=0)))
        unseen = p.unseen.take(o)
        d = np.where(unseen[:, None], p.f.take(o, axis=0), d * np.where(way < 0, -1.0, 1.0)[:, None])
        once = p.once.take(o)
        if once.any():
            ray = opt.ray.take(o, axis=0)
            far = np.einsum("ki,ki->k", cs - opt.origin.take(o, axis=0), ray)
            tilt = foreshortened(d, ray, far * opt.spread.take(o) / p.span.take(o))
            d = np.where(once[:, None] & np.isfinite(tilt), tilt, d)
        cs = np.where((unseen & ~np.isfinite(cs[:, 0]))[:, None], Jb + p.h.take(o)[:, None] * d, cs)
        pick, cen, dirn, joint, fit, doubt, guessed, loose = (
            x.take(s, axis=0) for x in (pick, cen, dirn, joint, fit, doubt, guessed, loose))
        B = len(s)
        ms = (slice(None), hang.members)
        pick[ms] = opt.pick.take(o, axis=0).reshape(B, G, V)
        cen[ms], dirn[ms], joint[ms] = cs.reshape(B, G, 3), d.reshape(B, G, 3), Jb.reshape(B, G, 3)
        fit[ms] = fit_m.ravel().take(at).reshape(B, G)
        doubt[ms] = p.doubt.take(o).reshape(B, G)
        guessed[ms] = off_lost.reshape(B, G)
        loose[ms] = (off_lost & np.isnan(opt.axis.take(o, axis=0)[:, 0])).reshape(B, G)
        used = used.take(s, axis=0)
        if hang.shared:
            used[np.arange(B)[:, None], opt.flat.take(o, axis=0).reshape(B, G * V)] = True
            used[:, total] = False
        if hang.turns:
            turned = _turned(layout, hang, lengths, local, known.tolist(), cen, dirn, opt.n.take(o).reshape(B, G),
                             turned.take(s, axis=0))
    rows, blob = pick[0], np.full((M, V), -1)
    ends_ = np.full((M, V, 2, 3), np.nan)
    for v, view in enumerate(views):
        seen = rows[:, v] >= 0
        ends_[seen, v] = view.rays[rows[seen, v], 1:]
        blob[seen, v] = view.blobs.blob[rows[seen, v]]
    return Found(blob, cen[0], dirn[0], joint[0], fit[0], ends_, guessed[0], loose[0])


def _score(opt: _Options, p: _Prior, J: np.ndarray, sj: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each option scored at each of its joints `J` (U, O, 3) (NaN: unknown), `sj` (U, O) how far off that may
    be: its fabric's centre (U, O, 3), the unit line from the joint to it (NaN where none) and that 0 where
    none (U, O, 3), its length and whether there is one (U, O), its fit (the chain and the motion), its
    whole score (U, O; inf: it cannot be) and, seen once, its centre's depth along its ray (`_centres`)."""
    known = np.isfinite(J[..., 0])
    somewhere = bool(known.any())
    c, along = _centres(opt, p, J, known if somewhere else None)
    if somewhere:
        rel = c - J
        dist = np.sqrt(np.einsum("soi,soi->so", rel, rel))
        u = rel / dist[..., None]
        ok = np.isfinite(dist)
        u0 = np.where(ok[..., None], u, 0.0)
        # the chain: the centre half a bone from the joint, the joint on the axis in every view's plane
        sigma_h = p.h15 + sj + 0.01
        tol2 = np.sin(PLANE_RAD + np.arctan(sj / p.reach)) ** 2
        plane = np.einsum("soi,oij,soj->so", u0, opt.planes, u0)
        chain = np.where(ok, np.minimum(((dist - p.h) / sigma_h) ** 2 + plane / tol2, CHAIN_CAP), 0.0)
        chain = np.where(known, chain, p.unknown) * p.seen
        # the motion: near the forecast (a member without a joint, the root, by its unsigned axis: `_prior`)
        turn = np.where(ok & p.has_f, 2 * (1 - np.einsum("soi,oi->so", u0, p.f0)), 0.0)
    else:  # no body knows where these hang (the root's level): no line from a joint, and what that costs; the
        # same numbers as above, where every joint is NaN (only fewer numpy calls)
        dist, u = np.full(known.shape, np.nan), np.full(J.shape, np.nan)
        ok, u0 = np.zeros(known.shape, dtype=bool), np.zeros(J.shape)
        chain = np.where(known, 0.0, p.unknown) * p.seen
        turn = np.zeros(known.shape)
    if p.free.any():
        turn = np.where(p.free, p.loose, turn)
    dc = c - p.g0
    move = np.where((ok | p.unseen) & p.has_g, np.einsum("soi,soi->so", dc, dc), 0.0) / MOVE_M ** 2
    fit_m = p.trust0 * np.minimum(turn / TURN_RAD ** 2, MOTION_CAP) + p.trust1 * np.minimum(move, MOTION_CAP) + chain
    return c, u, u0, dist, ok, fit_m, np.where(np.isfinite(c[..., 0]) | p.unseen, p.alone + fit_m, np.inf), along


def joint_end(centre: np.ndarray, direction: np.ndarray, length: float | np.ndarray) -> np.ndarray:
    """A member's joint from its fabric's centre (half way along it): half a bone back."""
    return centre - 0.5 * length * direction


def placed(axis: np.ndarray, side: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(..., 3): a point's offset in the world from its place `local` (along the root's axis, along its side
    axis, forward: axis x side) in the root's frame (`side` made square to `axis`). NaN where `side` is
    parallel to `axis` (the caller ignores the warning: `search` does)."""
    s = unit(side - (side * axis).sum(-1, keepdims=True) * axis)
    return local[..., :1] * axis + local[..., 1:2] * s + local[..., 2:3] * cross3(axis, s)


def side_of(off: np.ndarray, axis: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(..., 3): the root frame's side axis that puts a point at `off` (from its point on the root's axis) where
    its `local` place says: one shoulder placed tells how the body has turned about its spine."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return _side_of(off, axis, local)


def _side_of(off: np.ndarray, axis: np.ndarray, local: np.ndarray) -> np.ndarray:
    p = off - (off * axis).sum(-1, keepdims=True) * axis
    return unit(local[..., 1:2] * p - local[..., 2:3] * cross3(axis, p))


def _joints(hang: _Hang, lengths: np.ndarray, cen: np.ndarray, dirn: np.ndarray, doubt: np.ndarray,
            turned: np.ndarray, own: np.ndarray, side: np.ndarray, joint: np.ndarray, lost: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each member of a level hangs in each partial body (S, G, 3) (NaN: unknown) and how far off that may
    be (S, G): at its father's free end, or for a root child where its place in the root's frame puts it (`own`
    (M, 3): or its twin's on the other side, the shoulders being alike; NaN: not known yet), the frame turned as
    the root children two views placed in this body say (`turned`; else as a moment ago); without any of that,
    on the root's axis. A member whose father no view sees now nor saw a moment ago (`lost`) hangs from that
    father's own joint (`joint`, as placed), as far off as the father's bone (S, G bool: these): the father's
    forecast end, held since, is tens of cm off where the body turned (`hard`'s legs), and the chain from it
    outbid its fabric plainly seen in both views. Not from a father only now unseen: a body that dropped a
    father its views see would win looser chains for its children (`hard`: each shin on the other leg's thigh)."""
    S, G, fs, rooted = len(cen), len(hang.members), hang.fathers, hang.rooted
    if not hang.hung.any():
        return np.full((S, G, 3), np.nan), np.zeros((S, G)), np.zeros((S, G), dtype=bool)
    at = cen.take(fs, axis=1) + (hang.along * lengths.take(fs))[:, None] * dirn.take(fs, axis=1)
    J = np.where(hang.hung[:, None], at, np.nan)
    sj = np.where(hang.hung, doubt.take(fs, axis=1), 0.0)
    fj = joint.take(fs, axis=1)
    guess = hang.hung & (sj >= HIDDEN_M) & lost.take(fs) & np.isfinite(fj[..., 0])
    J = np.where(guess[..., None], fj, J)
    sj = np.where(guess, lengths.take(fs) + HIDDEN_M, sj)
    if len(rooted):
        s = np.where(np.einsum("si,si->s", turned, turned)[:, None] > 0.25, turned, side)
        there = at.take(rooted, axis=1) + placed(dirn.take(fs[rooted], axis=1), s[:, None],
                                                 own.take(hang.members[rooted], axis=0))
        known = np.isfinite(there[..., 0])
        J[:, rooted] = np.where(known[..., None], there, at.take(rooted, axis=1))
        sj[:, rooted] = np.where(known, ATTACH_M[0], ATTACH_M[1])
        guess[:, rooted] = False
    return J, sj, guess


def _turned(layout: Layout, hang: _Hang, lengths: np.ndarray, local: np.ndarray, known: Sequence[bool], cen: np.ndarray,
            dirn: np.ndarray, n: np.ndarray, turned: np.ndarray) -> np.ndarray:
    """`turned` (B, 3) and the votes of the level's root children whose place is `known` and that two views
    placed (`n` (B, G) views), added in the level's order: how the body has turned about its spine."""
    js = [j for j in hang.rooted.tolist() if known[hang.members[j]]]
    if not js:
        return turned
    ms = hang.members.take(js)
    rs = hang.fathers.take(js)
    off = joint_end(cen.take(ms, axis=1), dirn.take(ms, axis=1), lengths.take(ms)[:, None]) - (
        cen.take(rs, axis=1) + (layout.share.take(ms) * lengths.take(rs))[:, None] * dirn.take(rs, axis=1))
    vote = _side_of(off, dirn.take(rs, axis=1), local.take(ms, axis=0))  # (B, G', 3)
    for i, j in enumerate(js):
        turned = turned + np.where((n[:, j] >= 2)[:, None] & np.isfinite(vote[:, i]), vote[:, i], 0.0)
    return turned


def _centres(opt: _Options, p: _Prior, J: np.ndarray, known: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Each option's fabric centre at each of its joints (U, O, 3), `J` (U, O, 3) that joint (`known`: not
    NaN; None: none is), and for one seen once how far along its ray that is (U, O; NaN: nowhere; for the others
    no depth). Seen twice or more: triangulated. Once: on its ray, half a bone from the joint, nearer or further
    (which, the member's children and the forecast decide: one view cannot), or where the ray passes closest
    where it passes further than that (a member whose joint is unknown, the root: nearest the forecast). Never:
    the forecast."""
    if known is None:
        t = np.broadcast_to(p.near, J.shape[:2])
    else:
        rel = J - opt.origin  # NaN but for the options seen once
        b = np.einsum("soi,oi->so", rel, opt.ray)
        disc = p.hh - np.maximum(np.einsum("soi,soi->so", rel, rel) - b * b, 0.0)
        t = np.where(disc > 0, b + p.depth * np.sqrt(np.maximum(disc, 0.0)), np.where(p.nearer, b, np.nan))
        t = np.where(known, t, p.near)
    t = np.where(t > 0, t, np.nan)
    return np.where(p.once[:, None], opt.origin + t[..., None] * opt.ray, p.fixed), t
