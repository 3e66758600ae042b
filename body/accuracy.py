"""Accuracy against ground truth: per-member angle errors, coverage and identity swaps.

Used by the evaluator nodes (2-D and 3-D: summary.json), the accuracy benchmarks and
tests, so it lives with the body model rather than in either node. Its figures are
the ones a user judges a capture by (in 3-D, `update3d`: the angle between the solved
and the true direction, every marked member visible):

- a member-frame counts only where its truth is *visible*: at least
  `VISIBLE_SHARE` of the member's length on screen (a shin pointing at the lens
  has no 2-D direction to get right);
- `coverage`: the share of visible member-frames given an angle with
  `conf >= CONFIDENT`. A member solved as nothing is uncovered, so an empty
  solution reads as coverage 0 with no error figures (None), never as perfect;
- `gross_pct`: errors over `GROSS_DEG` among the visible member-frames that got
  an angle; `confident_gross_pct` counts only those given with `conf >= CONFIDENT`
  (a flipped limb must not be confident);
- an identity swap: a member's angle closer to the truth of another member of
  the same colour than to its own, by a clear margin (over 30 degrees off its
  own, within 10 of the twin's).

Memory stays bounded over any run length: errors go into fixed histograms
(0.01 degree bins), not lists.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from body.model import BodyModel, wrap

VISIBLE_SHARE = 0.45
CONFIDENT = 0.5
GROSS_DEG = 45.0
BIN_DEG = 0.01
BINS = int(180 / BIN_DEG) + 1


@dataclass
class ErrorStats:
    """Running statistics of one member's errors: count, sum, max and a histogram for percentiles."""

    hist: np.ndarray = field(default_factory=lambda: np.zeros(BINS, np.int64))
    count: int = 0
    total: float = 0.0
    worst: float = 0.0
    gross: int = 0
    confident_gross: int = 0

    def add(self, err: float, confident: bool) -> None:
        self.hist[min(int(err / BIN_DEG), BINS - 1)] += 1
        self.count += 1
        self.total += err
        self.worst = max(self.worst, err)
        if err > GROSS_DEG:
            self.gross += 1
            self.confident_gross += confident

    def merge(self, other: ErrorStats) -> None:
        self.hist += other.hist
        self.count += other.count
        self.total += other.total
        self.worst = max(self.worst, other.worst)
        self.gross += other.gross
        self.confident_gross += other.confident_gross

    def percentile(self, q: float) -> float:
        rank = q / 100 * (self.count - 1)
        return float(np.searchsorted(np.cumsum(self.hist), rank, side="right")) * BIN_DEG


@dataclass
class MemberTally:
    errors: ErrorStats = field(default_factory=ErrorStats)
    visible: int = 0  # member-frames whose truth is visible
    covered: int = 0  # ... that got an angle with conf >= CONFIDENT
    missing: int = 0  # ... that got no angle at all
    swaps: int = 0


def _r(x: float | None) -> float | None:
    return None if x is None else round(float(x), 3)


