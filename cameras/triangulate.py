"""Points and marker axes in 3-D from their images in two or more calibrated views.

Both work in each camera's ideal normalised coordinates (the lens undone first), so the geometry is
linear: a point is the DLT solution (each view's two rows scaled to unit length, which makes the algebraic
error close to the angular one), and a marker's axis is where the planes meet that each view's image
segment spans with its camera's centre: the direction least inclined to every plane's normal (the smallest
singular vector, least squares for N views), placed by the triangulated segment midpoints along it. A fabric
is seen end to end in no two views alike (its ends are cut by folds and occlusion), so its axis, not its
ends, is what views agree on. Arrays take the views first and any batch shape after; NaN marks a view that
did not see it and such a view gets no weight.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cameras.camera import Camera


def _seen(uv: np.ndarray) -> np.ndarray:
    return np.isfinite(uv).all(axis=-1)


def triangulate_points(cameras: Sequence[Camera], uv: np.ndarray) -> np.ndarray:
    """(N views, ..., 2) pixels -> (..., 3) world points; NaN where fewer than two views saw the point."""
    uv = np.asarray(uv, dtype=np.float64)
    if uv.shape[0] != len(cameras):
        raise ValueError(f"{uv.shape[0]} views of points for {len(cameras)} cameras")
    seen = _seen(uv)
    xy = np.stack([cam.normalise(np.where(ok[..., None], pts, 0.0)) for cam, pts, ok in zip(cameras, uv, seen,
                                                                                           strict=True)])
    return triangulate_normalised(cameras, xy, seen)


def triangulate_normalised(cameras: Sequence[Camera], xy: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """`triangulate_points` of points already `normalise`d: (N views, ..., 2) ideal normalised coordinates,
    finite everywhere, and `seen` (N, ...) the views that count. One SVD per point seen twice or more, all of
    them in one batch."""
    xy = np.asarray(xy, dtype=np.float64)
    n = len(cameras)
    if xy.shape[0] != n or seen.shape != xy.shape[:-1]:
        raise ValueError(f"{xy.shape[0]} views of points for {n} cameras")
    P = np.stack([cam.P for cam in cameras]).reshape((n,) + (1,) * (xy.ndim - 2) + (3, 4))
    # each view's two rows x P[2] - P[0], y P[2] - P[1], scaled to unit length: (N, ..., 2, 4)
    r = xy[..., :, None] * P[..., 2:3, :] - P[..., :2, :]
    r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    r = np.where(seen[..., None, None], r, 0.0)
    two = seen.sum(axis=0) >= 2
    out = np.full((*two.shape, 3), np.nan)
    if two.any():
        A = np.moveaxis(r, 0, -3)[two]  # (K, N, 2, 4)
        X = np.linalg.svd(A.reshape(A.shape[0], 2 * n, 4))[2][..., -1, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            out[two] = X[..., :3] / X[..., 3:]
    return out


@dataclass(frozen=True)
class Axis:
    """A marker's axis in the world.

    `direction` is a unit vector oriented from the segments' first end to their second as the first view
    that saw it has them; `point` is on the axis, beside the segments' midpoints. `separation_deg` is the
    angle between the views' planes (two views; an equivalent for N): near 0 the axis lies in an epipolar
    plane and is not determined, whatever the noise. `residual_deg` is how far the planes miss one common
    line (the image noise). Batched inputs give arrays of the batch's shape.
    """

    point: np.ndarray
    direction: np.ndarray
    separation_deg: np.ndarray
    residual_deg: np.ndarray


def segment_planes(camera: Camera, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 2, 2) image segments -> world planes n . X + d = 0 through the camera's centre (n unit, (..., 3))."""
    rays = camera.rays(segments)
    n = np.cross(rays[..., 0, :], rays[..., 1, :])
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    return n, -n @ camera.centre


def triangulate_axis(cameras: Sequence[Camera], segments: np.ndarray,
                     weights: Sequence[float] | np.ndarray | None = None) -> Axis:
    """(N views, ..., 2 ends, 2) pixels -> the axis (NaN where fewer than two views saw the segment)."""
    seg = np.asarray(segments, dtype=np.float64)
    if seg.shape[0] != len(cameras):
        raise ValueError(f"{seg.shape[0]} views of segments for {len(cameras)} cameras")
    seen = _seen(seg).all(axis=-1)  # (N, ...)
    w = np.ones(len(cameras)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = np.where(seen, w.reshape((-1,) + (1,) * (seen.ndim - 1)), 0.0)
    normals, offsets, chords = [], [], []
    for cam, s, ok in zip(cameras, seg, seen, strict=True):
        s = np.where(ok[..., None, None], s, [[0.0, 0.0], [1.0, 1.0]])  # any segment; it has no weight
        n, d = segment_planes(cam, s)
        normals.append(n)
        offsets.append(d)
        rays = cam.rays(s)
        chords.append(rays[..., 1, :] - rays[..., 0, :])
    Nm = np.stack(normals, axis=-2) * np.sqrt(np.moveaxis(w, 0, -1))[..., None]  # (..., N, 3)
    D = np.stack(offsets, axis=-1) * np.sqrt(np.moveaxis(w, 0, -1))  # (..., N)
    _, sv, vt = np.linalg.svd(Nm)
    if sv.shape[-1] < 3:  # two planes always meet in a line: no residual
        sv = np.concatenate([sv, np.zeros((*sv.shape[:-1], 3 - sv.shape[-1]))], axis=-1)
    direction = vt[..., -1, :]
    first = np.argmax(seen, axis=0)  # the first view that saw it fixes the sign
    chord = np.take_along_axis(np.stack(chords), first[None, ..., None], axis=0)[0]
    direction = direction * np.where(np.sum(direction * chord, axis=-1) < 0, -1.0, 1.0)[..., None]
    mid = triangulate_points(cameras, np.where(seen[..., None], seg.mean(axis=-2), np.nan))
    # least squares on the planes, the free coordinate along the axis taken from the midpoints
    A = np.einsum("...ni,...nj->...ij", Nm, Nm) + direction[..., :, None] * direction[..., None, :]
    b = -np.einsum("...ni,...n->...i", Nm, D) + direction * np.sum(direction * np.nan_to_num(mid), axis=-1)[..., None]
    valid = (seen.sum(axis=0) >= 2) & np.isfinite(mid).all(axis=-1)
    # an axis seen once has no system to solve; one in an epipolar plane has no definite place (the tiny ridge)
    A = np.where(valid[..., None, None], A, np.eye(3)) + 1e-12 * np.eye(3)
    b = np.where(valid[..., None], b, 0.0)
    point = np.linalg.solve(A, b[..., None])[..., 0]
    views = np.maximum(w.sum(axis=0), 1e-12)
    separation = np.degrees(np.arccos(np.clip(1 - sv[..., 1] ** 2 * 2 / views, -1.0, 1.0)))
    residual = np.degrees(np.arcsin(np.clip(sv[..., 2] / np.sqrt(views), 0.0, 1.0)))
    nan3 = np.where(valid[..., None], 0.0, np.nan)
    return Axis(point + nan3, direction + nan3, np.where(valid, separation, np.nan), np.where(valid, residual, np.nan))
