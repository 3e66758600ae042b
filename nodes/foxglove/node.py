"""Foxglove bridge node: the running graph, live, in the Foxglove app (`ws://127.0.0.1:PORT`).

    - node:
        name: foxglove
        module: nodes.foxglove
        delivery: latest          # never slows the graph: a busy bridge skips frames, it holds nothing up
        params: {port: 8766, host: 127.0.0.1, image: raw, views: [], idle: true}

It serves the same Foxglove views the recorder writes into session.mcap (`messages/foxglove.py`: the camera
image, the label image, boxes and skeleton over the image, the 2-D and 3-D stick figures, angle and node-stat
plots), and our own small messages as their JSON channels, with foxglove-sdk's WebSocket server (protocol
`foxglove.sdk.v1`). Message times are the source stamps, as in the log. `views: [cam0, cam1]` serves a
several-camera graph (two_cameras.yaml): each camera's topics under its namespace, and `/body/pose3d`.

A viewer, so it takes nothing from the capture -> pose path:

* it runs on CPU time the graph leaves over (`idle`: SCHED_IDLE, every thread of it but the heartbeat, which
  the watchdog reads): a node of the graph that wakes takes the core at once;
* an input none of whose channels a client subscribes to is unsubscribed from the graph (its publisher sends
  it nothing, the bridge decodes nothing): with no client it reads only `/stats`, once a second per node.
  Each input is read until its first message has advertised its channels; a client's subscription turns
  it back on within one `/stats` message (a fraction of a second);
* a view nobody is subscribed to is not built.
"""

from __future__ import annotations

import os
import threading
from typing import Literal

import foxglove
import zmq
from pydantic import Field

from cameras import CameraNames
from graph import Node, NodeError, NodeParams, Port
from messages import BodyPose, BodyPose3d, Image, LabelImage, MarkerSet, Message, NodeStats
from messages.foxglove import View, own_json, views

CAMERA_INPUTS = ("image", "labels", "markers", "pose")  # each camera's; the rest (pose3d, stats) the graph's


class FoxgloveParams(NodeParams):
    port: int = Field(ge=0, le=65535)  # 0: any free port (the log says which)
    host: str = "127.0.0.1"  # another address serves the graph to the network: only if you mean it
    # the camera's view: lossless RawImage by default, live on 127.0.0.1 (0.1 ms a VGA frame to build, where a
    # JPEG takes 1.1-2.6 ms of a CPU the graph needs); jpeg for a slow link (15-60 KB a frame, not 921)
    image: Literal["jpeg", "raw"] = "raw"
    views: CameraNames = Field(default_factory=list)  # camera namespaces (cam0, cam1); empty: one camera, no prefix
    idle: bool = True  # SCHED_IDLE: the bridge only uses CPU the graph does not want


class FoxgloveBridge(Node):
    Params = FoxgloveParams
    inputs = {
        "image": Port("/camera/image", Image, optional=True),
        "labels": Port("/segment/labels", LabelImage, optional=True),
        "markers": Port("/markers", MarkerSet, optional=True),
        "pose": Port("/body/pose", BodyPose, optional=True),
        "pose3d": Port("/body/pose3d", BodyPose3d, optional=True),
        "stats": Port("/stats", NodeStats, optional=True),
    }

    @classmethod
    def ports(cls, params: FoxgloveParams) -> tuple[dict[str, Port], dict[str, Port]]:
        if not params.views:
            return dict(cls.inputs), {}
        ins = {f"{name}_{v}": Port(f"/{v}{cls.inputs[name].topic}", cls.inputs[name].type, optional=True)
               for v in params.views for name in CAMERA_INPUTS}
        return ins | {name: cls.inputs[name] for name in ("pose3d", "stats")}, {}

    def setup(self) -> None:
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="easymocap", host=self.params.host, port=self.params.port,
                                                context=self.context)
        except RuntimeError as exc:
            raise NodeError(f"foxglove: cannot serve on {self.params.host}:{self.params.port} ({exc}); "
                            "choose another port") from None
        self.channels: dict[str, foxglove.Channel] = {}
        self.served: dict[str, set[str]] = {}  # input -> the channels its messages feed (known from its first)
        self.listening: dict[str, bool] = {}  # input -> subscribed to the graph now
        self.input_of = {sub.topic: name for name, sub in self._subs.items()}
        self.idle_set = not self.params.idle
        self.log(f"foxglove bridge on ws://{self.params.host}:{self.server.port}")

    # -- priority -----------------------------------------------------------------
    def _go_idle(self) -> None:
        """Every thread but the heartbeat's (started after setup, so this runs on the first message) to
        SCHED_IDLE; threads the server starts later inherit it from theirs."""
        self.idle_set = True
        keep = {t.native_id for t in threading.enumerate() if t.name == "heartbeat"}
        for tid in os.listdir("/proc/self/task"):
            if int(tid) not in keep:
                try:
                    os.sched_setscheduler(int(tid), os.SCHED_IDLE, os.sched_param(0))
                except OSError:
                    pass  # a thread that has just ended; or a kernel without SCHED_IDLE: the launcher's nice stays

    # -- what the clients watch ---------------------------------------------------
    def _wanted(self, topic: str) -> bool:
        """A channel not yet advertised is built once (to advertise it); then only while a client listens."""
        channel = self.channels.get(topic)
        return channel is None or channel.has_sinks()

    def _retune(self) -> None:
        """Subscribe to the graph's inputs whose channels a client watches, unsubscribe from the others. The
        runtime's `Subscriber` sockets are toggled in place (zmq SUBSCRIBE / UNSUBSCRIBE of the empty prefix):
        the publisher then sends this pipe nothing. An input's end still arrives from the launcher (`gone`)."""
        for name, sub in self._subs.items():
            if sub.topic == "/stats" or name not in self.served:
                continue
            want = any(self.channels[t].has_sinks() for t in self.served[name])
            if self.listening.get(name, True) != want:
                self.listening[name] = want
                for sock in sub.sockets:
                    if not sock.closed:
                        sock.setsockopt(zmq.SUBSCRIBE if want else zmq.UNSUBSCRIBE, b"")

    def _serve(self, view: View, stamp_ns: int) -> None:
        channel = self.channels.get(view.topic)
        if channel is None:
            channel = self.channels[view.topic] = foxglove.Channel(
                view.topic, schema=view.schema, message_encoding=view.encoding, context=self.context)
        channel.log(view.data, log_time=stamp_ns)

    def on_message(self, msg: Message) -> None:
        if not self.idle_set:
            self._go_idle()
        built = views(self.topic, msg, self.params.image, self._wanted)
        if self._wanted(self.topic):
            own = own_json(self.topic, msg)
            built += [own] if own is not None else []
        for view in built:
            self._serve(view, msg.header.stamp_ns)
        name = self.input_of[self.topic]
        if name not in self.served and not isinstance(msg, NodeStats):
            self.served[name] = {v.topic for v in built}
        self._retune()

    on_image = on_labels = on_markers = on_pose = on_pose3d = on_stats = on_message

    def on_end(self) -> None:
        self.server.stop()


NODE = FoxgloveBridge