@dataclass
class AccuracyTracker:
    body: BodyModel
    members: dict[str, MemberTally] = field(default_factory=dict)
    occluded_max: float | None = None
    frames: int = 0

    def update(self, truth_abs: dict[str, float | None], solved_abs: dict[str, float | None],
               occluded: list[str] | None = None, conf: dict[str, float] | None = None,
               visible: dict[str, float] | None = None) -> None:
        """One frame. `conf` absent: every solved member counts as confident; `visible` absent: all visible."""
        self._frame(truth_abs, solved_abs, conf, lambda s, t: abs(wrap(s - t)), occluded or [], visible or {})

    def update3d(self, truth: dict[str, Sequence[float] | None], solved: dict[str, Sequence[float] | None],
                 conf: dict[str, float]) -> None:
        """One frame set of 3-D directions (unit vectors, world frame); every marked member is visible."""
        self._frame(truth, solved, conf, angle_deg, [], {})

    def _frame(self, truth: dict[str, Any], solved: dict[str, Any], conf: dict[str, float] | None,
               error: Callable[[Any, Any], float], occluded: list[str], visible: dict[str, float]) -> None:
        self.frames += 1
        for name, m in self.body.members.items():
            t = truth.get(name)
            if m.colour is None or t is None or visible.get(name, 1.0) < VISIBLE_SHARE:
                continue
            tally = self.members.setdefault(name, MemberTally())
            tally.visible += 1
            s = solved.get(name)
            if s is None:
                tally.missing += 1
                continue
            confident = conf is None or conf.get(name, 0.0) >= CONFIDENT
            tally.covered += confident
            err = error(s, t)
            tally.errors.add(err, confident)
            if name in occluded:
                self.occluded_max = max(self.occluded_max or 0.0, err)
            elif err > 30:
                twins = [n for n, o in self.body.members.items() if o.colour == m.colour and n != name]
                if any(truth.get(w) is not None and error(s, truth[w]) < 10 for w in twins):
                    tally.swaps += 1

    def merge(self, other: AccuracyTracker) -> None:
        """Add another run's tallies: figures over several clips pooled, not averaged."""
        self.frames += other.frames
        if other.occluded_max is not None:
            self.occluded_max = max(self.occluded_max or 0.0, other.occluded_max)
        for name, t in other.members.items():
            mine = self.members.setdefault(name, MemberTally())
            mine.errors.merge(t.errors)
            mine.visible += t.visible
            mine.covered += t.covered
            mine.missing += t.missing
            mine.swaps += t.swaps

    @staticmethod
    def _figures(e: ErrorStats, visible: int, covered: int) -> dict[str, float | None]:
        measured = e.count > 0
        return {
            "mean": _r(e.total / e.count) if measured else None,
            "p95": _r(e.percentile(95)) if measured else None,
            "max": _r(e.worst) if measured else None,
            "gross_pct": _r(100 * e.gross / e.count) if measured else None,
            "confident_gross_pct": _r(100 * e.confident_gross / e.count) if measured else None,
            "coverage": _r(covered / visible) if visible else None,
        }

    def report(self) -> dict[str, object]:
        every = ErrorStats()
        per = {}
        for name, t in self.members.items():
            every.merge(t.errors)
            per[name] = {**self._figures(t.errors, t.visible, t.covered), "missing": t.missing, "swaps": t.swaps}
        visible = sum(t.visible for t in self.members.values())
        covered = sum(t.covered for t in self.members.values())
        f = self._figures(every, visible, covered)
        return {
            "frames": self.frames,
            "mean_deg": f["mean"], "p95_deg": f["p95"], "max_deg": f["max"],
            "gross_pct": f["gross_pct"], "confident_gross_pct": f["confident_gross_pct"],
            "coverage": f["coverage"] if visible else 0.0,
            "identity_swaps": sum(t.swaps for t in self.members.values()),
            "frames_member_missing": sum(t.missing for t in self.members.values()),
            "occluded_max_deg": _r(self.occluded_max),
            "members": per,
        }


def angle_deg(a: Sequence[float], b: Sequence[float]) -> float:
    """The angle between two 3-D directions, degrees."""
    u, v = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    c = float(u @ v) / max(float(np.linalg.norm(u) * np.linalg.norm(v)), 1e-12)
    return float(np.degrees(np.arccos(min(1.0, max(-1.0, c)))))


def describe(report: dict) -> str:
    """The report in one line (the launcher's summary, the evaluator's log)."""
    def deg(key: str) -> str:
        v = report.get(key)
        return "-" if v is None else f"{v:.2f}"
    return (f"over {report['frames']} frames: mean {deg('mean_deg')} deg, p95 {deg('p95_deg')}, "
            f"max {deg('max_deg')}, gross {deg('gross_pct')} %, coverage {100 * report['coverage']:.1f} %, "
            f"identity swaps {report['identity_swaps']}, member-frames missing {report['frames_member_missing']}")
