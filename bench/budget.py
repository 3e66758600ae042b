"""Where the corpus's error comes from (`make bench-accuracy`'s error budget): each visible member-frame of a run
sorted by what happened to its fabric on the way through segment -> components -> skeleton, with the error it
left. A mean says how far off the solver is; this says which stage to work on next (session 18: a quarter of the
calibrated error was fabrics segmented and found as blobs that the solver did not take, mostly actors on the
floor with the torso hidden).

The truth of where each member's fabric is comes from the clip drawn plain (`bench.corpus.plain_fabrics`), each
colour's pixels split between that colour's two members by which member's segment they lie nearer.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from body.accuracy import CONFIDENT, GROSS_DEG
from body.model import BodyModel, Segment, wrap
from messages import MarkerBox

HIDDEN_PX = 20  # a member with fewer of its own fabric pixels drawn than this has its fabric hidden
SEGMENTED = 0.7  # ... and one whose fabric pixels are labelled its colour less often than this was not segmented
BUCKETS = ("sure, right", "sure, wrong (> 45 deg)", "taken, unsure", "not taken: fabric hidden",
           "not taken: not segmented", "not taken: blob found", "not taken: no blob of its own", "no angle")


def member_pixels(body: BodyModel, masks: dict[str, np.ndarray], segments: dict[str, Segment]
                  ) -> dict[str, np.ndarray]:
    """Each marked member's own fabric pixels, (N, 2) x, y: its colour's `masks` pixels nearer its segment than
    the other members of that colour."""
    out: dict[str, np.ndarray] = {}
    for colour, mask in masks.items():
        members = [n for n, m in body.members.items() if m.colour == colour and n in segments]
        ys, xs = np.nonzero(mask)
        if not members or not len(xs):
            out.update((n, np.zeros((0, 2), np.int64)) for n in members)
            continue
        pts = np.stack([xs, ys], axis=1)
        nearest = np.stack([_to_segment(pts.astype(np.float64), segments[n]) for n in members]).argmin(axis=0)
        out.update((n, pts[nearest == k].astype(np.int64)) for k, n in enumerate(members))
    return out


def _to_segment(pts: np.ndarray, seg: Segment) -> np.ndarray:
    a, b = np.asarray(seg.joint), np.asarray(seg.end)
    d = b - a
    t = np.clip((pts - a) @ d / max(float(d @ d), 1e-9), 0.0, 1.0)
    return np.linalg.norm(pts - (a + t[:, None] * d), axis=1)


def bucket(member: str, label: int, angle: float | None, truth: float, conf: float, assigned: dict[str, int],
           boxes: Sequence[MarkerBox], colour: str, labels: np.ndarray, own: np.ndarray) -> tuple[str, float | None]:
    """What happened to one visible member in one frame, and its error (None: no angle)."""
    if angle is None:
        return "no angle", None
    err = abs(wrap(angle - truth))
    if member in assigned:
        if conf < CONFIDENT:
            return "taken, unsure", err
        return ("sure, right" if err <= GROSS_DEG else "sure, wrong (> 45 deg)"), err
    if len(own) < HIDDEN_PX:
        return "not taken: fabric hidden", err
    if float((labels[own[:, 1], own[:, 0]] == label).mean()) < SEGMENTED:
        return "not taken: not segmented", err
    on = np.zeros(labels.shape, np.uint8)
    on[own[:, 1], own[:, 0]] = 1
    on = cv2.dilate(on, np.ones((5, 5), np.uint8))
    h, w = labels.shape
    found = any(b.colour == colour and on[min(h - 1, max(0, int(b.centroid[1]))), min(w - 1, max(0, int(b.centroid[0])))]
                for b in boxes)
    return ("not taken: blob found" if found else "not taken: no blob of its own"), err


@dataclass
class Budget:
    """Member-frames and error summed per bucket."""

    count: dict[str, int] = field(default_factory=lambda: dict.fromkeys(BUCKETS, 0))
    error: dict[str, float] = field(default_factory=lambda: dict.fromkeys(BUCKETS, 0.0))

    def add(self, name: str, err: float | None) -> None:
        self.count[name] += 1
        self.error[name] += err or 0.0

    def merge(self, other: Budget) -> None:
        for k in BUCKETS:
            self.count[k] += other.count[k]
            self.error[k] += other.error[k]

    def rows(self) -> list[list[object]]:
        """Per bucket: member-frames, their share, mean error, share of all the error (the mean's)."""
        frames, total = max(1, sum(self.count.values())), max(1e-9, sum(self.error.values()))
        return [[k, n, f"{100 * n / frames:.1f}", f"{self.error[k] / n:.1f}" if n and k != "no angle" else "-",
                 f"{100 * self.error[k] / total:.1f}" if k != "no angle" else "-"] for k, n in self.count.items()]
