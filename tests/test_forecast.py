"""Gap forecasting: each rule is tried on the member's own past; the best one forecasts."""

import math

import numpy as np

from nodes.skeleton.forecast import forecast_gap


def _series(fn, n):
    return np.array([fn(i) for i in range(n)], np.float64)


def test_a_repeated_wave_is_forecast_from_its_last_cycle():
    wave = _series(lambda i: 30 + 35 * math.sin(2 * math.pi * 1.2 * i / 30), 160)
    rule, future = forecast_gap(wave[:120], 10)
    truth = wave[120:130] - wave[119]
    assert rule == "analog"
    assert np.abs(future - truth).max() < 2.0


def test_a_steady_sweep_keeps_its_velocity():
    sweep = _series(lambda i: -100 + 1.5 * i, 80)  # never repeats
    rule, future = forecast_gap(sweep[:60], 8)
    assert rule in ("velocity", "analog")
    assert abs(future[0] - 1.5) < 0.3 and future[-1] > future[0]  # still moving the same way


def test_unseen_frames_in_the_past_are_skipped_not_used():
    wave = _series(lambda i: 35 * math.sin(2 * math.pi * i / 25), 150)
    wave[40:49] = np.nan  # an earlier gap
    _rule, future = forecast_gap(wave[:130], 9)
    assert np.isfinite(future).all()
    assert np.abs(future - (wave[130:139] - wave[129])).max() < 3.0


def test_angles_across_plus_minus_180_do_not_jump():
    around = _series(lambda i: ((175 + 1.0 * i + 180) % 360) - 180, 60)  # 175, 176, ... -179, ...
    _rule, future = forecast_gap(around, 5)
    assert np.abs(future).max() < 10


def test_nothing_seen_holds_still():
    assert forecast_gap(np.array([]), 4)[1].tolist() == [0, 0, 0, 0]
    assert forecast_gap(np.array([1.0, np.nan]), 3)[1].tolist() == [0, 0, 0]
