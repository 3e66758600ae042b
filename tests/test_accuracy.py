"""The accuracy report itself (body/accuracy.py): known errors give known figures, and an empty
solution reads as uncovered with no error figures, never as perfect."""

import numpy as np
import pytest

from body.accuracy import AccuracyTracker, describe
from body.model import load_body

BODY = load_body("full_body")
MARKED = [n for n, m in BODY.members.items() if m.colour is not None]  # the head has no marker: never counted


def truth(frame: int) -> dict[str, float]:
    return {n: float((17 * k + 3 * frame) % 340 - 170) for k, n in enumerate(BODY.members)}


def test_an_empty_solution_is_uncovered_with_no_error_figures():
    acc = AccuracyTracker(BODY)
    for i in range(30):
        acc.update(truth(i), {n: None for n in BODY.members}, [], {n: 0.0 for n in BODY.members}, {})
    r = acc.report()
    assert r["frames"] == 30 and r["coverage"] == 0.0
    assert r["mean_deg"] is None and r["p95_deg"] is None and r["max_deg"] is None and r["gross_pct"] is None
    assert r["frames_member_missing"] == 30 * len(MARKED) and r["identity_swaps"] == 0
    assert set(r["members"]) == set(MARKED)
    assert all(m["coverage"] == 0.0 and m["mean"] is None and m["missing"] == 30 for m in r["members"].values())
    assert "mean - deg" in describe(r) and "coverage 0.0 %" in describe(r)
    assert AccuracyTracker(BODY).report()["coverage"] == 0.0  # no frame at all: nothing covered either


def test_known_errors_give_known_mean_p95_max_and_coverage():
    acc = AccuracyTracker(BODY)
    errors = [float(k) for k in range(1, 21)]  # upper_arm_left off by 1, 2, ... 20 degrees; the rest exact
    for i, err in enumerate(errors):
        t = truth(i)
        solved = dict(t, upper_arm_left=t["upper_arm_left"] + (err if i % 2 else -err))
        conf = {n: 1.0 for n in BODY.members} | {"upper_arm_left": 0.4 if i < 5 else 0.9}
        acc.update(t, solved, [], conf, {})
    r = acc.report()
    arm = r["members"]["upper_arm_left"]
    assert arm["mean"] == pytest.approx(np.mean(errors), abs=1e-6)  # 10.5
    assert arm["p95"] == pytest.approx(np.percentile(errors, 95), abs=0.06)  # 19.05; bins of 0.01 degree
    assert arm["max"] == pytest.approx(20.0) and arm["gross_pct"] == 0.0
    assert arm["coverage"] == pytest.approx(15 / 20)  # five frames given with conf 0.4 < 0.5
    every = [*errors, *[0.0] * 20 * (len(MARKED) - 1)]
    assert r["mean_deg"] == pytest.approx(np.mean(every), abs=1e-3)
    assert r["max_deg"] == pytest.approx(20.0)
    assert r["coverage"] == pytest.approx(1 - 5 / (20 * len(MARKED)), abs=1e-3)
    assert r["members"]["torso"]["mean"] == 0.0 and r["members"]["torso"]["coverage"] == 1.0


def test_errors_wrap_gross_errors_count_and_hidden_members_are_not_judged():
    acc = AccuracyTracker(BODY)
    t = {"upper_arm_left": 179.0, "forearm_left": 10.0, "shin_left": 0.0}
    acc.update(t, {"upper_arm_left": -179.0, "forearm_left": 110.0, "shin_left": 90.0},
               [], {"upper_arm_left": 1.0, "forearm_left": 0.2, "shin_left": 1.0},
               {"shin_left": 0.1})  # the shin points at the lens: no 2-D direction to get right
    r = acc.report()
    assert r["members"]["upper_arm_left"]["max"] == pytest.approx(2.0)  # 179 vs -179: two degrees, not 358
    assert r["members"]["forearm_left"]["max"] == pytest.approx(100.0)
    assert "shin_left" not in r["members"]
    assert r["gross_pct"] == pytest.approx(50.0) and r["confident_gross_pct"] == 0.0  # the flip had conf 0.2
    assert r["coverage"] == pytest.approx(0.5)


def test_an_angle_on_the_twin_of_the_same_colour_is_an_identity_swap():
    acc = AccuracyTracker(BODY)  # upper_arm_left and forearm_right are both red
    t = {"upper_arm_left": -150.0, "forearm_right": 150.0}
    acc.update(t, {"upper_arm_left": 151.0, "forearm_right": -150.0})
    r = acc.report()
    assert r["identity_swaps"] == 2 and r["members"]["upper_arm_left"]["swaps"] == 1
