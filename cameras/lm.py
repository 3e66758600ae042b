"""Robust Levenberg-Marquardt: the solver of both bundle adjustments (`cameras.calibrate`'s board and
`cameras.refine`'s actor), numpy only (no scipy in this project).

Residuals come in pairs (an image point's two coordinates, or a fabric centre's along- and across-axis
offsets), and each pair is Huber-weighted by its length: a pair beyond `huber` counts linearly, so a
misdetected corner or a fabric taken for another one pulls with a bounded force instead of a quadratic one.
The damping is Marquardt's (a multiple of the normal matrix's diagonal), so parameters of different units
(radians, metres) need no scaling.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

# evaluate(x, with_jacobian) -> (residuals (2n,), Jacobian (2n, p) or None)
Evaluate = Callable[[np.ndarray, bool], tuple[np.ndarray, np.ndarray | None]]


def huber_weights(r: np.ndarray, huber: float) -> np.ndarray:
    """IRLS weights of the residual pairs (each pair's weight repeated for both of its rows)."""
    e = np.repeat(np.hypot(r[0::2], r[1::2]), 2)
    return np.where(e <= huber, 1.0, huber / np.maximum(e, 1e-12))


def huber_cost(r: np.ndarray, huber: float) -> float:
    """The Huber cost of the residual pairs: the squared length within `huber`, linear beyond."""
    e = np.hypot(r[0::2], r[1::2])
    return float(np.sum(np.where(e <= huber, e * e, 2 * huber * e - huber ** 2)))


def huber_lm(evaluate: Evaluate, x: np.ndarray, huber: float, iterations: int = 30, lam: float = 1e-3,
             progress: Callable[[int, float], None] | None = None) -> np.ndarray:
    """The parameters minimising the Huber cost of `evaluate`'s residual pairs, from `x`.

    Each iteration solves the weighted normal equations, raising the damping tenfold until a step lowers the
    cost (then lowering it fivefold); it stops after `iterations`, when no step helps, or when a step or the
    cost's drop becomes negligible. `progress(iteration, cost)` after each accepted step.
    """
    r, J = evaluate(x, True)
    assert J is not None
    for it in range(iterations):
        w = huber_weights(r, huber)
        A = J.T @ (J * w[:, None])
        g = J.T @ (w * r)
        c0 = huber_cost(r, huber)
        while True:
            step = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-9), -g)
            r_new, _ = evaluate(x + step, False)
            if huber_cost(r_new, huber) < c0:
                x, lam = x + step, max(lam / 5, 1e-9)
                r, J = evaluate(x, True)
                assert J is not None
                break
            lam *= 10
            if lam > 1e8:
                break
        if progress is not None and lam <= 1e8:
            progress(it + 1, huber_cost(r, huber))
        if lam > 1e8 or np.abs(step).max() < 1e-10 or c0 - huber_cost(r, huber) < 1e-12 * max(c0, 1e-12):
            break
    return x
