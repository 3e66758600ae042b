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

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from itertools import pairwise
from typing import NamedTuple

import numpy as np

from body.model import BodyModel
from body.rig import rest_direction
from cameras import Camera
from messages import BodyPose, MarkerBox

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
_EYE = np.eye(3)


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


def _unit(v: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / np.sqrt((v * v).sum(-1, keepdims=True))


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of 3-vectors without its axis plumbing (which cost a third of a search, called as often as here)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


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
    fabrics: dict[tuple[float, float], tuple[int, float, np.ndarray]] = {}
    for mp in pose.members if pose is not None else ():
        if mp.fabric is not None and mp.name in index and mp.conf >= MIN_CONF_2D:
            f = np.array(mp.fabric)
            mid = 0.5 * (f[0] + f[1])
            fabrics[(round(float(mid[0]), 2), round(float(mid[1]), 2))] = (index[mp.name], mp.conf, f)
    if boxes is None:
        if not fabrics:
            return _empty_blobs()
        m, q, f = (np.array(x) for x in zip(*fabrics.values(), strict=True))
        length = np.linalg.norm(f[:, 1] - f[:, 0], axis=-1)
        return Blobs(np.arange(len(m)), layout.colour[m], np.concatenate([f.mean(1, keepdims=True), f], axis=1),
                     np.minimum(1.0, length / FULL_PX) ** 2 * (0.3 + 0.7 * q), np.zeros(len(m)), m, q)
    colour_ix = {c: i for i, c in enumerate(layout.colours)}
    rows: list[tuple[int, int, np.ndarray, np.ndarray, float, float, int, float]] = []
    for k, b in enumerate(boxes):
        c = colour_ix.get(b.colour)
        if c is None:
            continue
        got = fabrics.get((round(b.center[0], 2), round(b.center[1], 2)))
        m, q = (got[0], got[1]) if got is not None else (-1, 0.0)
        a = np.radians(b.angle_deg)  # minAreaRect: its width runs along angle_deg
        sides = [(np.array([np.cos(a), np.sin(a)]), b.size[0]), (np.array([-np.sin(a), np.cos(a)]), b.size[1])]
        if sides[1][1] > sides[0][1]:
            sides.reverse()
        elong = sides[0][1] / max(sides[1][1], 1e-6)
        axes = [(sides[0][0], sides[0][1], 0.0)]
        if elong < SHORT_MAX:
            axes.append((sides[1][0], sides[1][1], SIDE_COST * (elong - 1) / (SHORT_MAX - 1)))
        if got is not None:
            f = got[2]
            n = float(np.linalg.norm(f[1] - f[0]))
            chain = (f[1] - f[0]) / max(n, 1e-9)
            axes = [(chain, n, 0.0)] + [(u, s, x + CHAIN_SIDE) for u, s, x in axes if abs(u @ chain) < ALIKE]
        centre = np.array(b.center)
        for u, length, cost in axes:
            rows.append((k, c, centre, 0.5 * length * u, min(1.0, length / FULL_PX) ** 2, cost, m, q))
    if not rows:
        return _empty_blobs()
    k, c, centre, half, w, cost, m, q = (np.array(x) for x in zip(*rows, strict=True))
    return Blobs(k, c, np.stack([centre, centre - half, centre + half], axis=1), w, cost, m, q)


@dataclass
class _View:
    """A view's blobs as rays: what the search measures with (one undistortion per view and frame)."""

    blobs: Blobs
    xy: np.ndarray  # (K, 3, 2) ideal normalised centre and axis ends
    rays: np.ndarray  # (K, 3, 3) their world unit rays
    normal: np.ndarray  # (K, 3) unit normal of the blob axis's plane with the camera centre
    weight: np.ndarray  # (K,) the plane's weight (0 where the axis is a point)
    offset: int  # this view's first blob in the search's flat numbering


def _views(cameras: Sequence[Camera], blobs: Sequence[Blobs]) -> list[_View]:
    out, offset = [], 0
    for cam, b in zip(cameras, blobs, strict=True):
        xy = cam.normalise(b.uv)
        rays = cam.rays_normalised(xy)
        n = cross3(rays[:, 1], rays[:, 2])
        size = np.sqrt((n * n).sum(-1))
        out.append(_View(b, xy, rays, n / np.maximum(size, 1e-12)[:, None], np.where(size > 1e-9, b.weight, 0.0),
                         offset))
        offset += int(b.blob.max()) + 1 if len(b.blob) else 0
    return out


@lru_cache(maxsize=256)
def _grid(counts: tuple[int, ...]) -> np.ndarray:
    """(prod(counts), len(counts)): every combination of one position out of each count."""
    return np.stack(np.meshgrid(*[np.arange(k) for k in counts], indexing="ij"), -1).reshape(-1, len(counts))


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


def _off_line(E: np.ndarray, centre: np.ndarray, seg: np.ndarray, f: float) -> np.ndarray:
    """How far (pixels of focal length `f`) blob segments (..., 2 ends, 2) pass from the epipolar lines of other
    views' blob centres (..., 2): 0 where a segment crosses its line."""
    line = centre @ E[:, :2].T + E[:, 2]  # (..., 3)
    line = line / np.maximum(np.sqrt(line[..., :1] ** 2 + line[..., 1:2] ** 2), 1e-12)
    ends = np.einsum("...ei,...i->...e", seg, line[..., :2]) + line[..., 2:3]  # signed, both ends
    return f * np.where(ends[..., 0] * ends[..., 1] <= 0, 0.0, np.abs(ends).min(axis=-1))


class _Options(NamedTuple):
    """Every combination of one colour's blobs across the views (each view's row, or none); one seen once is
    there twice, its fabric nearer and further along its ray."""

    pick: np.ndarray  # (O, V) int: the row of each view's `Blobs`, -1 none
    flat: np.ndarray  # (O, V) int: the blob in the search's flat numbering (the last number: none)
    n: np.ndarray  # (O,) views seen in
    centre: np.ndarray  # (O, 3) triangulated where seen twice or more, else NaN
    base: np.ndarray  # (O,) views missed, the views' disagreement, the readings' costs (inf: not one fabric)
    normal: np.ndarray  # (O, V, 3)
    weight: np.ndarray  # (O, V), 0 where unseen
    planes: np.ndarray  # (O, 3, 3) sum of weight n n^T: the planes' part of the direction's eigenproblem
    axis: np.ndarray  # (O, 3) the planes' own direction where they fix it (two planes well apart), else NaN
    origin: np.ndarray  # (O, 3) the camera of an option seen once
    ray: np.ndarray  # (O, 3) ... and its centre's ray
    depth: np.ndarray  # (O,) seen once: the nearer (-1) or further (1) of the two points half a bone away
    member: np.ndarray  # (O, V) the member each view's 2-D chain gave its blob (-1: none, or unseen)
    conf: np.ndarray  # (O, V) ... and that chain's confidence
    chord: np.ndarray  # (O, V, 3) each view's blob axis, joint side to free end where a chain gave it, as rays


def _options(cameras: Sequence[Camera], views: list[_View], colours: Sequence[int], total: int
             ) -> tuple[_Options, dict[int, np.ndarray]]:
    """The options of every colour, measured in one batch, and which of them are each colour's."""
    V = len(views)
    picks, depths, spans = [], [], {}
    for c in colours:
        cands = [np.concatenate([[-1], np.nonzero(v.blobs.colour == c)[0]]) for v in views]
        grid = _grid(tuple(len(x) for x in cands))
        p = np.stack([x[grid[:, v]] for v, x in enumerate(cands)], axis=1)
        once = (p >= 0).sum(axis=1) == 1
        spans[c] = (sum(len(x) for x in picks), len(p) + int(once.sum()))
        picks += [p, p[once]]
        depths += [-once.astype(int), np.ones(int(once.sum()), dtype=int)]
    pick, depth = np.concatenate(picks), np.concatenate(depths)
    seen = pick >= 0
    n = seen.sum(axis=1)
    k = np.maximum(pick, 0)

    def take(a: Sequence[np.ndarray]) -> np.ndarray:  # (O, V, ...) of per-view arrays, rows picked
        return np.stack([x[k[:, v]] if len(x) else np.zeros((len(pick), *x.shape[1:])) for v, x in enumerate(a)],
                        axis=1)

    normal = take([v.normal for v in views])
    weight = np.where(seen, take([v.weight for v in views]), 0.0)
    xy = take([v.xy for v in views])  # (O, V, 3, 2)
    centre = _meet(np.stack([c.centre for c in cameras]), take([v.rays[:, 0] for v in views]), seen)
    off = np.zeros(len(pick))
    for a in range(V):
        for b in range(V):
            if a != b:
                d = _off_line(_essential(cameras[a], cameras[b]), xy[:, a, 0], xy[:, b, 1:], cameras[b].K[0, 0])
                off += np.where(seen[:, a] & seen[:, b], d, 0.0)
    base = MISS * (V - n) + np.minimum((off / EPI_PX) ** 2, EPI_CAP) + np.where(seen, take([v.blobs.cost for v in views]),
                                                                             0.0).sum(axis=1)
    base = np.where(off > EPI_MAX, np.inf, base)
    one = n == 1
    first = np.argmax(seen, axis=1)
    rays = take([v.rays[:, 0] for v in views])
    rows = np.arange(len(pick))
    origin = np.where(one[:, None], np.stack([c.centre for c in cameras])[first], np.nan)
    ray = np.where(one[:, None], rays[rows, first], np.nan)
    flat = np.where(seen, take([v.blobs.blob for v in views]) + np.array([v.offset for v in views]), total)
    member = np.where(seen, take([v.blobs.member for v in views]), -1)
    conf = np.where(seen, take([v.blobs.conf for v in views]), 0.0)
    chord = take([v.rays[:, 2] - v.rays[:, 1] for v in views])
    planes = np.einsum("ov,ovi,ovj->oij", weight, normal, normal)
    lam, vec = np.linalg.eigh(planes)
    axis = np.where((lam[:, 1] > FIXED)[:, None], vec[..., 0], np.nan)
    whole = _Options(pick, flat, n, centre, base, normal, weight, planes, axis, origin, ray, depth, member, conf,
                     chord)
    return whole, {c: np.arange(a, a + size) for c, (a, size) in spans.items()}


def _direction(planes: np.ndarray, lines: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """(K, 3): the unit vector least inclined to the weighted planes ((K, 3, 3): sum of w n n^T) and closest to
    each weighted line ((K, 3) unit or NaN, (K,) weight); NaN where nothing fixes it."""
    A = planes.copy()
    for u, w in lines:
        ok = np.isfinite(u[:, 0])
        p = np.where(ok[:, None], u, 0.0)
        w = np.where(ok, w, 0.0)
        A += w[:, None, None] * (_EYE - p[:, :, None] * p[:, None, :])
    d = np.linalg.eigh(A)[1][..., 0]
    return np.where((np.trace(A, axis1=1, axis2=2) > 1e-9)[:, None], d, np.nan)


def search(cameras: Sequence[Camera], blobs: Sequence[Blobs], layout: Layout, lengths: np.ndarray,
           forecast: np.ndarray, centre: np.ndarray, trust: np.ndarray, local: np.ndarray, side: np.ndarray) -> Found:
    """The likeliest assignment of the views' blobs to the members. `lengths` (M,) metres; `forecast` (M, 3)
    each member's forecast direction and `centre` its fabric's forecast centre (NaN: unknown), `trust` (M, 2)
    how much to hold to each (0..1: what was sure a moment ago; a place one view gave, hardly); `local` (M, 3)
    where each root child's joint sits in the root's frame (`placed`; NaN: not known yet) and `side` (3,) the
    root frame's side axis a moment ago (NaN: unknown). The members of a level (`Layout.levels`: the hips,
    the shoulders, the forearms and shins) hang from members placed before, so they are scored together:
    each one's `TOP` likeliest options in each partial body, every combination of those."""
    views = _views(cameras, blobs)
    V, M = len(views), len(layout.names)
    total = sum(int(v.blobs.blob.max()) + 1 if len(v.blobs.blob) else 0 for v in views)
    every, of_colour = _options(cameras, views, sorted(set(layout.colour.tolist())), total)
    conf_of = np.where(every.member[:, :, None] == np.arange(M), every.conf[:, :, None], 0.0).sum(axis=1)  # (O, M)
    # the beam: S partial bodies, each with what it made of the members so far
    cost = np.zeros(1)
    used = np.zeros((1, total + 1), dtype=bool)  # blobs taken; the last column is "none", never taken
    pick = np.full((1, M, V), -1)
    cen, dirn, joint = (np.full((1, M, 3), np.nan) for _ in range(3))
    fit, doubt = np.zeros((1, M)), np.zeros((1, M))  # each member's cost; how far off its free end may be
    turned = np.zeros((1, 3))  # the root frame's side axis as the root children two views placed say (a sum)
    for group in layout.levels:
        chosen, Js, sjs = [], [], []
        for m in group:
            idx = of_colour[int(layout.colour[m])]
            alone = every.base[idx] - BONUS * conf_of[idx, m]
            if len(idx) > OPTIONS:  # the likeliest on their own (the one seen nowhere is always among them)
                idx = idx[np.argpartition(np.where(every.n[idx] == 0, -np.inf, alone), OPTIONS)[:OPTIONS]]
            chosen.append(idx)
            J, sj = _joint_of(layout, m, lengths, cen, dirn, doubt, turned, local, side)
            Js.append(J)
            sjs.append(sj)
        sizes = [len(i) for i in chosen]
        idx = np.concatenate(chosen)
        opt = _Options(*(x[idx] for x in every))
        who = np.repeat(np.arange(len(group)), sizes)  # each option's member, in the group
        mem = np.asarray(group)[who]
        mine = np.where(opt.member == mem[:, None], opt.conf, 0.0)  # (O, V): the views whose 2-D chain agrees
        alone = opt.base - BONUS * mine.sum(axis=1)
        h, f, g, free = 0.5 * lengths[mem], forecast[mem], centre[mem], layout.father[mem] < 0
        has_f, has_g = np.isfinite(f[:, 0]), np.isfinite(g[:, 0])
        J, sj = np.stack(Js, axis=1)[:, who], np.stack(sjs, axis=1)[:, who]  # (S, O, 3), (S, O)
        c = _centres(opt, J, h, g)
        rel = c - J
        dist = np.sqrt(np.einsum("soi,soi->so", rel, rel))
        with np.errstate(invalid="ignore", divide="ignore"):
            u = rel / dist[..., None]
        ok = np.isfinite(dist)
        u0 = np.where(ok[..., None], u, 0.0)
        # the chain: the centre half a bone from the joint, the joint on the axis in every view's plane
        sigma_h = 0.15 * h + sj + 0.01
        tol2 = np.sin(PLANE_RAD + np.arctan(sj / np.maximum(h, 1e-3))) ** 2
        plane = np.einsum("soi,oij,soj->so", u0, opt.planes, u0)
        chain = np.where(ok, np.minimum(((dist - h) / sigma_h) ** 2 + plane / tol2, CHAIN_CAP), 0.0)
        chain = np.where(np.isfinite(J[..., 0]), chain, np.where(free, 0.0, CHAIN_UNKNOWN)) * (opt.n > 0)
        # the motion: near the forecast (a member without a joint, the root, by its unsigned axis: upright at
        # first, where it has no forecast)
        f0 = np.where(has_f[:, None], f, 0.0)
        turn = np.where(ok & has_f, 2 * (1 - np.einsum("soi,oi->so", u0, f0)), 0.0)
        if free.any():
            ref = np.where(has_f[:, None], f, layout.rest[mem])
            d0 = _direction(opt.planes, [(ref, np.full(len(mem), PRIOR))])
            alike = np.abs(np.where(np.isfinite(d0[:, 0]), np.einsum("oi,oi->o", d0, ref), 1.0))
            turn = np.where(free, 2 * (1 - alike) * np.where(has_f, 1.0, 0.25), turn)
        dc = c - np.where(has_g[:, None], g, 0.0)
        move = np.where((ok | (opt.n == 0)) & has_g, np.einsum("soi,soi->so", dc, dc), 0.0) / MOVE_M ** 2
        fit_m = trust[mem, 0] * np.minimum(turn / TURN_RAD ** 2, MOTION_CAP) + trust[mem, 1] * np.minimum(
            move, MOTION_CAP) + chain
        score = np.where((~np.isfinite(c[..., 0]) & (opt.n > 0)) | used[:, opt.flat].any(-1), np.inf, alone + fit_m)
        # each member's likeliest options in each body, and every combination of those
        ends = np.cumsum([0, *sizes])
        top = TOP if len(group) <= 2 else 2
        tops = [a + np.argsort(score[:, a:b], axis=1)[:, :top] for a, b in pairwise(ends)]
        grid = _grid(tuple(t.shape[1] for t in tops))
        combo = np.stack([t[:, grid[:, j]] for j, t in enumerate(tops)], axis=-1)  # (S, C, G) options
        S, C = combo.shape[:2]
        taken = np.zeros((S, C), dtype=bool)
        if len(group) > 1:  # two members of a level taking one blob
            ordered = np.sort(opt.flat[combo].reshape(S, C, -1), axis=-1)
            taken = ((ordered[..., 1:] == ordered[..., :-1]) & (ordered[..., 1:] != total)).any(-1)
        total_cost = cost[:, None] + np.take_along_axis(score, combo.reshape(S, -1), axis=1).reshape(S, C, -1).sum(-1)
        total_cost = np.where(taken, np.inf, total_cost)
        keep = np.argsort(total_cost, axis=None)[:BEAM]
        keep = keep[np.isfinite(total_cost.ravel()[keep])]  # the options seen nowhere are always there
        s, k = np.unravel_index(keep, total_cost.shape)
        cost = total_cost[s, k]
        # the kept bodies: each member's direction from its planes, its joint's line and the forecast, pointing
        # away from its joint (without one: as the 2-D chains had it, and the forecast or the rest pose)
        o = combo[s, k].ravel()  # (B G,)
        sb = np.repeat(s, len(group))
        cs, us, Jb = c[sb, o], u[sb, o], J[sb, o]
        d = opt.axis[o]
        weak = np.nonzero(np.isnan(d[:, 0]))[0]
        if len(weak):
            sw, ow = sb[weak], o[weak]
            w_line = np.where(ok[sw, ow], (np.radians(1.0) * dist[sw, ow] / (0.25 * sj[sw, ow] + 0.005)) ** 2, 0.0)
            d[weak] = _direction(opt.planes[ow], [(us[weak], w_line), (f[ow], np.full(len(ow), PRIOR))])
        d0 = np.where(np.isfinite(d), d, 0.0)
        vote = np.einsum("kv,kvi,ki->k", mine[o], opt.chord[o], d0)
        ref = np.where(has_f[o, None], f[o], layout.rest[mem[o]])
        way = np.where(ok[sb, o], np.einsum("ki,ki->k", d0, np.where(ok[sb, o, None], us, 0.0)),
                       vote + 0.5 * np.einsum("ki,ki->k", d0, ref))
        n = opt.n[o]
        d = np.where((n == 0)[:, None], f[o], d * np.where(way < 0, -1.0, 1.0)[:, None])
        cs = np.where(((n == 0) & ~np.isfinite(cs[:, 0]))[:, None], Jb + h[o, None] * d, cs)
        used, pick, cen, dirn, joint, fit, doubt, turned = (x[s] for x in (used, pick, cen, dirn, joint, fit, doubt,
                                                                          turned))
        B, G = len(s), len(group)
        used[np.repeat(np.arange(B), G * V), opt.flat[o].ravel()] = True
        used[:, total] = False
        at = (slice(None), np.asarray(group))
        pick[at] = opt.pick[o].reshape(B, G, V)
        cen[at], dirn[at], joint[at] = cs.reshape(B, G, 3), d.reshape(B, G, 3), Jb.reshape(B, G, 3)
        fit[at] = fit_m[sb, o].reshape(B, G)
        doubt[at] = np.where(n >= 2, JOINT_M, np.where(n == 1, ONE_M, HIDDEN_M)).reshape(B, G)
        for j, m in enumerate(group):  # a shoulder two views place: how the body has turned
            if np.isfinite(layout.share[m]) and np.isfinite(local[m]).all():
                r = int(layout.father[m])
                off = joint_end(cen[:, m], dirn[:, m], lengths[m]) - (cen[:, r] + layout.share[m] * lengths[r]
                                                                      * dirn[:, r])
                vote = side_of(off, dirn[:, r], local[m])
                turned += np.where((n.reshape(B, G)[:, j] >= 2)[:, None] & np.isfinite(vote), vote, 0.0)
    rows, blob = pick[0], np.full((M, V), -1)
    ends_ = np.full((M, V, 2, 3), np.nan)
    for v, view in enumerate(views):
        seen = rows[:, v] >= 0
        ends_[seen, v] = view.rays[rows[seen, v], 1:]
        blob[seen, v] = view.blobs.blob[rows[seen, v]]
    return Found(blob, cen[0], dirn[0], joint[0], fit[0], ends_)


def joint_end(centre: np.ndarray, direction: np.ndarray, length: float) -> np.ndarray:
    """A member's joint from its fabric's centre (half way along it): half a bone back."""
    return centre - 0.5 * length * direction


def placed(axis: np.ndarray, side: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(..., 3): a point's offset in the world from its place `local` (along the root's axis, along its side
    axis, forward: axis x side) in the root's frame (`side` made square to `axis`)."""
    s = _unit(side - (side * axis).sum(-1, keepdims=True) * axis)
    return local[..., :1] * axis + local[..., 1:2] * s + local[..., 2:3] * cross3(axis, s)


def side_of(off: np.ndarray, axis: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(..., 3): the root frame's side axis that puts a point at `off` (from its point on the root's axis) where
    its `local` place says: one shoulder placed tells how the body has turned about its spine."""
    p = off - (off * axis).sum(-1, keepdims=True) * axis
    return _unit(local[..., 1:2] * p - local[..., 2:3] * cross3(axis, p))


def _joint_of(layout: Layout, m: int, lengths: np.ndarray, cen: np.ndarray, dirn: np.ndarray, doubt: np.ndarray,
              turned: np.ndarray, local: np.ndarray, side: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where member `m` hangs in each partial body (S, 3) (NaN: unknown) and how far off that may be (S,): at
    its father's free end, or for a root child where its place in the root's frame puts it (or its twin's on
    the other side, the shoulders being alike), the frame turned as the root children two views placed in this
    body say (`turned`; else as a moment ago); without any of that, on the root's axis."""
    S, f = len(cen), int(layout.father[m])
    if f < 0:
        return np.full((S, 3), np.nan), np.zeros(S)
    if not np.isfinite(layout.share[m]):
        return cen[:, f] + 0.5 * lengths[f] * dirn[:, f], doubt[:, f]
    axis = dirn[:, f]
    at = cen[:, f] + layout.share[m] * lengths[f] * axis
    k = int(layout.twin[m])
    own = local[m] if np.isfinite(local[m]).all() or k < 0 else local[k] * [1.0, -1.0, 1.0]
    if not np.isfinite(own).all():
        return at, np.full(S, ATTACH_M[1])
    s = np.where(np.einsum("si,si->s", turned, turned)[:, None] > 0.25, turned, side)
    J = at + placed(axis, s, own)
    known = np.isfinite(J[:, 0])
    return np.where(known[:, None], J, at), np.where(known, ATTACH_M[0], ATTACH_M[1])


def _centres(opt: _Options, J: np.ndarray, h: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Each option's fabric centre in each partial body (S, O, 3), `J` (S, O, 3) its joint there, `h` (O,) half
    its bone, `g` (O, 3) its forecast centre (NaN: none). Seen twice or more: triangulated. Once: on its ray,
    half a bone from the joint, nearer or further (which, the member's children and the forecast decide: one
    view cannot), or where the ray passes closest where it passes further than that (a member whose joint is
    unknown, the root: nearest the forecast). Never: the forecast."""
    S = len(J)
    c = np.repeat(opt.centre[None], S, axis=0)
    one = np.nonzero(opt.n == 1)[0]
    if len(one):
        o, r, side, h1, g1 = opt.origin[one], opt.ray[one], opt.depth[one], h[one], g[one]  # (K, ...)
        rel = J[:, one] - o  # (S, K, 3)
        b = np.einsum("ski,ki->sk", rel, r)
        disc = h1 * h1 - np.maximum(np.einsum("ski,ski->sk", rel, rel) - b * b, 0.0)
        t = np.where(disc > 0, b + side * np.sqrt(np.maximum(disc, 0.0)), np.where(side < 0, b, np.nan))
        near = np.where(side < 0, np.einsum("ki,ki->k", g1 - o, r), np.nan)  # NaN without a forecast
        t = np.where(np.isfinite(J[:, one, 0]), t, near)
        c[:, one] = o + np.where(t > 0, t, np.nan)[..., None] * r
    zero = opt.n == 0
    c[:, zero] = g[zero]
    return c
