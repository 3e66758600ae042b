"""ZeroMQ publishers and subscribers with per-subscription delivery.

Every output binds two XPUB sockets, one per delivery mode, so that a lossy
live viewer and a lossless recorder can watch the same topic without one
imposing its policy on the other:

* `reliable`: XPUB_NODROP. When a subscriber's queue is full the send waits
  inside ZeroMQ until it fits (back-pressure, woken by the reader, not by
  polling), so nothing is dropped and order is kept.
* `latest`: the publisher never waits (a full queue drops), and each read
  drains everything that has arrived and opens only the newest sample (the
  older ones are neither taken from the ring nor decoded), so a busy node
  never works on a stale frame. Both sockets send the same frames
  zero-copy. (ZMQ_CONFLATE would do the keeping, but only for single-frame
  messages, which costs a packing copy of every image: measured 1.15 ms vs
  0.45 ms per VGA hop.)

On ipc, big array buffers go through shared memory (graph/shm.py), not
through the sockets; a lossless reader's cursor there is a second
back-pressure, and a `borrow`ing subscriber reads the buffers in place: a
lossless one under its cursor, a `latest` one with a lease (the envelope's
`lease`) that says after use whether the writer came round meanwhile (the
node then drops what the handler published: graph/node.py).

A subscriber has one socket per publisher, so end-of-stream markers from
different publishers can never overwrite each other.

XPUB_VERBOSE lets a publisher count its subscribers: `wait_for_subscribers`
is the readiness barrier that replaces start-up sleeps. The same count keeps
a lossless stream lossless across a subscriber's restart: while fewer
reliable subscribers listen than the graph has (`expected`, less those the
launcher says are gone for good), a publish waits, as for a full queue, so a
respawning stage loses only what it held when it died. What a stage lost
shows downstream as a gap in the capture's sequence numbers of a lossless
stream: the subscriber counts it (`lost`, `gaps`), never silently.

Across hosts (launch files with `machines:`), an output read on another machine binds a tcp socket per
delivery mode it is read in there (`reliable/tcp`, `latest/tcp`), beside its ipc ones: readers on its own
host keep ipc and the shared-memory ring, and the ring never crosses a host (the tcp sockets get the
buffers themselves). Those tcp sockets are CURVE servers and clients (graph/security.py).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zmq

from graph import shm
from graph.security import Guard, Security
from messages import CodecError, Envelope, Message, decode, encode, encode_eos, is_eos

DELIVERIES = ("reliable", "latest")
RELIABLE_HWM = 16
LATEST_HWM = 100  # deep enough that a burst reaches the subscriber, which keeps only its newest
SEND_WAIT_MS = 20  # a blocked lossless send wakes this often to see whether the node must stop
CREDIT_WAIT_S = 0.01  # likewise a writer waiting for a free slot, and to see subscribers come and go
# a `latest` reader still there this long after end-of-stream is sent its end-of-stream again: ZeroMQ's XPUB
# skips a pipe that a dropped sample left full until its reader's word that it has room arrives, NODROP or not,
# so the one end-of-stream could be lost (a reader under a flooding writer then waited for ever: 3 in 6 runs)
EOS_AGAIN_S = 0.1
# pyzmq's flags as plain ints: its enum operators cost 8 us a look on the hot path (an EVENTS look 11.7 us
# with them, 3.4 without)
_EVENTS, _POLLIN, _NOBLOCK, _SNDMORE = int(zmq.EVENTS), int(zmq.POLLIN), int(zmq.NOBLOCK), int(zmq.SNDMORE)


def _send_frames(sock: zmq.Socket, frames: list[Any], flags: int = 0) -> None:
    """send_multipart without its per-frame enum work (6 us a message instead of 12): a multipart message
    is atomic, so only the first frame can raise zmq.Again."""
    last = len(frames) - 1
    for i, frame in enumerate(frames):
        sock.send(frame, flags | _SNDMORE if i < last else flags, copy=False)


def _recv_frames(sock: zmq.Socket) -> list[Any]:
    """recv_multipart(copy=False, flags=NOBLOCK) likewise (7 us instead of 15); zmq.Again if none."""
    frame = sock.recv(_NOBLOCK, copy=False)
    out = [frame]
    while frame.more:
        frame = sock.recv(_NOBLOCK, copy=False)
        out.append(frame)
    return out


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
    last_seq: int = -1  # of the last sample sent (the heartbeat's measure of what readers have yet to take)
    expected: int = 0  # reliable subscribers a lossless stream waits for (a respawning one included)
    blocked_since: float = 0.0  # monotonic start of the back-pressure wait now under way (0: not waiting)
    ring: shm.Ring | None = None
    security: Security | None = None
    guard: Guard | None = None
    _next_poll: float = 0.0
    _eos_frames: list[Any] | None = None  # the end-of-stream sent, for `latest` readers that may have missed it

    def __post_init__(self) -> None:
        local = [ep for key, ep in self.endpoints.items() if "/" not in key]
        if local and all(shm.used_on(ep) for ep in local):
            self.ring = shm.Ring()
        for key, endpoint in self.endpoints.items():
            mode = _mode(key)
            sock = self.ctx.socket(zmq.XPUB)
            sock.setsockopt(zmq.XPUB_VERBOSER, 1)  # every (un)subscription, so subscribers can be counted
            sock.setsockopt(zmq.LINGER, 2000)
            if mode == "reliable":
                sock.setsockopt(zmq.XPUB_NODROP, 1)
                sock.setsockopt(zmq.SNDHWM, RELIABLE_HWM)
                sock.setsockopt(zmq.SNDTIMEO, SEND_WAIT_MS)  # a full queue: sleep until the reader reads
            else:
                sock.setsockopt(zmq.SNDHWM, LATEST_HWM)
            if self.security is not None:
                self.security.serve(sock, endpoint)
            if self.guard is not None and "/" in key:
                self.guard.watch(sock)
            sock.bind(endpoint)
            self.sockets[key] = sock
            self.subscribers[key] = 0

    def count(self, mode: str) -> int:
        """Subscribers in one delivery mode, over every host."""
        return sum(n for key, n in self.subscribers.items() if _mode(key) == mode)

    def poll_subscriptions(self) -> None:
        """Read pending (un)subscribe notifications to keep subscriber counts current."""
        for key, sock in self.sockets.items():
            while sock.getsockopt(_EVENTS) & _POLLIN:  # a look, not a recv that raises when empty
                note = sock.recv(_NOBLOCK)
                if note[:1] == b"\x01":
                    self.subscribers[key] += 1
                    if key == "reliable" and self.ring is not None:  # the ring's readers: this host's only
                        self.ring.reader_joined()
                elif note[:1] == b"\x00":
                    self.subscribers[key] = max(0, self.subscribers[key] - 1)

    def has_subscribers(self) -> bool:
        self._poll_now_and_then()
        return any(self.subscribers.values())

    def wait_for_subscribers(self, expected: dict[str, int], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while True:
            self.poll_subscriptions()
            if all(self.count(m) >= n for m, n in expected.items()):
                return True
            if time.monotonic() > deadline or self.should_stop():
                return False
            for sock in self.sockets.values():
                sock.poll(20, zmq.POLLIN)

    def wait_for_unsubscribed(self, give_up: Callable[[], bool]) -> bool:
        again = time.monotonic() + EOS_AGAIN_S
        while True:
            self.poll_subscriptions()
            if all(n <= 0 for n in self.subscribers.values()):
                return True
            if give_up():
                return False
            if self._eos_frames is not None and time.monotonic() > again:
                again = time.monotonic() + EOS_AGAIN_S
                for key, sock in self.sockets.items():  # a reader closes its socket at the first it reads
                    if _mode(key) == "latest" and self.subscribers[key]:
                        try:
                            _send_frames(sock, self._eos_frames, _NOBLOCK)
                        except zmq.Again:
                            pass  # still full: the next round
            for sock in self.sockets.values():
                sock.poll(10, zmq.POLLIN)

    def publish(self, msg: Message, origin_ns: int = 0, live: bool = False) -> None:
        if not live and self.count("reliable") < self.expected and not self.should_stop():
            self._wait_until(self._all_listening, eos=False)  # a lossless reader is restarting: wait for it
        frames = encode(self.topic, msg, origin_ns, live)
        ring = self.ring
        big = ring.big_buffers(frames) if ring is not None else []
        whole = frames  # what tcp sockets carry: a ring never crosses a host
        if ring is not None and big:
            self._wait_until(lambda: ring.wait_for_credit(self.subscribers["reliable"], CREDIT_WAIT_S), eos=False)
            frames = ring.put(frames, big)
        self._send(frames, whole=whole)
        # only now: the heartbeat (another thread) tells the watchdog what readers have yet to take, and a
        # sample still being sent when the node froze (SIGSTOP) never reaches them, so they wait on nothing
        self.last_seq = msg.header.seq
        self.sent += 1

    def end_of_stream(self) -> None:
        """EOS must reach every subscriber, so even the lossy socket sends it without dropping."""
        for key, sock in self.sockets.items():
            if _mode(key) == "latest":
                sock.setsockopt(zmq.XPUB_NODROP, 1)
        self._eos_frames = encode_eos(self.topic)
        try:
            self._send(self._eos_frames, eos=True)
        except Stopped:
            pass

    def _all_listening(self) -> bool:
        self.poll_subscriptions()
        if self.count("reliable") >= self.expected:
            return True
        for sock in self.sockets.values():
            sock.poll(int(CREDIT_WAIT_S * 1000), zmq.POLLIN)
        return False

    def _poll_now_and_then(self) -> None:
        now = time.monotonic()
        if now >= self._next_poll:  # tools join and leave at any time
            self._next_poll = now + 0.01
            self.poll_subscriptions()

    def _send(self, frames: list[Any], eos: bool = False, whole: list[Any] | None = None) -> None:
        if "latest" in self.sockets and not self.subscribers["latest"]:
            self.poll_subscriptions()  # a viewer that has just joined (a tool on /stats) gets this very sample
        for key, sock in self.sockets.items():
            out = whole if whole is not None and "/" in key else frames
            if _mode(key) == "latest" and not eos:
                if self.subscribers[key]:
                    _send_frames(sock, out, _NOBLOCK)  # drops when full, never waits
                continue
            # always sent, even to no counted subscriber: one that joined since the last look must get a
            # sample to register its cursor on, or the ring would wait for it forever
            self._wait_until(lambda sock=sock, out=out: _sent(sock, out), eos)
        # after the send, off the sample's path: a subscriber that joined since gets the next one
        self._poll_now_and_then()

    def _wait_until(self, done: Callable[[], bool], eos: bool) -> None:
        """Back-pressure: retry `done`, which itself waits a while for the reader, until it succeeds (time
        counted in waited_s); Stopped when the node is asked to stop and the wait is hopeless."""
        if done():
            return
        started = time.perf_counter()
        self.blocked_since = time.monotonic()  # read by the node's heartbeat: waiting on downstream, not stalled
        try:
            while True:
                if self.should_stop() and (eos or time.perf_counter() - started > 2.0):
                    raise Stopped from None
                self._poll_now_and_then()  # subscribers that left no longer hold us back
                if done():
                    break
        finally:
            self.blocked_since = 0.0
        self.waited_s += time.perf_counter() - started

    def close(self) -> None:
        for sock in self.sockets.values():
            sock.close()
        self.sockets.clear()
        if self.ring is not None:
            self.ring.close()


def _mode(key: str) -> str:
    """A socket's delivery mode: `reliable/tcp` is the `reliable` socket for other hosts."""
    return key.split("/", 1)[0]


