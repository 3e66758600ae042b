"""Foxglove bridge node: the running graph, live, in the Foxglove app (`ws://127.0.0.1:PORT`).

    - node:
        name: foxglove
        module: nodes.foxglove
        delivery: latest          # never slows the graph: a busy bridge skips frames, it holds nothing up
        params: {port: 8766, host: 127.0.0.1, image: raw}

It serves the same Foxglove views the recorder writes into session.mcap (`messages/foxglove.py`: the camera
image, the label image, boxes and skeleton over the image, the 3-D stick figure, angle and node-stat plots),
and our own small messages as their JSON channels, with foxglove-sdk's WebSocket server (protocol
`foxglove.sdk.v1`). A view nobody is subscribed to is not built: with no client the bridge only reads.
Message times are the source stamps, as in the log.
"""

from __future__ import annotations

from typing import Literal

import foxglove
from pydantic import Field

from graph import Node, NodeError, NodeParams, Port
from messages import BodyPose, Image, LabelImage, MarkerSet, Message, NodeStats
from messages.foxglove import View, own_json, views


class FoxgloveParams(NodeParams):
    port: int = Field(ge=0, le=65535)  # 0: any free port (the log says which)
    host: str = "127.0.0.1"  # another address serves the graph to the network: only if you mean it
    # the camera's view: lossless RawImage by default, live on 127.0.0.1 (0.2 ms a VGA frame to build, where a
    # JPEG takes 1.4-2.6 ms of a CPU the graph needs); jpeg for a slow link (15-60 KB a frame, not 921)
    image: Literal["jpeg", "raw"] = "raw"


class FoxgloveBridge(Node):
    Params = FoxgloveParams
    inputs = {
        "image": Port("/camera/image", Image, optional=True),
        "labels": Port("/segment/labels", LabelImage, optional=True),
        "markers": Port("/markers", MarkerSet, optional=True),
        "pose": Port("/body/pose", BodyPose, optional=True),
        "stats": Port("/stats", NodeStats, optional=True),
    }

    def setup(self) -> None:
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="easymocap", host=self.params.host, port=self.params.port,
                                                context=self.context)
        except RuntimeError as exc:
            raise NodeError(f"foxglove: cannot serve on {self.params.host}:{self.params.port} ({exc}); "
                            "choose another port") from None
        self.channels: dict[str, foxglove.Channel] = {}
        self.log(f"foxglove bridge on ws://{self.params.host}:{self.server.port}")

    def _wanted(self, topic: str) -> bool:
        """A channel not yet advertised is built once (to advertise it); then only while a client listens."""
        channel = self.channels.get(topic)
        return channel is None or channel.has_sinks()

    def _serve(self, view: View, stamp_ns: int) -> None:
        channel = self.channels.get(view.topic)
        if channel is None:
            channel = self.channels[view.topic] = foxglove.Channel(
                view.topic, schema=view.schema, message_encoding=view.encoding, context=self.context)
        channel.log(view.data, log_time=stamp_ns)

    def on_message(self, msg: Message) -> None:
        built = views(self.topic, msg, self.params.image, self._wanted)
        if self._wanted(self.topic):
            own = own_json(self.topic, msg)
            built += [own] if own is not None else []
        for view in built:
            self._serve(view, msg.header.stamp_ns)

    on_image = on_labels = on_markers = on_pose = on_stats = on_message

    def on_end(self) -> None:
        self.server.stop()


NODE = FoxgloveBridge
