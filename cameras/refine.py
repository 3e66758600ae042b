"""Refine a rig's camera poses from the actor's own fabrics in a recorded run: `python -m cameras.refine`.

A camera bumped after its calibration (or a poor board session) misplaces every ray it casts, and the 3-D
solver's fabrics then disagree between the views by pixels. The fabrics themselves are correspondences:
at one moment the same fabric is seen by two or more cameras, and its box's centre and axis in each view are
images of one 3-D fabric. This bundle adjustment moves cameras 1..N-1 (camera 0 and every lens stay as
`cameras.yaml` has them, so the world frame, its floor and origin, is camera 0's as before) until those
images agree. The log needs `/NAME/body/pose` of every camera (`/NAME/markers` too, for the boxes' widths).

What is well determined: a fabric box's axis (its long sides are sharp) and, less so, its centre along the
axis (the ends are cut by folds and occlusion, each view's differently). So each sighting's centre counts
with two errors: across its axis (1 px) and along it (1 px + 6 % of the box's length); a fabric read along
its box's short side (a blob pointing at the camera) has no axis and counts alike both ways. (With two views
the axes alone tell nothing, two planes always meeting in a line: the centres along them carry the rig.) The
3-D point of each sighting is eliminated (triangulated anew for every candidate rig: variable projection),
the poses found by Levenberg-Marquardt with a Huber loss (`cameras.lm`, the board calibration's solver) at
the residuals' own scale (their median), in rounds: from the second on, the sightings beyond 3 times that
scale are left out (another member's blob, a fabric half hidden in one view: the same few pixels frame after
frame, which a Huber loss still lets pull the rig by a degree along its weakest direction: a turn traded for
a sideways move).

Correspondences: each view's 2-D chain's fabrics (`/NAME/body/pose`: the box it took for each member), paired
by source time as the pose3d node pairs them (graph.join). They do not depend on the cameras being refined;
the 3-D solver's identification (`/body/pose3d`) does: it keeps the members the bumped rig made agree, and
refining from its picks left 0.05-1.3 deg of a 2 deg bump in (six bumps of the fake rig), where the 2-D
chains' fabrics left 0.04.

Scale: images fix a rig only up to its size. The distance between camera 0 and camera 1 (the baseline) is
kept as the input file has it: the board's squares measured it, and a knock turns a camera far more than it
moves it (2 deg shifts the image by 20 px, 5 cm at 3 m by 1 deg). So a move of camera 1 along the baseline
is the one part of a bump this cannot see; other cameras' centres are free.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from cameras.camera import Camera, RigError, load_cameras, load_rms, rotation_error_deg, save_cameras
from cameras.lm import huber_lm, huber_weights
from cameras.triangulate import triangulate_points
from graph.join import StampJoin
from messages import BodyPose, MarkerBox, MarkerSet, centre_key

PERP_PX = 1.0  # a box's axis: how far across it a view's fabric centre is unsure
ALONG_PX, ALONG_SHARE = 1.0, 0.06  # ... and along it: a pixel and a share of the box's length
ROUND = 1.0  # a fabric shorter than its box is wide (read along the short side) has no axis worth the name
HUBER = 2.5  # in those units: a view's sighting beyond counts linearly (a blob of another member, a fold)
GAUSS_NEWTON = 4  # iterations of each sighting's triangulation per candidate rig (from the linear one)
MIN_SIGHTINGS = 300  # per refined camera: fabrics it saw at a moment another camera saw them too
MIN_PLACES = 40  # ... in this many distinct 10 cm cells of space (an actor standing still repeats one)
PLACE_M = 0.10
MAX_STD_DEG, MAX_STD_CM = 0.25, 2.0  # the refined pose's predicted uncertainty: beyond, the take cannot pin it
MAX_TURN_DEG, MAX_MOVE_M = 10.0, 0.5  # beyond a bump: calibrate again
MAX_MEDIAN_PX = 3.0  # the refined rig's median error at the fabrics' centres: beyond, something else is wrong
ROUNDS = 8  # of measuring the residuals' scale and fitting at it
MEDIAN_NORM = 1.1774  # the median length of a 2-D standard normal residual pair
TRIM = 3.0  # in units of that scale: a sighting beyond is left out from the second round on
MIN_SCALE = 0.02  # exact sightings (a test's) would make the scale, and the Huber threshold, vanish
OUTLIER_PX = 20.0  # the summary's RMS leaves out sightings this far off (another member's blob)
Progress = Callable[[str], None]


class RefineError(RigError):
    """The refinement cannot give a better rig from this log: one line saying why and what to do."""


def _quiet(_: str) -> None:
    pass


# -- correspondences ------------------------------------------------------------------------------------------
@dataclass
class Sightings:
    """Fabrics seen by two or more views at one moment: per sighting and view, the box's centre, axis (unit),
    length and width (pixels; NaN centre: that view did not see it)."""

    names: list[str]  # the views, in order (the first is fixed)
    centre: np.ndarray  # (S, V, 2)
    axis: np.ndarray  # (S, V, 2)
    length: np.ndarray  # (S, V)
    width: np.ndarray  # (S, V), 0 where not known
    member: list[str]  # (S,)
    sets: int  # frame sets they came from

    @property
    def seen(self) -> np.ndarray:
        return np.isfinite(self.centre).all(axis=-1)

    def __len__(self) -> int:
        return len(self.member)

    def subset(self, keep: np.ndarray) -> Sightings:
        return Sightings(self.names, self.centre[keep], self.axis[keep], self.length[keep], self.width[keep],
                         [m for m, k in zip(self.member, keep, strict=True) if k], self.sets)


def _box(fabric: tuple[tuple[float, float], tuple[float, float]],
         boxes: dict[tuple[float, float], MarkerBox]) -> tuple[np.ndarray, np.ndarray, float, float]:
    """A 2-D pose's fabric -> its centre, unit axis, length and width (its components' box at that centre, if
    the log has the view's /NAME/markers; else 0: taken for long and thin)."""
    a, b = np.array(fabric, dtype=np.float64)
    d = b - a
    n = float(np.linalg.norm(d))
    centre = (a + b) / 2
    box = boxes.get(centre_key(*centre))
    return centre, d / n if n > 0 else np.array([1.0, 0.0]), n, min(box.size) if box is not None else 0.0


