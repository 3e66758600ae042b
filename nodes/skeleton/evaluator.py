"""Evaluator node: `/body/pose` vs `/camera/truth` (fake camera only), matched by seq; with `space: 3d`,
`/body/pose3d` vs the fake rig's `/camera/truth3d` (the angle between solved and true 3-D directions).

    - node: {name: evaluate, module: nodes.skeleton.evaluator}
    - node: {name: evaluate3d, module: nodes.skeleton.evaluator, params: {space: 3d},
             remap: {/camera/truth3d: /cam0/camera/truth3d}}

Its final stats carry the accuracy report, which the launcher puts in summary.json. With `motion_file`
(full_body.yaml: the skeleton's motion.csv, read once the skeleton has ended its stream, so offline it is the
clip solved both ways) the report of that file's rows against the same truths too (`accuracy_motion_files`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

from body.accuracy import AccuracyTracker, describe
from body.model import BodyError, load_body
from body.motion_csv import read_motion_rows
from graph import Node, NodeError, NodeParams, Port
from messages import BodyPose, BodyPose3d, GroundTruth, GroundTruth3d


class EvaluatorParams(NodeParams):
    body: str = "full_body"
    space: Literal["2d", "3d"] = "2d"
    motion_file: str = ""  # a motion.csv (2-D) to judge against the truths too, at the end


KEPT_TRUTHS = 108_000  # for the motion file's report: an hour at 30 fps of the fake camera's truths


class EvaluatorNode(Node):
    Params = EvaluatorParams
    inputs = {"pose": Port("/body/pose", BodyPose), "truth": Port("/camera/truth", GroundTruth)}

    @classmethod
    def ports(cls, params: EvaluatorParams) -> tuple[dict[str, Port], dict[str, Port]]:
        if params.space == "3d":
            return {"pose": Port("/body/pose3d", BodyPose3d), "truth": Port("/camera/truth3d", GroundTruth3d)}, {}
        return dict(cls.inputs), dict(cls.outputs)

    def setup(self) -> None:
        try:
            self.tracker = AccuracyTracker(load_body(self.params.body))
        except BodyError as exc:
            raise NodeError(str(exc)) from None
        self.truths: dict[int, GroundTruth | GroundTruth3d] = {}
        self.poses: dict[int, BodyPose | BodyPose3d] = {}
        self.kept: dict[int, GroundTruth] = {}  # every 2-D truth, for the motion file's report

    def on_truth(self, msg: GroundTruth | GroundTruth3d) -> None:
        self.truths[msg.header.seq] = msg
        if self.params.motion_file and isinstance(msg, GroundTruth) and len(self.kept) < KEPT_TRUTHS:
            self.kept[msg.header.seq] = msg
        self._match(msg.header.seq)

    def on_pose(self, msg: BodyPose | BodyPose3d) -> None:
        self.poses[msg.header.seq] = msg
        self._match(msg.header.seq)

    def _match(self, seq: int) -> None:
        if seq in self.truths and seq in self.poses:
            truth, pose = self.truths.pop(seq), self.poses.pop(seq)
            if isinstance(truth, GroundTruth3d) and isinstance(pose, BodyPose3d):
                self.tracker.update3d({m.name: m.direction for m in truth.members},
                                      {m.name: m.direction for m in pose.members},
                                      {m.name: m.conf for m in pose.members})
            elif isinstance(truth, GroundTruth) and isinstance(pose, BodyPose):
                self.tracker.update({m.name: m.abs_deg for m in truth.members},
                                    {m.name: m.abs_deg for m in pose.members}, truth.occluded,
                                    {m.name: m.conf for m in pose.members}, truth.visible)
        for waiting in (self.truths, self.poses):  # bounded: a partner dropped upstream (live) never comes
            for old in [s for s in waiting if s < seq - 300]:
                del waiting[old]

    def before_stats(self) -> None:
        if self.tracker.frames:  # the report walks every error so far: once a second, not once a frame
            report = self.tracker.report()
            self.set_stat("accuracy_json", json.dumps(report))
            if report["mean_deg"] is not None:
                self.set_stat("mean_error_deg", report["mean_deg"])

    def on_end(self) -> None:
        if self.tracker.frames:
            r = self.tracker.report()
            self.log(f"accuracy{' 3-D' if self.params.space == '3d' else ''} " + describe(r))
        files = self._motion_file_report()
        if files is not None:
            self.set_stat("accuracy_files_json", json.dumps(files))

    def _motion_file_report(self) -> dict[str, object] | None:
        """`motion_file`'s rows against the truths of their frames (None: no file, or no frame in common)."""
        path = Path(self.params.motion_file)
        if not self.kept or not path.is_file():
            return None
        tracker = AccuracyTracker(self.tracker.body)
        try:
            for row in read_motion_rows(path, tracker.body):
                truth = self.kept.get(row.frame)
                if truth is not None:
                    tracker.update({m.name: m.abs_deg for m in truth.members}, row.abs_deg, truth.occluded,
                                   row.conf, truth.visible)
        except (OSError, ValueError, KeyError) as exc:
            self.log(f"warning: cannot judge {path}: {exc}")
            return None
        return tracker.report() if tracker.frames else None


NODE = EvaluatorNode
