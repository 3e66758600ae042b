"""3-D skeleton core: each camera's 2-D pose of one moment -> each member's direction in the world.

Every camera's own 2-D chain has already told the members apart in its view (its colours, its chain); what
a view gives a member here is its fabric's image segment (`MemberPose.fabric`, the marker's box axis). Per
frame set:

1. each view's segment spans a plane with its camera's centre; the member's axis lies in every such plane.
   Its direction is the unit vector least inclined to the planes' normals, each plane weighted by how well
   its segment fixes it (a segment L px long turns its plane by about 1/L rad per pixel of noise, so the
   weight grows with L^2 up to `FULL_PX`, times the 2-D sighting's confidence), plus a faint pull towards
   the forecast (the last direction, moved on by its last turn): a fabric pointing at one camera is a short
   blob there, its plane is weak, and the other view and the forecast carry it, as they carry a fabric that
   one view does not see at all. A 3x3 symmetric eigenproblem per member, all members at once;
2. its sign from each view's segment order (joint side first) and the forecast;
3. the fabric's place on that axis: where each view's segment end rays pass closest to it; the views agree
   when those stretches overlap (IoU) and the short blobs lie on the axis's image. Sightings that disagree
   (one view's solver took another blob) make the member rest on the most trusted view and the forecast;
4. `conf`: >= 0.5 only where at least two views agree on the member; one view (or views that disagree):
   below 0.5; unseen in every view: the forecast, its confidence halved per frame;
5. bone lengths: the actor's own, learned from the first `learn_frames` frames in which two views saw a
   member's whole fabric (its extent on the axis / the marker's share of the member); the chain then hangs
   each member at its father (a forearm at the elbow, the end of its upper arm; an upper arm or thigh at its
   own fabric, shoulders and hips not being on the spine).

Directions are in the world frame of `cameras.yaml` (DESIGN.md); `abs`-style angles do not exist in 3-D.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from body.model import MARKER_SPAN, BodyModel
from body.rig import stature
from cameras import Camera
from cameras.triangulate import triangulate_normalised
from messages import BodyPose

FULL_PX = 25.0  # a fabric this long on screen fixes its plane to about a degree: full weight
MIN_CONF_2D = 0.1  # 2-D sightings below this are not used
STRONG = 0.2  # a view's weight from which its plane fixes the axis on its own account
ENDS = 0.03  # the ends' line against a full-weight plane: fabric ends are cut by folds and occlusion, so faint
PRIOR = 0.004  # the forecast's weight against a full-weight plane (0.1 deg of pull per 25 deg of turn a frame)
CONDITIONED_DEG = 20.0  # a view's rays meet the axis at least this steeply: where its ends fall on it is known
AGREE_IOU = 0.3  # overlap of two views' stretches of the axis for them to be seeing the same fabric
AGREE_PX = 6.0  # a short blob's centre within this of the axis's image: it sees the same fabric
WHOLE_IOU = 0.75  # both views saw the whole fabric: its extent is the fabric's length
TWIN_PX = 4.0  # a colour's two fabrics are re-paired across views where that fits the epipolar lines this much better
ACTOR_HEIGHT_M = 1.75  # the bone lengths before any are learned: the body model scaled to this height


@dataclass
class Solution3d:
    names: list[str]  # every member of the body, in its order
    direction: dict[str, np.ndarray | None]  # unit, world; None = never seen
    conf: dict[str, float]
    views: dict[str, int]  # views agreeing on it this frame
    joints: dict[str, tuple[np.ndarray, np.ndarray]]  # joint, free end (metres, world)
    root: np.ndarray | None


_EYE = np.eye(3)


def _unit(v: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)


class Pose3dSolver:
    """Stateful over a take (forecasts, learned lengths); `solve(poses)` once per frame set, views in the
    order of `cameras` (None: that camera's pose is missing from the set)."""

    def __init__(self, body: BodyModel, cameras: Sequence[Camera], learn_frames: int = 60) -> None:
        if len(cameras) < 2:
            raise ValueError("a 3-D pose needs at least two cameras")
        self.body = body
        self.cameras = list(cameras)
        self.marked = [n for n, m in body.members.items() if m.colour]
        self.index = {n: i for i, n in enumerate(self.marked)}
        self.learn_frames = learn_frames
        n = len(self.marked)
        self.dir = np.full((n, 3), np.nan)
        self.prev = np.full((n, 3), np.nan)
        self.conf = np.zeros(n)
        self.centre = np.full((n, 3), np.nan)
        px_to_m = ACTOR_HEIGHT_M / stature(body)
        self.model_length = {k: m.length * px_to_m for k, m in body.members.items()}
        self.samples: dict[str, list[float]] = {k: [] for k in self.marked}
        self.lengths = dict(self.model_length)
        self.centres = np.stack([c.centre for c in self.cameras])
        by_colour: dict[str, list[int]] = {}
        for k, name in enumerate(self.marked):
            by_colour.setdefault(body.members[name].colour or "", []).append(k)
        self.twins = [(g[0], g[1]) for g in by_colour.values() if len(g) == 2]
        # (child, father, share) of every marked member whose father is marked: where `_chain_signs` hangs it
        hung = [(i, self.index[m.father], m.fixation / body.members[body.root].length - 0.5
                 if m.father == body.root else np.nan)
                for i, m in ((i, body.members[n]) for n, i in self.index.items()) if m.father in self.index]
        self.hung = (np.array([h[0] for h in hung], dtype=int), np.array([h[1] for h in hung], dtype=int),
                     np.array([h[2] for h in hung], dtype=float))

    @property
    def learned(self) -> bool:
        """Every marked member's length is learned from its `learn_frames` whole sightings (it changes no more)."""
        return all(len(s) >= self.learn_frames for s in self.samples.values())

    @property
    def learned_lengths(self) -> dict[str, float]:
        """The bone lengths learned so far (metres), of the members with at least one whole sighting."""
        return {n: self.lengths[n] for n in self.marked if self.samples[n]}

    # -- one frame set ----------------------------------------------------------------------------
    def solve(self, poses: Sequence[BodyPose | None]) -> Solution3d:
        if len(poses) != len(self.cameras):
            raise ValueError(f"{len(poses)} poses for {len(self.cameras)} cameras")
        V, M = len(self.cameras), len(self.marked)
        seg = np.full((V, M, 2, 2), np.nan)
        c2 = np.zeros((V, M))
        for v, pose in enumerate(poses):
            for mp in pose.members if pose is not None else ():
                i = self.index.get(mp.name)
                if i is not None and mp.fabric is not None and mp.conf >= MIN_CONF_2D:
                    seg[v, i] = mp.fabric
                    c2[v, i] = mp.conf
        seen = np.isfinite(seg).all(axis=(-1, -2))
        mid = seg.mean(axis=-2)  # NaN where unseen
        # the lens undone once per camera and frame, for the segment ends and their midpoints together
        xy_seg, xy_mid = self._normalise(seg, mid, seen)
        swap = self._pair_twins(mid, xy_mid)
        if swap is not None:
            rows = np.arange(V)[:, None]
            seg, c2, mid, xy_seg, xy_mid, seen = (a[rows, swap] for a in (seg, c2, mid, xy_seg, xy_mid, seen))
        rays = np.stack([cam.rays_normalised(xy_seg[v]) for v, cam in enumerate(self.cameras)])  # (V, M, 2, 3)
        normal = np.cross(rays[..., 0, :], rays[..., 1, :])
        size = np.linalg.norm(normal, axis=-1)
        normal = normal / np.maximum(size, 1e-12)[..., None]
        length_px = np.where(seen, np.linalg.norm(seg[..., 1, :] - seg[..., 0, :], axis=-1), 0.0)
        # a blob (a fabric end-on) spans no plane, but its centre and ends still place the axis
        weight = np.where(seen & (size > 1e-9), (0.3 + 0.7 * c2) * np.clip(length_px / FULL_PX, 0.0, 1.0) ** 2, 0.0)
        prior = self._forecast()
        # both ends and the midpoint of every member, triangulated in one batch: (M, 3 points, 3)
        two = seen.sum(axis=0) >= 2
        xy3 = np.concatenate([xy_seg, xy_mid[..., None, :]], axis=-2)
        seen3 = np.stack([seen, seen, seen & two[None]], axis=-1)
        pts = triangulate_normalised(self.cameras, xy3, seen3)
        ends, x = pts[:, :2], pts[:, 2]
        d = self._directions(normal, weight, prior, _unit(ends[:, 1] - ends[:, 0]))
        d = self._orient(d, rays, weight * c2, prior)
        mid_rays = np.stack([cam.rays_normalised(xy_mid[v]) for v, cam in enumerate(self.cameras)])  # (V, M, 3)
        centre, agree, iou, extent = self._place(d, rays, x, mid, mid_rays, seen, weight)
        d = self._chain_signs(d, centre)
        # views that disagree: rest on the most trusted one and the forecast
        split = two & (agree.sum(axis=0) < 2)
        if split.any():
            best = np.argmax(np.where(seen, weight * (0.2 + c2), -1.0), axis=0)
            only = np.where(np.arange(V)[:, None] == best[None, :], weight, 0.0)
            d2 = self._orient(self._directions(normal, only, prior, None), rays, only * c2, prior)
            d = np.where(split[:, None], d2, d)
            c_one, _, _, _ = self._place(d, rays, np.full((M, 3), np.nan), mid, mid_rays, only > 0, only)
            centre = np.where(split[:, None], c_one, centre)
        views = agree.sum(axis=0)
        strength = weight.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            quality = np.where(views > 0, np.where(agree, c2, 0.0).sum(axis=0) / views, 0.0)
        conf = np.where(views >= 2, 0.5 + 0.5 * np.clip(quality, 0, 1) * np.clip((iou - AGREE_IOU) / 0.4, 0, 1), 0.0)
        known = np.isfinite(prior).all(-1)
        one = (views < 2) & (strength > 0) & (known | (weight >= STRONG).sum(0) >= 2)
        conf = np.where(one, 0.4 * np.clip(c2.max(axis=0), 0, 1), conf)
        solved = (views >= 2) | one
        hidden = ~solved & known  # seen nowhere: the forecast carries it
        d = np.where(solved[:, None], d, np.where(hidden[:, None], prior, np.nan))
        conf = np.where(hidden, 0.5 * self.conf, conf)
        conf = np.minimum(conf, 0.49, where=views < 2, out=conf)
        self._learn(views, iou, extent)
        found = np.isfinite(d).all(-1)[:, None]
        self.prev = np.where(found, self.dir, np.nan)
        self.dir = np.where(found, d, self.dir)
        self.conf = conf
        self.centre = np.where(np.isfinite(centre).all(-1)[:, None], centre, self.centre)
        return self._chain(d, conf, views, centre)

    def _normalise(self, seg: np.ndarray, mid: np.ndarray, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every view's segment ends (V, M, 2, 2) and midpoints (V, M, 2) in ideal normalised coordinates, one
        undistortion per camera; an unseen member gets a stand-in segment (it has no weight anywhere)."""
        M = seg.shape[1]
        stand_in = np.where(seen[..., None, None], seg, [[0.0, 0.0], [1.0, 1.0]])
        at = np.concatenate([stand_in.reshape(len(self.cameras), 2 * M, 2),
                             np.where(np.isfinite(mid), mid, 0.0)], axis=1)  # (V, 3M, 2)
        xy = np.stack([cam.normalise(at[v]) for v, cam in enumerate(self.cameras)])
        return xy[:, :2 * M].reshape(seg.shape), xy[:, 2 * M:]

    def _pair_twins(self, mid: np.ndarray, xy_mid: np.ndarray) -> np.ndarray | None:
        """Each view's 2-D chain may take one marker of a colour for its twin (a left upper arm and a right
        forearm are both red): each later view's pair is swapped where that puts both fabrics' centres on
        the first view's epipolar lines better, by `TWIN_PX`; the labels stay the first view's, or where the
        first view is the one that swapped them (its fabrics then jump from where the members were), move.
        Returns, per view, the member whose sighting each member takes there ((V, M) indices), or None where
        nothing swaps. All twins and views in one triangulation per view."""
        V, M = mid.shape[:2]
        twins = np.array(self.twins, dtype=int).reshape(-1, 2)
        if not len(twins):
            return None
        source: np.ndarray | None = None
        for v in range(1, V):
            a, b = twins[:, 0], twins[:, 1]
            ok = np.isfinite(mid[[0, v]][:, twins]).all(axis=(0, 2, 3))  # (T,): both fabrics in both views
            if not ok.any():
                continue
            a, b = a[ok], b[ok]
            cams = [self.cameras[0], self.cameras[v]]
            # the four pairings of the two views' fabrics: a-a, b-b (as labelled), a-b, b-a (swapped)
            first = np.stack([a, b, a, b], axis=-1)  # (T, 4) member in view 0
            other = np.stack([a, b, b, a], axis=-1)  # its partner in view v
            xy = np.stack([xy_mid[0][first], xy_mid[v][other]])  # (2, T, 4, 2)
            X = triangulate_normalised(cams, xy, np.ones(xy.shape[:-1], dtype=bool))
            uv = np.stack([mid[0][first], mid[v][other]])
            err = [np.linalg.norm(c.project(X) - uv[k], axis=-1) for k, c in enumerate(cams)]  # (T, 4) each
            # as the summed reprojection error of each pairing's two points, view by view
            same = (err[0][:, 0] + err[0][:, 1]) + (err[1][:, 0] + err[1][:, 1])
            swapped = (err[0][:, 2] + err[0][:, 3]) + (err[1][:, 2] + err[1][:, 3])
            flip = swapped + TWIN_PX < same
            if flip.any():
                if source is None:
                    source = np.broadcast_to(np.arange(M)[None, :], (V, M)).copy()
                source[v, a[flip]], source[v, b[flip]] = b[flip], a[flip]
        return source

    def _chain_signs(self, d: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """A limb points away from where it hangs: from the torso's attachment point (an upper arm, a thigh)
        or from its father's fabric (a forearm from its upper arm's). In 3-D that is never ambiguous, unlike
        in a view where the limb crosses its father; the torso keeps its views' sign."""
        root = self.body.root
        if root not in self.index:
            return d
        kid, dad, share = self.hung
        if not len(kid):
            return d
        ok = np.isfinite(d).all(-1) & np.isfinite(centre).all(-1)
        ok = ok[kid] & ok[dad]
        # the torso's children hang at their fixation on it (`share` of its length from its centre), the rest at
        # their father's fabric
        at = np.where(np.isfinite(share)[:, None], centre[dad] + np.nan_to_num(share)[:, None] * self.lengths[root]
                      * d[dad], centre[dad])
        flip = ok & (np.einsum("ki,ki->k", d[kid], centre[kid] - at) < 0)
        if not flip.any():
            return d
        d = d.copy()
        d[kid[flip]] = -d[kid[flip]]
        return d

    def _forecast(self) -> np.ndarray:
        """The last direction turned on by its last turn (damped), NaN where no direction is known yet."""
        turn = np.where(np.isfinite(self.prev).all(-1)[:, None], self.dir - self.prev, 0.0)
        return _unit(self.dir + 0.7 * turn)

    @staticmethod
    def _directions(normal: np.ndarray, weight: np.ndarray, prior: np.ndarray, ends: np.ndarray | None
                    ) -> np.ndarray:
        """(M, 3): the unit vector least inclined to the weighted planes, pulled faintly to `prior` and to
        the line between the triangulated segment ends (`ends`): what fixes an axis lying in the cameras'
        epipolar plane (every view's plane is then the same) or pointing at a camera (a blob there)."""
        A = np.einsum("vm,vmi,vmj->mij", weight, normal, normal)
        for u, k in ((prior, PRIOR), (ends, ENDS)):
            if u is not None:
                known = np.isfinite(u)
                p = np.where(known, u, 0.0)  # unit vectors or NaN: nan_to_num's answer, cheaper
                A += k * (_EYE - p[:, :, None] * p[:, None, :]) * known.all(-1)[:, None, None]
        return np.linalg.eigh(A)[1][..., 0]

    @staticmethod
    def _orient(d: np.ndarray, rays: np.ndarray, trust: np.ndarray, prior: np.ndarray) -> np.ndarray:
        """Joint to free end: as each view's segment runs (weighted by its sure sign), and as the forecast."""
        chord = _unit(rays[..., 1, :] - rays[..., 0, :])
        vote = np.einsum("vm,vmi,mi->m", trust, np.where(np.isnan(chord), 0.0, chord), d)
        along = np.sum(prior * d, axis=-1)
        vote += 0.5 * np.where(np.isnan(along), 0.0, along)
        return d * np.where(vote < 0, -1.0, 1.0)[:, None]

    def _place(self, d: np.ndarray, rays: np.ndarray, x: np.ndarray, mid: np.ndarray, mid_rays: np.ndarray,
               seen: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The fabric's centre on its axis (M, 3), which views agree (V, M), the stretches' IoU (M,) and the
        longest stretch (M,, metres). `x`: the midpoints triangulated where two views saw them (NaN elsewhere);
        `mid`, `mid_rays`: each view's segment midpoints (V, M, 2) and their rays (V, M, 3)."""
        V = seen.shape[0]
        two = seen.sum(axis=0) >= 2
        # one view: on its centre's ray, at the depth nearest to where the fabric was
        lone = seen & ~two & np.isfinite(self.centre).all(-1)
        if lone.any():
            for v, cam in enumerate(self.cameras):
                if lone[v].any():
                    r = mid_rays[v]
                    s = np.sum((self.centre - cam.centre) * r, axis=-1)
                    x = np.where(lone[v][:, None], cam.centre + r * s[:, None], x)
        # each end ray's closest point to the axis through x: t along d
        c = self.centres[:, None, None, :]  # (V, 1, 1, 3)
        a = np.einsum("vmei,mi->vme", rays, d)
        b = np.einsum("vmei,mi->vme", c - x[None, :, None, :], d)
        e = np.einsum("vmei,vmei->vme", np.broadcast_to(c - x[None, :, None, :], rays.shape), rays)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (b - a * e) / (1 - a * a)
        steep = np.degrees(np.arccos(np.clip(np.abs(a), 0, 1))).min(axis=-1) >= CONDITIONED_DEG
        ok = seen & steep & (weight >= STRONG)
        lo, hi = np.where(ok, t.min(axis=-1), np.nan), np.where(ok, t.max(axis=-1), np.nan)
        span = hi - lo
        longest = np.argmax(np.where(ok & ~np.isnan(span), span, -1.0), axis=0)
        ref_lo = np.take_along_axis(lo, longest[None], 0)[0]
        ref_hi = np.take_along_axis(hi, longest[None], 0)[0]
        with np.errstate(invalid="ignore", divide="ignore"):
            inter = np.minimum(hi, ref_hi) - np.maximum(lo, ref_lo)
            union = np.maximum(hi, ref_hi) - np.minimum(lo, ref_lo)
            each = np.where(ok, np.clip(inter, 0, None) / union, np.nan)
        agree = ok & (each >= AGREE_IOU)
        # a view whose stretch is unknown (a short blob, rays along the axis): its centre on the axis's image
        weak = seen & ~ok & np.isfinite(x).all(-1)
        for v, cam in enumerate(self.cameras) if weak.any() else ():
            if weak[v].any():
                a_uv, b_uv = cam.project(np.stack([x - 0.1 * d, x + 0.1 * d]))
                u = _unit(b_uv - a_uv)
                off = mid[v] - a_uv
                dist = np.abs(off[:, 0] * u[:, 1] - off[:, 1] * u[:, 0])
                agree[v] |= weak[v] & (dist <= AGREE_PX)
        others = np.where(ok & (np.arange(V)[:, None] != longest[None]), each, np.nan)
        with np.errstate(all="ignore"):
            iou = np.where(ok.sum(axis=0) >= 2, np.min(np.where(np.isnan(others), np.inf, others), axis=0), 1.0)
        iou = np.where(np.isfinite(iou), iou, 1.0)
        centre = x + d * np.nan_to_num((ref_lo + ref_hi) / 2)[:, None]
        extent = np.where(ok.sum(axis=0) >= 2, np.take_along_axis(span, longest[None], 0)[0], np.nan)
        return centre, agree, iou, extent

    def _learn(self, views: np.ndarray, iou: np.ndarray, extent: np.ndarray) -> None:
        share = MARKER_SPAN[1] - MARKER_SPAN[0]
        for name, i in self.index.items():
            s = self.samples[name]
            if len(s) < self.learn_frames and views[i] >= 2 and iou[i] >= WHOLE_IOU and np.isfinite(extent[i]):
                s.append(float(extent[i]) / share)
                self.lengths[name] = float(statistics.median(s))

    def _chain(self, d: np.ndarray, conf: np.ndarray, views: np.ndarray, centre: np.ndarray) -> Solution3d:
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
