"""The accuracy bench's error budget (bench/budget.py): which stage lost a member, on a real fake-camera frame."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bench.budget import Budget, bucket, member_pixels
from bench.corpus import plain_fabrics, plain_source
from body.model import load_body
from nodes.components.node import make_finder
from nodes.segment.core import LabelLut, load_table


@pytest.fixture(scope="module")
def frame():
    """A plain frame of the fake camera's wave, its labels (built-in filters), blobs and each member's pixels."""
    body = load_body("full_body")
    plain = plain_source(body, "wave", 3, "plain")
    image = plain.renderer.draw(plain.motion.pose(0.0), 0)[0]
    segments = plain.renderer.segments(plain.motion.pose(0.0), 0)
    table = load_table("seed")
    labels = LabelLut(table)(image)
    boxes = make_finder(body, table.colours)(labels, np.zeros(labels.shape, np.uint8))
    own = member_pixels(body, plain_fabrics(plain, 0), segments)
    return body, table.colours, labels, boxes, own, segments


def test_each_colours_pixels_are_split_between_its_two_members_by_their_segments(frame):
    body, _colours, _labels, _boxes, own, segments = frame
    for colour in ("red", "blue", "pink", "yellow"):
        a, b = (n for n, m in body.members.items() if m.colour == colour)
        assert len(own[a]) > 200 and len(own[b]) > 200
        centre = {n: (np.asarray(segments[n].joint) + np.asarray(segments[n].end)) / 2 for n in (a, b)}
        # every member's pixels lie, on the whole, about its own segment, not its twin's
        assert np.linalg.norm(own[a].mean(0) - centre[a]) < np.linalg.norm(own[a].mean(0) - centre[b])
        assert np.linalg.norm(own[b].mean(0) - centre[b]) < np.linalg.norm(own[b].mean(0) - centre[a])


def test_a_member_is_put_in_the_bucket_of_what_happened_to_its_fabric(frame):
    body, colours, labels, boxes, own, _segments = frame
    name, colour = "forearm_left", body.members["forearm_left"].colour
    label = colours.index(colour) + 1
    mine = next(k for k, b in enumerate(boxes) if b.colour == colour
                and np.linalg.norm(own[name].mean(0) - np.asarray(b.centroid)) < 10)
    args = (boxes, colour, labels, own[name])
    assert bucket(name, label, 12.0, 10.0, 0.9, {name: mine}, *args) == ("sure, right", 2.0)
    assert bucket(name, label, -170.0, 10.0, 0.9, {name: mine}, *args) == ("sure, wrong (> 45 deg)", 180.0)
    assert bucket(name, label, 12.0, 10.0, 0.3, {name: mine}, *args)[0] == "taken, unsure"
    assert bucket(name, label, None, 10.0, 0.0, {}, *args) == ("no angle", None)
    assert bucket(name, label, 40.0, 10.0, 0.0, {}, *args) == ("not taken: blob found", 30.0)
    others = [b for k, b in enumerate(boxes) if k != mine]
    assert bucket(name, label, 40.0, 10.0, 0.0, {}, others, colour, labels, own[name])[0] == \
        "not taken: no blob of its own"
    unlabelled = np.where(labels == label, 0, labels)
    assert bucket(name, label, 40.0, 10.0, 0.0, {}, boxes, colour, unlabelled, own[name])[0] == \
        "not taken: not segmented"
    assert bucket(name, label, 40.0, 10.0, 0.0, {}, boxes, colour, labels, own[name][:5])[0] == \
        "not taken: fabric hidden"


def test_the_budget_sums_member_frames_and_error_per_bucket():
    budget, other = Budget(), Budget()
    budget.add("sure, right", 2.0)
    budget.add("sure, right", 4.0)
    other.add("taken, unsure", 30.0)
    other.add("no angle", None)
    budget.merge(other)
    rows = {r[0]: r[1:] for r in budget.rows()}
    assert rows["sure, right"] == [2, "50.0", "3.0", "16.7"]
    assert rows["taken, unsure"] == [1, "25.0", "30.0", "83.3"]
    assert rows["no angle"] == [1, "25.0", "-", "-"]
    assert dataclasses.asdict(other)["count"]["taken, unsure"] == 1