def read_sightings(log: str | Path, cameras: Sequence[Camera], progress: Progress = _quiet) -> Sightings:
    """The log's sightings of the actor's fabrics by `cameras` (in order): each view's 2-D chain's fabrics
    (`/NAME/body/pose`), paired by source time as the pose3d node pairs them (graph.join: within half a frame
    period); RefineError for a log that cannot be read or lacks a camera."""
    from nodes.record.mcap_io import LogError, read_log  # the log format's home; only this command needs it

    names = [c.name for c in cameras]
    poses: dict[str, dict[int, BodyPose]] = {n: {} for n in names}
    markers: dict[str, dict[int, MarkerSet]] = {n: {} for n in names}
    started = time.perf_counter()
    try:
        for m in read_log(log, [f"/{n}/{t}" for n in names for t in ("body/pose", "markers")]):
            name, msg = m.topic.split("/")[1], m.message
            if isinstance(msg, MarkerSet):
                markers[name][msg.header.stamp_ns] = msg
            elif isinstance(msg, BodyPose):
                poses[name][msg.header.stamp_ns] = msg
    except LogError as exc:
        raise RefineError(f"{exc}; give the session.mcap of a run recorded with record:=true") from None
    except OSError as exc:
        raise RefineError(f"{log}: cannot read ({exc.strerror or exc})") from None
    missing = [n for n in names if not poses[n]]
    if missing:
        raise RefineError(f"{log}: no frames of camera {', '.join(missing)} (no /{missing[0]}/body/pose in it): give "
                          "the log of a run of these cameras recorded with record:=true, or name the cameras it had "
                          "with --views")
    fps = next((m.fps for by in markers.values() for m in by.values()), 30.0)
    join: StampJoin[BodyPose] = StampJoin(names, tolerance_ns=round(0.5e9 / fps), max_wait=1 << 30)
    rows: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    V = len(names)
    for stamp, name in sorted((t, n) for n in names for t in poses[n]):
        for got in join.push(name, stamp, poses[name][stamp]):
            seen: dict[str, list[tuple[int, tuple[np.ndarray, np.ndarray, float, float]]]] = {}
            for v, pose in enumerate(got):
                ms = markers[names[v]].get(pose.header.stamp_ns)
                boxes = {centre_key(*b.center): b for b in ms.boxes} if ms else {}
                for mp in pose.members:
                    if mp.fabric is not None:
                        seen.setdefault(mp.name, []).append((v, _box(mp.fabric, boxes)))
            for member, views in seen.items():
                if len(views) < 2:
                    continue
                c, a, n, w = np.full((V, 2), np.nan), np.zeros((V, 2)), np.zeros(V), np.zeros(V)
                for v, (cv, av, lv, wv) in views:
                    c[v], a[v], n[v], w[v] = cv, av, lv, wv
                rows.append((member, c, a, n, w))
    progress(f"read {log}: " + ", ".join(f"{n} {len(poses[n])} poses" for n in names) + f"; {join.stats.sets} "
             f"frame sets paired, {len(rows)} sightings ({time.perf_counter() - started:.1f} s)")
    S = len(rows)

    def column(i: int, shape: tuple[int, ...]) -> np.ndarray:
        return np.array([r[i] for r in rows], dtype=np.float64).reshape(S, *shape)

    return Sightings(names, column(1, (V, 2)), column(2, (V, 2)), column(3, (V,)), column(4, (V,)),
                     [r[0] for r in rows], join.stats.sets)


