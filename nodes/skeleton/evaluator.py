"""Evaluator node: `/body/pose` vs `/camera/truth` (fake camera only), matched by seq.

    - node: {name: evaluate, module: nodes.skeleton.evaluator}

Its final stats carry the accuracy report, which the launcher puts in summary.json.
"""

from __future__ import annotations

import json

from body.model import BodyError, load_body
from graph import Node, NodeError, NodeParams, Port
from messages import BodyPose, GroundTruth
from nodes.skeleton.accuracy import AccuracyTracker, describe


class EvaluatorParams(NodeParams):
    body: str = "full_body"


class EvaluatorNode(Node):
    Params = EvaluatorParams
    inputs = {"pose": Port("/body/pose", BodyPose), "truth": Port("/camera/truth", GroundTruth)}

    def setup(self) -> None:
        try:
            self.tracker = AccuracyTracker(load_body(self.params.body))
        except BodyError as exc:
            raise NodeError(str(exc)) from None
        self.truths: dict[int, GroundTruth] = {}
        self.poses: dict[int, BodyPose] = {}

    def on_truth(self, msg: GroundTruth) -> None:
        self.truths[msg.header.seq] = msg
        self._match(msg.header.seq)

    def on_pose(self, msg: BodyPose) -> None:
        self.poses[msg.header.seq] = msg
        self._match(msg.header.seq)

    def _match(self, seq: int) -> None:
        if seq in self.truths and seq in self.poses:
            truth, pose = self.truths.pop(seq), self.poses.pop(seq)
            self.tracker.update({m.name: m.abs_deg for m in truth.members},
                                {m.name: m.abs_deg for m in pose.members}, truth.occluded,
                                {m.name: m.conf for m in pose.members}, truth.visible)
            for old in [s for s in self.truths if s < seq - 300]:  # truths of frames dropped upstream
                del self.truths[old]

    def before_stats(self) -> None:
        if self.tracker.frames:  # the report walks every error so far: once a second, not once a frame
            report = self.tracker.report()
            self.set_stat("accuracy_json", json.dumps(report))
            if report["mean_deg"] is not None:
                self.set_stat("mean_error_deg", report["mean_deg"])

    def on_end(self) -> None:
        if self.tracker.frames:
            r = self.tracker.report()
            self.log("accuracy " + describe(r))


NODE = EvaluatorNode
