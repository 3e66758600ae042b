"""Gaps filled in an offline run's motion files, as a mocap tool fills them: a member unsure for a moment between
two sure frames (hidden, lost to a rival blob, one camera's guess) is drawn between their angles or directions,
its `conf` left as unsure as it was. Only files written after the clip's end can know the next sure frame: the
live messages go out as solved.

Used by the 2-D skeleton (`nodes/skeleton/bothways.py`, after the both-ways merge) and, in 3-D, by pose3d's
files and render's motion.glb, so it lives with the body model rather than in either node. Measured: the 2-D
corpus both ways 17.65 -> 15.30 deg mean (gaps up to 2 s: the solver's own guesses there were 34-66 deg off); 3-D
(bench/pose3d.py's clips, F2 tables) plain 3.525 -> 3.520, hard 11.77 -> 11.28 (up to 1 s; 2 s: hard 11.76 and
with F1 tables identity swaps 3 -> 7, a member hidden 1-2 s while the actor turns more than half round).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from body.model import BodyModel, wrap

SURE = 0.5  # a member's conf from which its angle or direction is an end of a gap (what a user reads as sure)
GAP_S = 2.0  # 2-D: the longest gap between sure frames drawn across (corpus: 0.7 s worse, 5 s within 0.1 deg)
GAP3D_S = 1.0  # 3-D: the same (see above)
PARALLEL = 1e-9  # sin of the angle between a gap's ends below which they are the same or opposite directions

Vec3 = tuple[float, float, float]


def gap_frames(sure: np.ndarray, t: np.ndarray, gap_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frames not `sure` that lie between two sure ones at most `gap_s` apart (by `t`, seconds), with those
    two: (frames, the sure one before, the sure one after)."""
    frames = np.arange(len(t))
    ends = np.flatnonzero(sure)
    after = np.searchsorted(ends, frames)  # the first sure frame at or after each frame
    inside = (after > 0) & (after < len(ends))
    i, lo, hi = frames[inside], ends[after[inside] - 1], ends[after[inside]]
    keep = (lo < i) & (t[hi] - t[lo] <= gap_s)
    return i[keep], lo[keep], hi[keep]


def fill_angles(angle: np.ndarray, conf: np.ndarray, t: np.ndarray, gap_s: float = GAP_S) -> np.ndarray:
    """(T,) angles in degrees (NaN: none) with the gaps drawn the shorter way round, by time."""
    out = np.array(angle, dtype=np.float64)
    i, lo, hi = gap_frames(np.isfinite(out) & (conf >= SURE), t, gap_s)
    turn = np.array([wrap(d) for d in out[hi] - out[lo]])
    out[i] = [wrap(a) for a in out[lo] + turn * (t[i] - t[lo]) / (t[hi] - t[lo])]
    return out


def fill_directions(direction: np.ndarray, conf: np.ndarray, t: np.ndarray, gap_s: float = GAP3D_S
                    ) -> np.ndarray:
    """(T, M, 3) unit directions (NaN: none), conf (T, M): each member's gaps drawn along the great circle between
    their ends, by time. A gap whose ends point opposite ways has no shorter way round: left alone."""
    out = np.array(direction, dtype=np.float64)
    for m in range(out.shape[1]):
        d = out[:, m]
        i, lo, hi = gap_frames(np.isfinite(d).all(-1) & (conf[:, m] >= SURE), t, gap_s)
        if not len(i):
            continue
        a = d[lo] / np.linalg.norm(d[lo], axis=-1, keepdims=True)
        b = d[hi] / np.linalg.norm(d[hi], axis=-1, keepdims=True)
        w = np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0))
        f = ((t[i] - t[lo]) / (t[hi] - t[lo]))[:, None]
        s = np.sin(w)[:, None]
        turned = s[:, 0] > PARALLEL
        with np.errstate(invalid="ignore", divide="ignore"):
            mid = np.where(turned[:, None], (np.sin((1 - f) * w[:, None]) * a + np.sin(f * w[:, None]) * b) / s, a)
        same = turned | (w < 0.5 * np.pi)  # parallel ends: that direction; opposite ones: left alone
        d[i[same]] = mid[same] / np.linalg.norm(mid[same], axis=-1, keepdims=True)
    return out


def fill_members(body: BodyModel, names: Sequence[str], direction: np.ndarray, conf: np.ndarray,
                 stamps_ns: Sequence[int], gap_s: float = GAP3D_S) -> np.ndarray:
    """`fill_directions` over a take's members (`names`, the columns): the marked ones filled, one without a
    marker (the head) given its father's, as the 3-D solver says it."""
    col = {n: k for k, n in enumerate(names)}
    marked = [col[n] for n in names if body.members[n].colour is not None]
    out = np.array(direction, dtype=np.float64)
    t = np.asarray(stamps_ns, dtype=np.float64) / 1e9
    out[:, marked] = fill_directions(out[:, marked], np.asarray(conf)[:, marked], t, gap_s)
    for n in body.order:
        father = body.members[n].father
        if n in col and body.members[n].colour is None and father in col:
            out[:, col[n]] = out[:, col[father]]
    return out


class _Member(Protocol):
    name: str
    direction: Vec3 | None
    conf: float


class _Header(Protocol):
    stamp_ns: int


class _Pose(Protocol):  # a BodyPose3d message, read only (body/ does not depend on messages/)
    header: _Header
    members: Sequence[_Member]


def filled_directions(body: BodyModel, poses: Sequence[_Pose], gap_s: float = GAP3D_S) -> list[dict[str, Vec3 | None]]:
    """Each frame set's member directions (`/body/pose3d` messages) with the gaps filled (`fill_members`)."""
    names = list(body.order)
    col = {n: k for k, n in enumerate(names)}
    direction = np.full((len(poses), len(names), 3), np.nan)
    conf = np.zeros((len(poses), len(names)))
    for f, pose in enumerate(poses):
        for m in pose.members:
            if m.name in col:
                conf[f, col[m.name]] = m.conf
                if m.direction is not None:
                    direction[f, col[m.name]] = m.direction
    filled = fill_members(body, names, direction, conf, [p.header.stamp_ns for p in poses], gap_s)
    return [{n: vec3(filled[f, k]) for n, k in col.items()} for f in range(len(poses))]


def vec3(v: np.ndarray) -> Vec3 | None:
    """A direction as the files take it; None where NaN (never seen)."""
    return (float(v[0]), float(v[1]), float(v[2])) if np.isfinite(v).all() else None
