"""Small real nodes for runtime tests: a ticking source, a relay and a checking sink."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from graph import Node, NodeParams, Port
from messages import Header, Image

TOPIC = "/test/frames"


class TickerParams(NodeParams):
    count: int = 20
    width: int = 64
    height: int = 48
    rate_hz: float = 0.0  # 0 = as fast as the graph takes them
    live: bool = True  # a paced stream is live (latest semantics downstream) unless this says it is a file's
    garbage_every: int = 0  # also send a malformed message every N frames (robustness tests)
    resize_at: int = -1  # change the frame size from this frame on (a stream that breaks its contract)


class Ticker(Node):
    """Emits `count` frames whose pixels encode their sequence number."""

    Params = TickerParams
    outputs = {"frames": Port(TOPIC, Image)}

    def setup(self) -> None:
        self.seq = 0
        self.t0 = time.monotonic()

    def step(self) -> bool:
        p = self.params
        if self.seq >= p.count:
            return False
        if p.rate_hz:
            delay = self.t0 + self.seq / p.rate_hz - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        header = Header(seq=self.seq, stamp_ns=time.time_ns())
        self.begin_sample(header, live=bool(p.rate_hz) and p.live)
        h, w = (p.height // 2, p.width // 2) if 0 <= p.resize_at <= self.seq else (p.height, p.width)
        data = np.full((h, w, 3), self.seq % 256, np.uint8)
        self.publish("frames", Image(header=header, data=data))
        if p.garbage_every and self.seq % p.garbage_every == 0:
            self._pubs["frames"].sockets["reliable"].send_multipart([TOPIC.encode(), b'{"t": "Image", "v": 1'])
        self.seq += 1
        return True


class RelayParams(NodeParams):
    delay_s: float = 0.0
    crash_after: int = -1  # exit(3) after handling this many frames (respawn tests)


class Relay(Node):
    Params = RelayParams
    inputs = {"frames": Port(TOPIC, Image)}
    outputs = {"relayed": Port("/test/relayed", Image)}

    def setup(self) -> None:
        self.count = 0

    def on_frames(self, msg: Image) -> None:
        if self.params.delay_s:
            time.sleep(self.params.delay_s)
        self.publish("relayed", msg)
        self.count += 1
        if self.count == self.params.crash_after:
            os._exit(3)


class SinkParams(NodeParams):
    result: str
    topic: str = "/test/relayed"
    delay_s: float = 0.0


class Sink(Node):
    """Writes the sequence numbers it handled, and whether pixels matched them."""

    Params = SinkParams

    @classmethod
    def ports(cls, params: SinkParams) -> tuple[dict[str, Port], dict[str, Port]]:
        return {"frames": Port(params.topic, Image)}, {}

    def setup(self) -> None:
        self.seqs: list[int] = []
        self.ok = True

    def on_frames(self, msg: Image) -> None:
        if self.params.delay_s:
            time.sleep(self.params.delay_s)
        self.seqs.append(msg.header.seq)
        self.ok &= bool((msg.data == msg.header.seq % 256).all())

    def on_end(self) -> None:
        Path(self.params.result).write_text(json.dumps({"seqs": self.seqs, "pixels_ok": self.ok}))


NODE = Ticker