def _sent(sock: zmq.Socket, frames: list[Any]) -> bool:
    """Send, waiting up to the socket's SNDTIMEO for room in a full queue."""
    try:
        _send_frames(sock, frames)
        return True
    except zmq.Again:
        return False


@dataclass
class Subscriber:
    """One input: a SUB socket per publisher of its topic, in the input's delivery mode."""

    name: str
    topic: str
    endpoints: list[str]
    delivery: str
    ctx: zmq.Context
    expected: type[Message] | None = None
    borrow: bool = False  # the handler keeps no array it is given: shared memory lends instead of copying
    sockets: list[zmq.Socket] = field(init=False)
    ended_endpoints: set[str] = field(default_factory=set)
    just_closed: list[zmq.Socket] = field(default_factory=list)  # for the owner's poller
    received: int = 0
    dropped: int = 0
    rejected: int = 0
    lost: int = 0  # lossless only: samples missing from the sequence (lost upstream, e.g. a stage restarted)
    gaps: list[tuple[int, int]] = field(default_factory=list)  # their (first, last) seqs, for the owner to report
    last_error: str = ""
    security: Security | None = None

    def __post_init__(self) -> None:
        if self.delivery not in DELIVERIES:
            raise ValueError(f"delivery must be one of {DELIVERIES}, got {self.delivery!r}")
        self.sockets = []
        for endpoint in self.endpoints:
            sock = self.ctx.socket(zmq.SUB)
            sock.setsockopt(zmq.RCVHWM, LATEST_HWM if self.delivery == "latest" else RELIABLE_HWM)
            sock.setsockopt(zmq.LINGER, 0)
            sock.setsockopt(zmq.SUBSCRIBE, b"")
            if self.security is not None:
                self.security.client(sock, endpoint)
            sock.connect(endpoint)
            self.sockets.append(sock)
        self._endpoint_of = {id(sock): ep for sock, ep in zip(self.sockets, self.endpoints, strict=True)}
        self._last_seq: dict[int, int] = {}
        self._shm = shm.Reader(lossless=self.delivery == "reliable")

    @property
    def last_seq(self) -> int:
        """The newest sequence number received (-1: none yet)."""
        return max(self._last_seq.values(), default=-1)

    @property
    def socket(self) -> zmq.Socket:
        return self.sockets[0]

    @property
    def ended(self) -> bool:
        return len(self.ended_endpoints) >= len(self.endpoints)

    def end_stream(self, endpoint: str) -> None:
        """That publisher has ended (its EOS, or the launcher saying it is gone).

        Its socket closes at once: the publisher sees us leave and may exit,
        even while our other inputs are still running.
        """
        if endpoint in self.endpoints and endpoint not in self.ended_endpoints:
            self.ended_endpoints.add(endpoint)
            sock = self.sockets[self.endpoints.index(endpoint)]
            self.just_closed.append(sock)
            sock.close()

    def receive(self, sock: zmq.Socket | None = None) -> list[Envelope]:
        """The next sample of one publisher (in `latest` mode: the newest that has arrived, then its
        end-of-stream if that has arrived too); [] if none or malformed.

        `latest` drains the socket first and opens only the newest sample (the older ones are never copied
        out of the ring nor decoded: counted as dropped by their sequence numbers); a borrowing `latest`
        subscriber gets it in place, its envelope's `lease` to ask after use (graph/shm.py)."""
        sock = sock or self.sockets[0]
        if self.delivery != "latest":
            while not sock.closed and sock.getsockopt(_EVENTS) & _POLLIN:
                env = self._open(_recv_frames(sock))
                if env is None:
                    continue  # stale in the ring (cannot happen to a lossless reader's cursor) or malformed
                if env.eos:
                    self.end_stream(self._endpoint_of[id(sock)])
                    return [env]
                return self._count(sock, env)
            return []
        pending: list[list[Any]] = []
        eos: Envelope | None = None
        while not sock.closed and sock.getsockopt(_EVENTS) & _POLLIN:  # a look: no raising recv at the end
            raw = _recv_frames(sock)
            if is_eos(raw):
                eos = decode(raw)
                break
            pending.append(raw)
            if len(pending) > 4:  # a backlog of whole frames (tcp) need not all be held: the newest few do
                del pending[0]
        newest: Envelope | None = None
        while pending and newest is None:  # newest first: an older one only if the newest cannot be read
            newest = self._open(pending.pop())
        out = self._count(sock, newest)
        if eos is not None:
            self.end_stream(self._endpoint_of[id(sock)])
            out.append(eos)
        return out

    def _open(self, raw: list[Any]) -> Envelope | None:
        """One received message decoded, its buffers taken from the ring; None (counted) if stale or bad."""
        lease = None
        try:
            if shm.Reader.carries(raw):
                if self.borrow and self.delivery == "latest":
                    lent = self._shm.lend(raw)
                    frames, lease = lent if lent is not None else (None, None)
                else:
                    frames = self._shm.take(raw, self.borrow)
                if frames is None:  # the publisher reused the slot before we read it: stale
                    self.dropped += 1
                    return None
                raw = frames
            env = decode(raw, self.expected)
        except (CodecError, ValueError) as exc:
            self.rejected += 1
            self.last_error = str(exc)
            return None
        env.lease = lease
        return env

    def _count(self, sock: zmq.Socket, env: Envelope | None) -> list[Envelope]:
        if env is None:
            return []
        self.received += 1
        key = id(sock)
        seq = env.message.header.seq
        last = self._last_seq.get(key, -1)
        if self.delivery == "latest":
            if seq > last + 1:
                self.dropped += seq - last - 1  # stale ones drained unhandled (or lost before we joined)
        elif seq > last + 1 and key in self._last_seq and not env.live:
            # a gap in a lossless stream (a live one skips frames by design): lost upstream, say so
            self.lost += seq - last - 1
            self.gaps.append((last + 1, seq - 1))
        self._last_seq[key] = seq
        return [env]

    def close(self) -> None:
        for sock in self.sockets:
            if not sock.closed:
                sock.close()
        self._shm.close()
