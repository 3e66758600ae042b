"""A minimal Foxglove WebSocket client (protocol `foxglove.sdk.v1`, the ws-protocol v1 framing) for the tests
and the benchmark: it joins a live bridge, subscribes by channel id and reads binary message frames.

Server -> client JSON: `serverInfo`, `advertise` {channels: [{id, topic, encoding, schemaName, ...}]},
`unadvertise`, `status`; binary: opcode 0x01, u32 subscription id, u64 log time (ns), then the payload.
Client -> server: `subscribe` {subscriptions: [{id, channelId}]}.
"""

from __future__ import annotations

import json
import re
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


@dataclass
class Received:
    topic: str
    schema_name: str
    log_time: int
    data: bytes


class FoxgloveClient:
    def __init__(self, url: str, wanted: set[str] | None = None, connect_within_s: float = 10.0) -> None:
        """Subscribe to every advertised channel whose topic is in `wanted` (None: every channel)."""
        deadline = time.monotonic() + connect_within_s
        while True:
            try:
                self.ws: ClientConnection = connect(url, subprotocols=[SUBPROTOCOL], max_size=None,
                                                    open_timeout=2).__enter__()  # closed by close()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.wanted = wanted
        self.channels: dict[int, dict] = {}  # channel id -> its advertisement
        self.subscriptions: dict[int, dict] = {}  # our subscription id -> channel
        self.server_info: dict = {}

    def _subscribe(self, channels: list[dict]) -> None:
        new = []
        for ch in channels:
            sub_id = len(self.subscriptions) + 1
            self.subscriptions[sub_id] = ch
            new.append({"id": sub_id, "channelId": ch["id"]})
        if new:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))

    def _on_text(self, text: str) -> None:
        msg = json.loads(text)
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["id"]] = ch
            self._subscribe([ch for ch in msg["channels"] if self.wanted is None or ch["topic"] in self.wanted])
        elif msg["op"] == "status" and (unknown := re.fullmatch(r"Unknown channel ID: (\d+)", msg["message"])):
            # foxglove-sdk 0.30.3 may answer a subscription sent within a millisecond of a channel's
            # advertisement so (the app, slower, does not race it): ask again
            time.sleep(0.01)
            self._subscribe([self.channels[int(unknown.group(1))]])

    def messages(self, seconds: float) -> Iterator[Received]:
        """Messages of the subscribed channels for `seconds`, or until the server goes away."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            except ConnectionClosed:
                return
            if isinstance(frame, str):
                self._on_text(frame)
            elif frame[0] == MESSAGE_DATA:
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                ch = self.subscriptions[sub_id]
                yield Received(ch["topic"], ch["schemaName"], log_time, frame[13:])

    def close(self) -> None:
        self.ws.close()
