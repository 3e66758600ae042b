"""Components node: `/segment/labels` -> `/markers`.

    - node:
        name: components
        module: nodes.components
        params: {body: full_body, min_area: 40, spare: 12, open_px: 3}

Keeps, per colour, as many components as the body model has markers of that
colour plus `spare` extra candidates, so that the skeleton chooses by the body
(a mug or a poster of a marker colour is not where a member can be). Specks
thinner than `open_px` are removed first (fur, wood grain); a blob's pixels
that the segment node's room model marks still are the room's, not a
fabric's (`MarkerBox.static`).
"""

from __future__ import annotations

from pydantic import Field

from body.model import BodyError, BodyModel, load_body
from graph import Node, NodeError, NodeParams, Port
from messages import LabelImage, MarkerSet
from nodes.components.core import MarkerFinder


class ComponentsParams(NodeParams):
    body: str = "full_body"
    min_area: int = 40
    # 12 measured on the corpus (session 13): built-in both ways 23.01 -> 20.99 deg, coverage 62.0 -> 66.3 %, the
    # live pass 32.16 -> 27.77; calibrated 14.28 -> 14.15; confidently gross 2.44 -> 2.88 % built-in; 9 and 16 worse
    spare: int = Field(12, ge=0, description="candidates kept per colour beyond the body's marker count")
    open_px: int = Field(3, ge=0, description="specks and threads thinner than this are not fabric")


def make_finder(body: BodyModel, colours: list[str], p: ComponentsParams | None = None) -> MarkerFinder:
    """The components node's finder for `body` (also what the benchmarks and tests run, so all do the same)."""
    p = p or ComponentsParams()
    return MarkerFinder(colours, {c: n + p.spare for c, n in body.marker_counts().items()}, p.min_area,
                        p.open_px)


class ComponentsNode(Node):
    Params = ComponentsParams
    inputs = {"labels": Port("/segment/labels", LabelImage, borrowed=True)}
    outputs = {"markers": Port("/markers", MarkerSet)}

    def setup(self) -> None:
        try:
            self.body = load_body(self.params.body)
        except BodyError as exc:
            raise NodeError(str(exc)) from None
        self.find: MarkerFinder | None = None

    def on_labels(self, msg: LabelImage) -> None:
        if self.find is None or self.find.colours != msg.colours:  # what it learned of the room is per colour table
            self.find = make_finder(self.body, msg.colours, self.params)
        boxes = self.find(msg.data, msg.still)
        h, w = msg.data.shape
        self.publish("markers", MarkerSet(header=msg.header, width=w, height=h, fps=msg.fps, boxes=boxes))
