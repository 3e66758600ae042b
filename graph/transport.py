"""ZeroMQ publishers and subscribers with per-subscription delivery.

Every output binds two XPUB sockets, one per delivery mode, so that a lossy
live viewer and a lossless recorder can watch the same topic without one
imposing its policy on the other:

* `reliable`: XPUB_NODROP. When a subscriber's queue is full the send is
  retried until it fits (back-pressure), so nothing is dropped and order is
  kept.
* `latest`: a plain lossy XPUB with tiny queues; the subscriber drains its
  socket on every receive and keeps only the newest sample, so it never
  works on a stale frame.

XPUB_VERBOSE lets a publisher count its subscribers: `wait_for_subscribers`
is the readiness barrier that replaces start-up sleeps.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zmq

from messages import CodecError, Envelope, Message, decode, encode, encode_eos

DELIVERIES = ("reliable", "latest")
RELIABLE_HWM = 16
LATEST_HWM = 2


class Stopped(Exception):
    """Raised out of a blocking send when the node was asked to stop."""


@dataclass
class Publisher:
    topic: str
    endpoints: dict[str, str]
    ctx: zmq.Context
    should_stop: Callable[[], bool] = lambda: False
    sockets: dict[str, zmq.Socket] = field(default_factory=dict)
    subscribers: dict[str, int] = field(default_factory=dict)
    sent: int = 0
    waited_s: float = 0.0

    def __post_init__(self) -> None:
        for mode, endpoint in self.endpoints.items():
            sock = self.ctx.socket(zmq.XPUB)
            sock.setsockopt(zmq.XPUB_VERBOSER, 1)  # every (un)subscription, so subscribers can be counted
            sock.setsockopt(zmq.LINGER, 2000)
            if mode == "reliable":
                sock.setsockopt(zmq.XPUB_NODROP, 1)
                sock.setsockopt(zmq.SNDHWM, RELIABLE_HWM)
            else:
                sock.setsockopt(zmq.SNDHWM, LATEST_HWM)
            sock.bind(endpoint)
            self.sockets[mode] = sock
            self.subscribers[mode] = 0

    def poll_subscriptions(self) -> None:
        """Read pending (un)subscribe notifications to keep subscriber counts current."""
        for mode, sock in self.sockets.items():
            while True:
                try:
                    note = sock.recv(zmq.NOBLOCK)
                except zmq.Again:
                    break
                if note[:1] == b"\x01":
                    self.subscribers[mode] += 1
                elif note[:1] == b"\x00":
                    self.subscribers[mode] = max(0, self.subscribers[mode] - 1)

    def wait_for_subscribers(self, expected: dict[str, int], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while True:
            self.poll_subscriptions()
            if all(self.subscribers.get(m, 0) >= n for m, n in expected.items()):
                return True
            if time.monotonic() > deadline or self.should_stop():
                return False
            for sock in self.sockets.values():
                sock.poll(20, zmq.POLLIN)

    def wait_for_unsubscribed(self, give_up: Callable[[], bool]) -> bool:
        while True:
            self.poll_subscriptions()
            if all(n <= 0 for n in self.subscribers.values()):
                return True
            if give_up():
                return False
            for sock in self.sockets.values():
                sock.poll(10, zmq.POLLIN)

    def publish(self, msg: Message, origin_ns: int = 0, live: bool = False) -> None:
        self._send(encode(self.topic, msg, origin_ns, live))
        self.sent += 1

    def end_of_stream(self) -> None:
        """EOS must reach every subscriber, so even the lossy socket sends it without dropping."""
        if "latest" in self.sockets:
            self.sockets["latest"].setsockopt(zmq.XPUB_NODROP, 1)
        try:
            self._send(encode_eos(self.topic), eos=True)
        except Stopped:
            pass

    def _send(self, frames: list[Any], eos: bool = False) -> None:
        for mode, sock in self.sockets.items():
            if mode == "latest" and not eos:
                sock.send_multipart(frames, copy=False, flags=zmq.NOBLOCK)
                continue
            delay = 20e-6
            started = 0.0
            while True:
                try:
                    sock.send_multipart(frames, copy=False, flags=zmq.NOBLOCK)
                    break
                except zmq.Again:
                    if not started:
                        started = time.perf_counter()
                    if self.should_stop() and (eos or time.perf_counter() - started > 2.0):
                        raise Stopped from None
                    time.sleep(delay)
                    delay = min(delay * 2, 1e-3)
            if started:
                self.waited_s += time.perf_counter() - started

    def close(self) -> None:
        for sock in self.sockets.values():
            sock.close()
        self.sockets.clear()


@dataclass
class Subscriber:
    """One input: connects to the same-mode socket of each publisher of its topic."""

    name: str
    topic: str
    endpoints: list[str]
    delivery: str
    ctx: zmq.Context
    expected: type[Message] | None = None
    socket: zmq.Socket = field(init=False)
    open_streams: int = field(init=False)
    received: int = 0
    dropped: int = 0
    rejected: int = 0
    last_error: str = ""

    def __post_init__(self) -> None:
        if self.delivery not in DELIVERIES:
            raise ValueError(f"delivery must be one of {DELIVERIES}, got {self.delivery!r}")
        self.socket = self.ctx.socket(zmq.SUB)
        self.socket.setsockopt(zmq.RCVHWM, RELIABLE_HWM if self.delivery == "reliable" else LATEST_HWM)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.setsockopt(zmq.SUBSCRIBE, b"")
        for endpoint in self.endpoints:
            self.socket.connect(endpoint)
        self.open_streams = len(self.endpoints)

    @property
    def ended(self) -> bool:
        return self.open_streams <= 0

    def _recv_one(self, flags: int = 0) -> Envelope | None:
        frames = self.socket.recv_multipart(copy=False, flags=flags)
        try:
            env = decode(frames, self.expected)
        except CodecError as exc:
            self.rejected += 1
            self.last_error = str(exc)
            return None
        if env.eos:
            self.open_streams -= 1
        else:
            self.received += 1
        return env

    def receive(self) -> list[Envelope]:
        """What to handle now: one sample (reliable) or only the newest one (latest).

        End-of-stream markers are always returned so they are never lost in a drain.
        """
        if self.delivery == "reliable":
            env = self._recv_one(zmq.NOBLOCK)
            return [env] if env is not None else []
        newest: Envelope | None = None
        out: list[Envelope] = []
        while True:
            try:
                env = self._recv_one(zmq.NOBLOCK)
            except zmq.Again:
                break
            if env is None:
                continue
            if env.eos:
                out.append(env)
                continue
            if newest is not None:
                self.dropped += 1
            newest = env
        return ([newest] if newest is not None else []) + out

    def close(self) -> None:
        if not self.socket.closed:
            self.socket.close()
