"""Segment node: `/camera/image` -> `/segment/labels`.

    - node:
        name: segment
        module: nodes.segment
        params: {filters: seed, method: lut, settle: 60, follow: false}

`follow: true` moves each filter's box after its fabric's colour as the light drifts
(drift.py: looked at every 5th frame, bounded steps, never into another colour's
hue, the table swapped at a frame index, so a replay gives the same labels).

Beside the labels it publishes where the room's own colour shows, unchanged for
`settle` frames (`LabelImage.still`, half resolution; RoomModel): the
components node tells a sofa from a fabric by it. 0 turns it off.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from graph import Node, NodeError, NodeParams, Port
from messages import Image, LabelImage
from nodes.segment.core import SETTLE_FRAMES, LabelLut, RoomModel, TableError, load_table, method1, method2
from nodes.segment.drift import Follow


class SegmentParams(NodeParams):
    filters: str = "seed"  # built-in table name or a YAML file
    method: Literal["lut", "method1", "method2"] = "lut"
    settle: int = Field(SETTLE_FRAMES, ge=0, le=255,
                        description="frames after which an unchanged colour is the room's (0 = never)")
    follow: bool = Field(False, description="follow each colour's drift with the light during the run (method lut)")


class SegmentNode(Node):
    Params = SegmentParams
    inputs = {"frame": Port("/camera/image", Image, borrowed=True)}
    outputs = {"labels": Port("/segment/labels", LabelImage)}
    follow: Follow | None = None  # set in setup; the stats and the close ask for it even when setup failed

    def setup(self) -> None:
        try:
            self.table = load_table(self.params.filters)
        except TableError as exc:
            raise NodeError(str(exc)) from None
        if self.params.follow and self.params.method != "lut":
            raise NodeError("follow: true needs method: lut")
        if self.params.follow:
            self.follow = Follow(self.table)
        elif self.params.method == "lut":
            self.segment = LabelLut(self.table)
        else:
            fn = method1 if self.params.method == "method1" else method2
            self.segment = lambda bgr: fn(bgr, self.table)
        self.room = RoomModel(self.params.settle)
        self.index = 0

    def on_frame(self, msg: Image) -> None:
        still = self.room.update(msg.data)
        if self.follow is not None:
            labels = self.follow.segment(self.index, msg.data, still)
            self.index += 1
        else:
            labels = self.segment(msg.data)
        self.publish("labels", LabelImage(header=msg.header, colours=self.table.colours, fps=msg.fps,
                                          data=labels, still=still))

    def before_stats(self) -> None:
        if self.follow is not None:
            self.set_stat("follow_swaps", self.follow.swaps)

    def on_end(self) -> None:
        if self.follow is not None:
            self.follow.close()
