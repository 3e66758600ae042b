"""Chaos, short: a seeded story of stops and kills against a lossless full-body run (bench/chaos.py has the checks;
`python -m bench.chaos` is the long version)."""

import pytest

from bench.chaos import KILLABLE, Outcome, run, story

pytestmark = pytest.mark.slow


def test_the_same_seed_tells_the_same_story():
    assert story(11, 120) == story(11, 120)
    assert story(11, 120) != story(12, 120)
    assert story(11, 20) == story(11, 120)[:len(story(11, 20))]  # a shorter run tells a prefix of it
    assert {a.kind for a in story(11, 120)} == {"stop", "kill"}


def test_a_chaos_run_loses_nothing_silently_and_leaves_nothing_behind(tmp_path):
    # 1400 frames: the run outlasts the story's third action (7.35 s in) with room to spare (offline, 110-150
    # frames/s and a respawn); 700 ended before it once, when the graph ran quicker
    seed, duration, frames = 3, 20.0, 1400
    o: Outcome = run(seed, frames, duration, tmp_path, timeout_s=240)
    assert not o.problems(), "\n".join(o.problems()) + "\n" + o.output[-4000:]
    assert o.done == story(seed, duration)[:len(o.done)] and len(o.done) >= 3, o.done
    assert any(a.kind == "kill" and a.node in KILLABLE for a in o.done), o.done  # a restart was exercised
    assert len(o.rows) + len(o.lost) == frames
