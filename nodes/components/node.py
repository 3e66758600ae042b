"""Components node: `/segment/labels` -> `/markers`.

    - node:
        name: components
        module: nodes.components
        params: {body: full_body, min_area: 40, spare: 1}

Keeps, per colour, as many components as the body model has markers of that
colour (plus `spare` extra candidates, so the skeleton can reject a spurious
blob of a marker colour by plausibility).
"""

from __future__ import annotations

from body.model import BodyError, load_body
from graph import Node, NodeError, NodeParams, Port
from messages import LabelImage, MarkerSet
from nodes.components.core import extract_markers


class ComponentsParams(NodeParams):
    body: str = "full_body"
    min_area: int = 40
    spare: int = 0


class ComponentsNode(Node):
    Params = ComponentsParams
    inputs = {"labels": Port("/segment/labels", LabelImage, borrowed=True)}
    outputs = {"markers": Port("/markers", MarkerSet)}

    def setup(self) -> None:
        try:
            body = load_body(self.params.body)
        except BodyError as exc:
            raise NodeError(str(exc)) from None
        self.keep = {c: n + self.params.spare for c, n in body.marker_counts().items()}

    def on_labels(self, msg: LabelImage) -> None:
        boxes = extract_markers(msg.data, msg.colours, self.keep, self.params.min_area)
        h, w = msg.data.shape
        self.publish("markers", MarkerSet(header=msg.header, width=w, height=h, fps=msg.fps, boxes=boxes))
