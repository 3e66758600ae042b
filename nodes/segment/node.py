"""Segment node: `/camera/image` -> `/segment/labels`.

    - node:
        name: segment
        module: nodes.segment
        params: {filters: seed, method: lut, settle: 60}

Beside the labels it publishes where the room's own colour shows, unchanged for
`settle` frames (`LabelImage.still`, half resolution; RoomModel): the
components node tells a sofa from a fabric by it. 0 turns it off.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from graph import Node, NodeError, NodeParams, Port
from messages import Image, LabelImage
from nodes.segment.core import LabelLut, RoomModel, TableError, load_table, method1, method2


class SegmentParams(NodeParams):
    filters: str = "seed"  # built-in table name or a YAML file
    method: Literal["lut", "method1", "method2"] = "lut"
    settle: int = Field(60, ge=0, le=255, description="frames after which an unchanged colour is the room's (0 = never)")


class SegmentNode(Node):
    Params = SegmentParams
    inputs = {"frame": Port("/camera/image", Image, borrowed=True)}
    outputs = {"labels": Port("/segment/labels", LabelImage)}

    def setup(self) -> None:
        try:
            self.table = load_table(self.params.filters)
        except TableError as exc:
            raise NodeError(str(exc)) from None
        if self.params.method == "lut":
            self.segment = LabelLut(self.table)
        else:
            fn = method1 if self.params.method == "method1" else method2
            self.segment = lambda bgr: fn(bgr, self.table)
        self.room = RoomModel(self.params.settle)

    def on_frame(self, msg: Image) -> None:
        labels = self.segment(msg.data)
        self.publish("labels", LabelImage(header=msg.header, colours=self.table.colours, fps=msg.fps,
                                              data=labels, still=self.room.update(msg.data)))
