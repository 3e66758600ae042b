"""Accuracy against the fake camera's ground truth: per-member angle errors.

Used by the evaluator node (summary.json), the accuracy benchmark and tests.
An identity swap is counted when a member's solved angle is closer to the
true angle of another member of the same colour than to its own, by a clear
margin (both visible, errors over 30 degrees).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from body.model import BodyModel, wrap


@dataclass
class AccuracyTracker:
    body: BodyModel
    errors: dict[str, list[float]] = field(default_factory=dict)
    occluded_errors: list[float] = field(default_factory=list)
    missing: dict[str, int] = field(default_factory=dict)
    swaps: int = 0
    frames: int = 0

    def update(self, truth_abs: dict[str, float], solved_abs: dict[str, float | None],
               occluded: list[str] | None = None) -> None:
        self.frames += 1
        occluded = occluded or []
        for name, m in self.body.members.items():
            if m.colour is None or name not in truth_abs:
                continue
            s = solved_abs.get(name)
            if s is None:
                self.missing[name] = self.missing.get(name, 0) + 1
                continue
            err = abs(wrap(s - truth_abs[name]))
            self.errors.setdefault(name, []).append(err)
            if name in occluded:
                self.occluded_errors.append(err)
            elif err > 30:
                twins = [n for n, o in self.body.members.items() if o.colour == m.colour and n != name]
                if any(abs(wrap(s - truth_abs[t])) < 10 for t in twins if t in truth_abs):
                    self.swaps += 1

    def report(self) -> dict[str, object]:
        per = {}
        for name, errs in self.errors.items():
            a = np.array(errs)
            per[name] = {"mean": round(float(a.mean()), 3), "p95": round(float(np.percentile(a, 95)), 3),
                         "max": round(float(a.max()), 3), "missing": self.missing.get(name, 0)}
        every = np.concatenate([np.array(v) for v in self.errors.values()]) if self.errors else np.zeros(1)
        return {
            "frames": self.frames,
            "mean_deg": round(float(every.mean()), 3),
            "p95_deg": round(float(np.percentile(every, 95)), 3),
            "max_deg": round(float(every.max()), 3),
            "identity_swaps": self.swaps,
            "frames_member_missing": int(sum(self.missing.values())),
            "occluded_max_deg": round(max(self.occluded_errors), 3) if self.occluded_errors else None,
            "members": per,
        }