# -- the bundle adjustment ------------------------------------------------------------------------------------
def _weights(s: Sightings) -> np.ndarray:
    """(S, V, 2, 2): each view's image offset -> (along its axis, across it) in units of their uncertainty."""
    along = ALONG_PX + ALONG_SHARE * s.length
    perp = np.where(s.length < ROUND * s.width, along, PERP_PX)
    a = s.axis
    n = np.stack([-a[..., 1], a[..., 0]], axis=-1)
    return np.stack([a / along[..., None], n / perp[..., None]], axis=-2)


def _project(cam: Camera, rvec: np.ndarray, centre: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, ...]:
    """(S, 3) points -> pixels (S, 2), d pixels / d rotation vector (S, 2, 3), d pixels / d point (S, 2, 3)
    (minus that: / d camera centre), depth (S,)."""
    obj = (X - centre).reshape(-1, 1, 3)
    uv, J = cv2.projectPoints(obj, rvec, np.zeros(3), cam.K, cam.dist)
    J = J.reshape(len(X), 2, -1)
    R = cv2.Rodrigues(rvec)[0]
    return uv.reshape(-1, 2), J[..., :3], J[..., 3:6] @ R, (X - centre) @ R[2]


class RigModel:
    """Cameras 1..N-1's poses as parameters: camera 1's rotation vector and its direction from camera 0 (two
    angles, the baseline's length kept), every other camera's rotation vector and centre."""

    def __init__(self, cameras: Sequence[Camera]) -> None:
        self.start = list(cameras)
        self.c0 = cameras[0].centre.copy()
        base = cameras[1].centre - self.c0
        self.baseline = float(np.linalg.norm(base))
        self.u0 = base / self.baseline
        e1 = np.cross(self.u0, [0.0, 1.0, 0.0])
        if np.linalg.norm(e1) < 1e-6:
            e1 = np.cross(self.u0, [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        self.E = np.stack([e1, np.cross(self.u0, e1)], axis=1)  # (3, 2)
        self.size = 5 + 6 * (len(cameras) - 2)

    def x0(self) -> np.ndarray:
        parts = [self.start[1].rvec, np.zeros(2)] + [np.r_[c.rvec, c.centre] for c in self.start[2:]]
        return np.concatenate(parts)

    def poses(self, x: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        """Each camera's rotation vector, centre and d centre / d its position parameters (3, 2 or 3)."""
        rv = [self.start[0].rvec, x[0:3]]
        w = self.u0 + self.E @ x[3:5]
        nw = float(np.linalg.norm(w))
        u = w / nw
        centres = [self.c0, self.c0 + self.baseline * u]
        dc = [np.zeros((3, 0)), self.baseline * (np.eye(3) - np.outer(u, u)) / nw @ self.E]
        for k in range(2, len(self.start)):
            o = 5 + 6 * (k - 2)
            rv.append(x[o:o + 3])
            centres.append(x[o + 3:o + 6])
            dc.append(np.eye(3))
        return rv, centres, dc

    def cameras(self, x: np.ndarray) -> list[Camera]:
        rv, centres, _ = self.poses(x)
        out = [self.start[0]]
        for c, r, C in zip(self.start[1:], rv[1:], centres[1:], strict=True):
            R = cv2.Rodrigues(r)[0]
            out.append(Camera(c.name, c.width, c.height, c.K, c.dist, R, -R @ C))
        return out

    def columns(self, k: int) -> slice:
        return slice(0, 5) if k == 1 else slice(5 + 6 * (k - 2), 11 + 6 * (k - 2))

    def evaluate(self, s: Sightings, x: np.ndarray, jac: bool) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """Normalised residuals (S*V*2,) at every sighting's best point for the rig `x`, their Jacobian with the
        points eliminated (S*V*2, P), and the points (S, 3)."""
        rv, centres, dc = self.poses(x)
        cams = self.cameras(x)
        seen, W = s.seen, _weights(s)
        S, V = seen.shape
        X = triangulate_points(cams, np.moveaxis(np.where(seen[..., None], s.centre, np.nan), 1, 0))
        X = np.where(np.isfinite(X), X, 0.0)
        for it in range(GAUSS_NEWTON + 1):
            r = np.zeros((S, V, 2))
            Jx = np.zeros((S, V, 2, 3))
            Jc = np.zeros((S, V, 2, self.size)) if jac and it == GAUSS_NEWTON else None
            for v, cam in enumerate(cams):
                uv, dr, dx, depth = _project(cam, rv[v], centres[v], X)
                ok = seen[:, v] & (depth > 0.05) & np.isfinite(uv).all(-1)
                Wv = W[:, v]
                r[:, v] = np.where(ok[:, None], np.einsum("sij,sj->si", Wv, np.nan_to_num(uv - s.centre[:, v])), 0.0)
                Jx[:, v] = np.where(ok[:, None, None], Wv @ dx, 0.0)
                if Jc is not None and v > 0:
                    block = np.concatenate([dr, -dx @ dc[v]], axis=-1)
                    Jc[:, v, :, self.columns(v)] = np.where(ok[:, None, None], Wv @ block, 0.0)
            Jxs = Jx.reshape(S, 2 * V, 3)
            H = np.einsum("sri,srj->sij", Jxs, Jxs) + 1e-9 * np.eye(3)
            if it < GAUSS_NEWTON:
                g = np.einsum("sri,sr->si", Jxs, r.reshape(S, 2 * V))
                X = X - np.linalg.solve(H, g[..., None])[..., 0]
        if Jc is None:
            return r.ravel(), None, X
        Jcs = Jc.reshape(S, 2 * V, self.size)
        reduced = Jcs - Jxs @ np.linalg.solve(H, np.einsum("sri,srp->sip", Jxs, Jcs))
        return r.ravel(), reduced.reshape(-1, self.size), X


@dataclass
class ViewError:
    """One camera's errors over the sightings it saw: from each fabric's centre to its 3-D point's image
    (pixels; with two views nearly all of it is along the fabric: two planes always meet)."""

    median_px: float
    rms_px: float  # within OUTLIER_PX
    outliers: int
    count: int


@dataclass
class Refined:
    cameras: list[Camera]  # the refined rig (in the sightings' order)
    before: dict[str, ViewError]
    after: dict[str, ViewError]
    turned_deg: dict[str, float]  # how far each camera's pose moved
    moved_cm: dict[str, float]
    std_deg: dict[str, float]  # the refined pose's predicted uncertainty (1 sigma, worst axis)
    std_cm: dict[str, float]
    points: np.ndarray  # the sightings' 3-D points, refined rig
    seconds: float


def view_errors(cams: Sequence[Camera], s: Sightings, X: np.ndarray) -> dict[str, ViewError]:
    out = {}
    for v, cam in enumerate(cams):
        ok = s.seen[:, v]
        e = np.linalg.norm(cam.project(X[ok]) - s.centre[ok, v], axis=-1)
        e = np.where(np.isfinite(e), e, np.inf)
        inl = e <= OUTLIER_PX
        out[cam.name] = ViewError(float(np.median(e)) if len(e) else float("nan"),
                                  float(np.sqrt(np.mean(e[inl] ** 2))) if inl.any() else float("nan"),
                                  int((~inl).sum()), int(ok.sum()))
    return out


def refine(cameras: Sequence[Camera], s: Sightings, iterations: int = 50, progress: Progress = _quiet) -> Refined:
    """Cameras 1..N-1 moved to make the sightings agree (module docstring); RefineError where the log's
    sightings are too few or too alike to pin them, or the result is poor."""
    started = time.perf_counter()
    _enough(cameras, s)
    model = RigModel(cameras)
    x = model.x0()
    progress(f"refining {', '.join(c.name for c in cameras[1:])} from {len(s)} sightings in {s.sets} frame sets "
             f"({cameras[0].name} fixed, baseline {cameras[0].name}-{cameras[1].name} "
             f"{model.baseline:.3f} m kept)")
    _check_spread(model.evaluate(s, x, False)[2], s)
    scale, use, kept = 1.0, s, np.ones(len(s), dtype=bool)

    def evaluate(x: np.ndarray, jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        r, J, _ = model.evaluate(use, x, jac)
        return r / scale, (J / scale if J is not None else None)

    steps: list[float] = []

    def said(_: int, cost: float) -> None:
        steps.append(cost)

    # rounds: the residuals' own scale (robust: their median), then Levenberg-Marquardt at it. A bumped rig's
    # residuals are the bump's, so the next round, nearer, measures them again, and from then on leaves out
    # the sightings beyond TRIM times the scale (another member's blob, a fabric half hidden in one view: the
    # same few pixels frame after frame, which a Huber loss alone still lets pull by a degree along the
    # rig's weakest direction), until neither the scale nor the sightings kept change
    for round_ in range(1, ROUNDS + 1):
        r = model.evaluate(s, x, False)[0]
        norms = np.hypot(r[0::2], r[1::2]).reshape(len(s), -1)
        new = max(float(np.median(norms[s.seen])) / MEDIAN_NORM, MIN_SCALE)
        keep = (norms <= TRIM * new).all(axis=1) if round_ > 1 else kept
        if round_ > 1 and abs(new / scale - 1) < 0.1 and (keep == kept).all():
            break
        scale, kept = new, keep
        use = s.subset(kept)
        _enough(cameras, use)
        steps.clear()
        x = huber_lm(evaluate, x, HUBER, iterations, progress=said)
        progress(f"round {round_}: residual scale {scale:.3f} (of the sightings' assumed errors), "
                 f"{int((~kept).sum())} sightings left out; {len(steps)} steps" +
                 (f", cost {steps[-1]:.1f}" if steps else ""))
    before = view_errors(cameras, s, model.evaluate(s, model.x0(), False)[2])
    r, J = evaluate(x, True)
    X = model.evaluate(s, x, False)[2]
    assert J is not None
    out = model.cameras(x)
    after = view_errors(out, s, X)
    # the pose's uncertainty: the Huber-weighted normal matrix's inverse (the residuals in units of their scale)
    w = huber_weights(r, HUBER)
    cov = np.linalg.pinv(J.T @ (J * w[:, None]))
    dc = model.poses(x)[2]
    std_deg, std_cm, turned, moved = {}, {}, {}, {}
    for k in range(1, len(cameras)):
        sl = model.columns(k)
        c = cov[sl, sl]
        std_deg[out[k].name] = float(np.degrees(np.sqrt(max(np.linalg.eigvalsh(c[:3, :3]).max(), 0.0))))
        cc = dc[k] @ c[3:, 3:] @ dc[k].T
        std_cm[out[k].name] = float(100 * np.sqrt(max(np.linalg.eigvalsh(cc).max(), 0.0)))
        turned[out[k].name] = rotation_error_deg(out[k].R, cameras[k].R)
        moved[out[k].name] = float(100 * np.linalg.norm(out[k].centre - cameras[k].centre))
    result = Refined(out, before, after, turned, moved, std_deg, std_cm, X, time.perf_counter() - started)
    _check_result(result)
    return result


def _enough(cameras: Sequence[Camera], s: Sightings) -> None:
    counts = {c.name: int((s.seen[:, v] & (s.seen.sum(axis=1) >= 2)).sum()) for v, c in enumerate(cameras)}
    few = {n: k for n, k in list(counts.items())[1:] if k < MIN_SIGHTINGS}
    if few:
        n, k = min(few.items(), key=lambda kv: kv[1])
        raise RefineError(f"{n}: {k} sightings (a fabric {n} saw whole at a moment another camera saw it too) in "
                          f"{s.sets} frame sets, at least {MIN_SIGHTINGS} are needed: record a longer take (10 s or "
                          "more) in which the actor moves about where every camera sees the fabrics")


def _check_spread(X: np.ndarray, s: Sightings) -> None:
    """Sightings that repeat a few places (an actor standing still) or lie along a plane or a line cannot pin a
    camera's pose, however many: refuse them before fitting noise."""
    ok = np.isfinite(X).all(-1)
    cells = {tuple(c) for c in np.floor(X[ok] / PLACE_M).astype(int)}
    extent = np.sqrt(np.maximum(np.linalg.eigvalsh(np.cov(X[ok].T)), 0.0)) * 2 if ok.sum() > 3 else np.zeros(3)
    box = " x ".join(f"{e:.2f}" for e in sorted(extent, reverse=True))
    if len(cells) < MIN_PLACES or extent.min() < 0.1:
        raise RefineError(f"the fabrics' sightings fill only {len(cells)} cells of 10 cm (at least {MIN_PLACES} are "
                          f"needed) within a {box} m box (2 std): the actor barely moved, or moved in one plane; "
                          "record a take in which the actor steps about, turns and moves arms and legs out and "
                          "forward, everywhere the cameras see")


def _check_result(res: Refined) -> None:
    loose = {n: (d, res.std_cm[n]) for n, d in res.std_deg.items() if d > MAX_STD_DEG or res.std_cm[n] > MAX_STD_CM}
    if loose:
        n, (d, cm) = next(iter(loose.items()))
        raise RefineError(f"{n}: the take pins its pose only to +-{d:.2f} deg and {cm:.1f} cm (at most {MAX_STD_DEG} "
                          f"deg and {MAX_STD_CM} cm are needed): the fabrics were seen in too few places or along "
                          "too few directions; record a longer take, the actor moving about the whole space the "
                          "cameras share")
    far = {n: (d, res.moved_cm[n]) for n, d in res.turned_deg.items()
           if d > MAX_TURN_DEG or res.moved_cm[n] > 100 * MAX_MOVE_M}
    if far:
        n, (d, cm) = next(iter(far.items()))
        raise RefineError(f"{n}: the refinement would turn it {d:.1f} deg and move it {cm:.0f} cm (more than "
                          f"{MAX_TURN_DEG:g} deg or {100 * MAX_MOVE_M:g} cm is not a bump): calibrate the rig again "
                          "(python -m cameras.calibrate cameras)")
    poor = {n: e.median_px for n, e in res.after.items() if not e.median_px <= MAX_MEDIAN_PX}
    if poor:
        n, e = max(poor.items(), key=lambda kv: kv[1])
        raise RefineError(f"{n}: the refined rig still misses the fabrics by {e:.1f} px (median; "
                          f"at most {MAX_MEDIAN_PX} px): the views' fabrics disagree for another reason (lenses, "
                          "frames of other moments, misidentified colours); calibrate the rig again")


# -- command line ---------------------------------------------------------------------------------------------
def summary(res: Refined, s: Sightings) -> list[str]:
    lines = ["camera  sightings  median px (before -> after)  RMS px within 20 (before -> after)  "
             "turned deg  moved cm  +- deg  +- cm"]
    for cam in res.cameras:
        b, a = res.before[cam.name], res.after[cam.name]
        tail = (f"{res.turned_deg[cam.name]:10.2f}  {res.moved_cm[cam.name]:8.1f}  {res.std_deg[cam.name]:6.3f}"
                f"  {res.std_cm[cam.name]:5.2f}") if cam.name in res.turned_deg else "     fixed"
        lines.append(f"{cam.name:6}  {a.count:9d}  {b.median_px:12.2f} -> {a.median_px:5.2f}{'':14}"
                     f"{b.rms_px:8.2f} -> {a.rms_px:5.2f}  {tail}")
    return lines


EPILOG = """\
Steps: record a take with every camera (python -m launch two_cameras.yaml cameras:=cameras.yaml record:=true
out:=runs/take; 10-30 s of the actor moving about, arms and legs out, turning), then
  python -m cameras.refine --log runs/take/session.mcap --cameras cameras.yaml --out cameras_refined.yaml
and run with cameras:=cameras_refined.yaml. It prints each camera's reprojection error of the fabrics before and after,
how far its pose moved and how surely the take pins it. Any refusal (a missing or unreadable log, a camera
without frames in it, too few sightings, an actor that barely moved, a poor or far-off result) is one line
and exit status 2; nothing is written then (the file is written whole or not at all)."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m cameras.refine", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    ap.add_argument("--log", required=True, help="the run's log: session.mcap (record:=true), a split set or its folder")
    ap.add_argument("--cameras", type=Path, required=True, help="the cameras.yaml that run used")
    ap.add_argument("--out", type=Path, required=True, help="the refined cameras.yaml to write (not the input)")
    ap.add_argument("--views", nargs="+", metavar="NAME", help="the cameras to use, the first fixed (default: every "
                    "camera of --cameras, in its order)")
    return ap


def run(ns: argparse.Namespace) -> int:
    if ns.out.resolve() == ns.cameras.resolve():
        raise RefineError(f"--out {ns.out} is the input: write the refined rig beside it (e.g. cameras_refined.yaml) "
                          "and keep the calibration")
    rig = load_cameras(ns.cameras)
    names = ns.views or list(rig)
    unknown = [n for n in names if n not in rig]
    if unknown or len(set(names)) != len(names) or len(names) < 2:
        raise RefineError(f"--views {' '.join(names)}: name two or more distinct cameras of {ns.cameras} "
                          f"({', '.join(rig)})")
    cams = [rig[n] for n in names]
    s = read_sightings(ns.log, cams, say)
    res = refine(cams, s, progress=say)
    for line in summary(res, s):
        say(line)
    refined = {c.name: c for c in res.cameras}
    out = [refined.get(n, c) for n, c in rig.items()]
    rms = {n: e for n, e in load_rms(ns.cameras).items() if e is not None}
    try:
        save_cameras(ns.out, out, rms, header=f"refined by python -m cameras.refine from {ns.log} ({len(s)} "
                     f"sightings; {', '.join(names[1:])} moved, {names[0]} and every lens as in {ns.cameras}; "
                     "rms_px: the board calibration's)")
    except OSError as exc:
        raise RefineError(f"{ns.out}: cannot write ({exc.strerror}); check the folder") from None
    say(f"wrote {ns.out} ({res.seconds:.1f} s)")
    return 0


def say(line: str) -> None:
    print(line, flush=True)


def main(argv: list[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    cv2.setNumThreads(1)
    try:
        return run(ns)
    except RigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
