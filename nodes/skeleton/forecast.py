"""Forecasting a hidden member's angle from its own past.

No single rule fits every motion: a limb in mid-swing keeps swinging
(velocity), a waving forearm turns back (it drifts back to where it has
been), a repeated motion goes on as it did last time (the analog: the
stretch of the past most like the last frames, and what followed it). So
each rule is tried on the member's own history first, forecasting from past
frames what came next, and the rule that did best forecasts this gap.

Angles are in degrees; `history` holds one value per frame, NaN where the
member was not seen, the last value the last one seen.
"""

from __future__ import annotations

import numpy as np

from body.model import wrap_array

DECAY = 0.75  # per frame, of the velocity a hidden member keeps
REVERT = 0.1  # per frame, of the way back to the mean of the last second
RECENT = 30  # frames: "lately" (one second at 30 fps)
WINDOW = 12  # frames matched by the analog rule
TOLERANCE = 3.0  # degrees RMS, in shape, for a stretch of the past to count as alike
TRIAL_HORIZON = 8  # frames forecast in each trial on the past
TRIALS = 12  # trials on the past, spread over its last two seconds


def _velocity(past: np.ndarray) -> float:
    d = np.diff(past[-6:])
    d = d[~np.isnan(d)]
    v = 0.0
    for x in d:  # the same smoothing the solver applies while the member is seen
        v = 0.5 * v + 0.5 * float(x)
    return v


def kept_velocity(frames):
    """How many frames' worth of its last velocity a hidden member has moved after `frames` frames (an int
    or an array of them): it keeps DECAY of it each frame."""
    return (1 - DECAY ** frames) / (1 - DECAY)


def by_velocity(past: np.ndarray, horizon: int) -> np.ndarray:
    return _velocity(past) * kept_velocity(np.arange(1, horizon + 1))


def by_reverting(past: np.ndarray, horizon: int) -> np.ndarray:
    recent = past[-RECENT:]
    recent = recent[~np.isnan(recent)]
    ahead = by_velocity(past, horizon)
    if recent.size == 0:
        return ahead
    mean = float(recent.mean()) - float(past[-1])
    m = np.arange(1, horizon + 1)
    return ahead + (1 - (1 - REVERT) ** m) * (mean - ahead)


def by_analog(past: np.ndarray, horizon: int) -> np.ndarray | None:
    n = len(past)
    last = past[n - WINDOW:]
    if n < 2 * WINDOW + 1 or np.isnan(last).any():
        return None
    windows = np.lib.stride_tricks.sliding_window_view(past[:n - WINDOW], WINDOW)[:n - 2 * WINDOW]
    diff = windows - last
    err = np.sqrt(np.mean((diff - diff.mean(axis=1, keepdims=True)) ** 2, axis=1))  # alike in shape
    if not np.isfinite(err).any() or np.nanmin(err) > TOLERANCE:
        return None
    end = int(np.nanargmin(err)) + WINDOW - 1
    future = past[end + 1:end + 1 + horizon] - past[end]
    seen = np.flatnonzero(np.isnan(future))
    future = future[:seen[0]] if seen.size else future
    if len(future) == 0:
        return None
    return np.concatenate([future, np.full(horizon - len(future), future[-1])])  # then it holds


RULES = {"velocity": by_velocity, "reverting": by_reverting, "analog": by_analog}


def _trial_error(rule, past: np.ndarray) -> float | None:
    """Mean error of `rule` forecasting TRIAL_HORIZON frames from each of TRIALS points of the past."""
    n = len(past)
    errors = []
    for t in np.linspace(n - 2 * RECENT, n - TRIAL_HORIZON, TRIALS).astype(int):
        if t < WINDOW or np.isnan(past[t - 1]) or np.isnan(past[t:t + TRIAL_HORIZON]).any():
            continue
        got = rule(past[:t], TRIAL_HORIZON)
        if got is None:
            continue
        errors.append(float(np.abs(past[t - 1] + got - past[t:t + TRIAL_HORIZON]).mean()))
    return float(np.mean(errors)) if len(errors) >= TRIALS // 3 else None


def forecast_gap(history: np.ndarray, horizon: int) -> tuple[str, np.ndarray]:
    """(rule, changes of the angle over the next `horizon` frames from its last seen value)."""
    if len(history) == 0 or np.isnan(history[-1]):
        return "hold", np.zeros(horizon)
    past = wrap_array(np.asarray(history, np.float64) - history[-1])  # relative to the last: no wrap-around
    scores = {name: _trial_error(rule, past) for name, rule in RULES.items()}
    ranked = sorted((e, name) for name, e in scores.items() if e is not None)
    for _e, name in ranked:
        got = RULES[name](past, horizon)
        if got is not None:
            return name, got
    return "velocity", by_velocity(past, horizon)
