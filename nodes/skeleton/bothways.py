"""A clip solved both ways: forward as it streams, backward from its end, each frame taken from the pass that
fits the blobs better around it (offline runs: the skeleton node's `both_ways`; `make bench-accuracy`).

The solver commits each frame on the motion so far. After an occlusion, a fall, or a torso read across its
square blob it can hold a wrong body for a second or more, until the fabrics show plainly again; solved from the
clip's end, those same frames come after the plain ones instead. Each pass's body cost (`Solution.cost`),
averaged over a few frames either side (one frame's is noisy), says which pass to take. Where the two passes put
a member far apart, the member is not sure unless the pass taken fitted clearly better: the passes disagreeing is
a rival that fits about as well, and a wrong answer must not read as sure. Where both passes hold the same
torso, each limb may still come from the pass surer of it (`surer_limbs`): one pass often keeps an arm through
frames where the other, taken for the body as a whole, lost it (corpus both ways: calibrated 12.65 -> 12.32 deg,
coverage 73.7 -> 75.1 %; built-in 16.96 -> 16.81, 69.2 -> 70.0 %).

A member still unsure between two sure frames at most GAP_S apart (hidden, or lost to a rival blob) is then
drawn between them, as a mocap tool fills a gap: the guesses the solver makes alone there are 34-66 deg off on
the corpus, the line between the sure ends less than that; its `conf` stays as unsure as it was.

Live runs cannot wait for the clip's end: they keep the forward pass alone.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from body.gaps import GAP_S, fill_angles
from body.model import BodyModel, wrap
from messages import MarkerBox
from nodes.skeleton.core import SkeletonSolver, Solution

WINDOW = 5  # frames either side whose body costs choose a frame's pass (measured on the corpus: 2 and 10 worse)
APART_DEG = 45.0  # a member the passes put this far apart ...
APART_CONF = 0.4  # ... is this sure at most where both passes fit alike ...
CLEARLY_BETTER = 4.0  # ... and fully sure only where the pass taken costs this much less around the frame
TORSO_AGREE_DEG = 20.0  # passes whose torsos lie this close may give a frame's limbs each ...
SURER_BY = 0.3  # ... from the pass surer of it by this much (its members' conf summed)


PROGRESS_EVERY = 1000  # frames of the backward pass between calls of its `going_on`


def backward(frames: Sequence[tuple[list[MarkerBox], int]], solver: SkeletonSolver,
             going_on: Callable[[int], bool] = lambda _done: True) -> list[Solution] | None:
    """Each frame's solution by a fresh `solver` fed the clip from its last frame to its first, in the clip's
    order. Its clock is the clip's mirrored, so time still moves forward for the smoothing. `going_on(done)`,
    every PROGRESS_EVERY frames, may say stop (a long clip, the user asking the run to end): None then."""
    if not frames:
        return []
    mirror = frames[0][1] + frames[-1][1]
    out = []
    for k, (boxes, stamp) in enumerate(reversed(frames)):
        if k and k % PROGRESS_EVERY == 0 and not going_on(k):
            return None
        out.append(solver.solve(boxes, mirror - stamp))
    return out[::-1]


def merge(forward: Sequence[Solution], backward: Sequence[Solution]) -> list[Solution]:
    """Per frame the pass with the lower mean body cost over the frames around it, its members' `conf` capped
    where the other pass puts them elsewhere and fits nearly as well."""
    if len(forward) != len(backward):
        raise ValueError(f"the passes solved {len(forward)} and {len(backward)} frames: they must be the same clip")
    n = len(forward)
    sums = [np.concatenate([[0.0], np.cumsum([s.cost for s in sols])]) for sols in (forward, backward)]
    out = []
    for i in range(n):
        lo, hi = max(0, i - WINDOW), min(n, i + WINDOW + 1)
        f_cost, b_cost = ((c[hi] - c[lo]) / (hi - lo) for c in sums)
        taken, other = (forward[i], backward[i]) if f_cost <= b_cost else (backward[i], forward[i])
        sure_of_pass = APART_CONF + (1.0 - APART_CONF) * min(1.0, abs(f_cost - b_cost) / CLEARLY_BETTER)
        conf = dict(taken.conf)
        for name in taken.abs_deg:
            if _apart(taken, other, name):
                conf[name] = round(min(conf.get(name, 0.0), sure_of_pass), 4)
        out.append(dataclasses.replace(taken, conf=conf))
    return out


def limbs(body: BodyModel) -> list[list[str]]:
    """Each limb hanging off the root: a root child and everything below it (an arm: upper arm, forearm)."""
    def below(name: str) -> list[str]:
        return [name, *(n for child in body.children(name) for n in below(child))]
    return [below(child) for child in body.children(body.root)]


def surer_limbs(merged: Sequence[Solution], forward: Sequence[Solution], backward: Sequence[Solution],
                body: BodyModel) -> list[Solution]:
    """Each frame's limbs taken from the pass surer of them, where both passes hold the same torso: one pass can
    keep an arm right through a frame where the other, chosen for the body as a whole, lost it. A member so
    taken that the other pass puts elsewhere is no surer than APART_CONF (a rival that fitted, as in `merge`)."""
    body_limbs = limbs(body)
    out = []
    for sol, fwd, back in zip(merged, forward, backward, strict=True):
        a, b = fwd.abs_deg.get(body.root), back.abs_deg.get(body.root)
        if a is None or b is None or abs(wrap(a - b)) > TORSO_AGREE_DEG:
            out.append(sol)
            continue
        abs_deg, conf, joints, assigned = dict(sol.abs_deg), dict(sol.conf), dict(sol.joints), dict(sol.assigned)
        for limb in body_limbs:
            f_sure, b_sure = _sureness(fwd, limb), _sureness(back, limb)
            if abs(f_sure - b_sure) < SURER_BY:
                continue
            best, rival = (fwd, back) if f_sure > b_sure else (back, fwd)
            capped = {n: min(best.conf.get(n, 0.0), APART_CONF) if _apart(best, rival, n) else best.conf.get(n, 0.0)
                      for n in limb}
            if sum(capped.values()) <= _sureness(sol, limb):
                continue
            for n in limb:
                abs_deg[n], conf[n] = best.abs_deg.get(n), capped[n]
                for mine, theirs in ((joints, best.joints), (assigned, best.assigned)):
                    mine.pop(n, None)
                    if n in theirs:
                        mine[n] = theirs[n]
        out.append(dataclasses.replace(sol, abs_deg=abs_deg, conf=conf, joints=joints, assigned=assigned))
    return out


def _apart(sol: Solution, other: Solution, name: str) -> bool:
    """Whether the two solutions put member `name` more than APART_DEG apart (a rival, where both fit)."""
    a, b = sol.abs_deg.get(name), other.abs_deg.get(name)
    return a is not None and b is not None and abs(wrap(a - b)) > APART_DEG


def _sureness(sol: Solution, members: Sequence[str]) -> float:
    return sum(sol.conf.get(n, 0.0) for n in members)


def fill_gaps(sols: Sequence[Solution], stamps: Sequence[int]) -> list[Solution]:
    """Each member's unsure frames between two sure ones at most GAP_S apart get the angle drawn between them
    (body/gaps.py); everything else, `conf` included, as it was."""
    t = np.asarray(stamps, dtype=np.float64) / 1e9
    filled: list[dict[str, float | None]] = [dict(s.abs_deg) for s in sols]
    for name in {n for s in sols for n in s.abs_deg}:
        angle = np.array([np.nan if (a := s.abs_deg.get(name)) is None else a for s in sols])
        new = fill_angles(angle, np.array([s.conf.get(name, 0.0) for s in sols]), t, GAP_S)
        for i in np.flatnonzero(np.isfinite(new) & (new != angle)):
            filled[i][name] = round(float(new[i]), 4)
    return [dataclasses.replace(s, abs_deg=a) for s, a in zip(sols, filled, strict=True)]


def both_ways(frames: Sequence[tuple[list[MarkerBox], int]], forward: Sequence[Solution],
              solver: SkeletonSolver, going_on: Callable[[int], bool] = lambda _done: True) -> list[Solution] | None:
    """The clip's solutions from both passes: `forward` as the streaming `solver` gave them for `frames` (boxes,
    stamp), the backward pass by a solver as it (`afresh`: knowing the actor's size at the clip's end), gaps
    filled; None if `going_on` stopped it."""
    back = backward(frames, solver.afresh(), going_on)
    if back is None:
        return None
    return fill_gaps(surer_limbs(merge(forward, back), forward, back, solver.body), [stamp for _, stamp in frames])
