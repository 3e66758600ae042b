"""The node runtime: the one base class every process of the graph runs on.

A node declares its ports as class attributes and gets one loop:

    class Segment(Node):
        Params = SegmentParams                      # pydantic, extra="forbid"
        inputs = {"frame": Port("/camera/image", Image)}
        outputs = {"labels": Port("/segment/labels", LabelImage)}

        def on_frame(self, msg: Image) -> None:     # one handler per input
            self.publish("labels", ...)

A source node has no inputs and implements `step()` (produce one sample,
return False at the end of the stream). The runtime owns everything else:
sockets, the readiness barrier, SIGINT/SIGTERM, end-of-stream propagation,
`/stats`, and the heartbeat the launcher's watchdog reads (launch/watchdog.py).
`self.now` is the stamp of the input being handled: node logic never reads
the wall clock.

The heartbeat is a thread with its own socket, so it says what the main
thread is doing even while that thread is stuck (in a handler, a driver's
read, a back-pressured send): a node that stops beating is frozen or gone, one
that beats but does not progress is stuck, and one whose publisher waits is
held up by whoever reads it.

On a graph across hosts the config carries `security` (this machine's keys: graph/security.py) and
`clock_offset_ns` (this host's wall clock minus the launcher's, measured by its agent on the heartbeats):
latency stamps (`origin_ns`) are kept in the launcher's time, so a hop between hosts whose clocks
disagree reads its real latency. Source time (`header.stamp_ns`) stays the capturing host's.
"""

from __future__ import annotations

import gc
import json
import resource
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import zmq
from pydantic import BaseModel, ConfigDict

from graph.security import Guard, Security
from graph.transport import Publisher, Stopped, Subscriber
from messages import Header, InputStats, Message, NodeStats

STATS_TOPIC = "/stats"
STATS_PERIOD_S = 1.0
DRAIN_TIMEOUT_S = 3.0
READY_TIMEOUT_S = 30.0
LATENCY_WINDOW = 5000  # latency percentiles over the last N messages
EXIT_WAIT_S = 10.0  # how long outputs wait for subscribers to drain at the end
HEARTBEAT_S = 0.5  # the watchdog names a node silent for a few of these (launch/watchdog.py)


class NodeError(Exception):
    """A problem the user can fix (bad file, missing camera): one line, exit code 2."""


class NodeParams(BaseModel):
    """Base of every node's parameters: unknown keys are errors, as in the launch file."""

    model_config = ConfigDict(extra="forbid")


@dataclass(frozen=True)
class Port:
    topic: str
    type: type[Message]
    optional: bool = False  # a launch without a publisher leaves it unconnected
    borrowed: bool = False  # the handler keeps no array of the message: it may read them in place


class Node:
    Params: ClassVar[type[NodeParams]] = NodeParams
    inputs: ClassVar[dict[str, Port]] = {}
    outputs: ClassVar[dict[str, Port]] = {}
    subscribes_all: ClassVar[bool] = False  # the recorder: every topic of the graph

    def __init__(self, config: dict[str, Any]) -> None:
        self.name: str = config["name"]
        self.params = self.Params.model_validate(config.get("params", {}))
        self.config = config
        self.now: int = 0  # stamp_ns of the sample being handled
        self.live = False  # whether the stream being handled is a paced live stream
        self._origin_ns = 0
        self._stopping = False
        self._hard_stop = False  # a second signal: exit without waiting for subscribers
        self._stop_at = 0.0
        self._latencies: deque[float] = deque(maxlen=LATENCY_WINDOW)  # bounded: nodes may run for hours
        self._arrivals: deque[float] = deque(maxlen=LATENCY_WINDOW)  # capture -> this handler's start
        self._published_at: int | None = None
        self._held: list[tuple[str, Message, int, bool]] | None = None  # outputs of a lent sample's handler
        self._subs: dict[str, Subscriber] = {}  # the inputs' subscribers, once `_open` has made them
        self._lapped = 0  # lent samples overwritten during their handler: outputs dropped, never published
        self._cpu_s = 0.0
        self._cpu_at_start = 0.0
        self._handled = 0
        self._first_wall = 0.0
        self._last_wall = 0.0
        self._extra_stats: dict[str, float | int | str] = {}
        self._doing: tuple[str, int, float] | None = None  # (input or "step", seq, monotonic start): for the beat
        self._beat_stop = threading.Event()
        self._offset_ns = int(config.get("clock_offset_ns", 0))
        self._security = Security.from_config(config.get("security"))
        self._guard: Guard | None = None

    def _clock_ns(self) -> int:
        """Wall time for latencies, in the launcher's clock (this host's offset taken out)."""
        return time.time_ns() - self._offset_ns

    # -- overridable hooks ---------------------------------------------------------
    @classmethod
    def ports(cls, params: NodeParams) -> tuple[dict[str, Port], dict[str, Port]]:
        """Ports for these parameters; override when they depend on params."""
        return dict(cls.inputs), dict(cls.outputs)

    def setup(self) -> None:
        """Open files and devices; raise NodeError for a user-fixable problem."""

    def step(self) -> bool:
        """Sources only: produce one sample; False = end of stream."""
        raise NotImplementedError

    def on_end(self) -> None:
        """All inputs ended (or the node was stopped): flush and close outputs."""

    def before_stats(self) -> None:
        """Just before each `/stats` message (once a second, and the final one): the place for figures too
        costly to recompute per sample; `set_stat` them here."""

    # -- API for subclasses --------------------------------------------------------
    def publish(self, output: str, msg: Message) -> None:
        origin = self._origin_ns or self._clock_ns()
        if self._held is not None:  # handling a sample read in place: sent once it is known whole (_handle)
            self._held.append((output, msg, origin, self.live))
            return
        self._pubs[output].publish(msg, origin, self.live)
        if self._published_at is None:
            self._published_at = self._clock_ns()

    def ended(self, input_name: str) -> bool:
        """Whether every publisher of an input has ended (end-of-stream, or gone): a join can stop waiting
        for it. False for an input this node does not have."""
        sub = self._subs.get(input_name)
        return bool(sub is not None and sub.ended)

    def wanted(self, output: str) -> bool:
        """Whether anyone subscribes to `output` now: a message no one reads need not be built."""
        return self._pubs[output].has_subscribers()

    def begin_sample(self, header: Header, live: bool = False) -> None:
        """Sources: mark the start of a new sample (the source is the only clock reader)."""
        self.now = header.stamp_ns
        self._origin_ns = self._clock_ns()
        self.live = live

    def set_stat(self, key: str, value: float | int | str) -> None:
        self._extra_stats[key] = value

    @property
    def stopping(self) -> bool:
        return self._stopping

    def log(self, text: str) -> None:
        print(text, flush=True)

    # -- runtime -------------------------------------------------------------------
    def _open(self) -> None:
        self._ctx = zmq.Context.instance()
        self._pubs: dict[str, Publisher] = {}
        self._subs: dict[str, Subscriber] = {}
        self._handlers: dict[str, Any] = {}
        self._gone: set[str] = set()
        sec = self._security
        if sec is not None and any("/" in k for o in self.config.get("outputs", {}).values() for k in o["endpoints"]):
            self._guard = Guard(self._ctx, sec)  # only listed keys subscribe; the others are counted
        for name, spec in self.config.get("outputs", {}).items():
            self._pubs[name] = Publisher(spec["topic"], spec["endpoints"], self._ctx, lambda: self._stopping,
                                         security=sec, guard=self._guard)
            if spec["topic"] != STATS_TOPIC:  # /stats readers come and go (they never hold a node)
                self._pubs[name].expected = spec.get("subscribers", {}).get("reliable", 0)
        inputs, _ = self.ports(self.params)
        for name, spec in self.config.get("inputs", {}).items():
            port = inputs.get(name)
            handler = getattr(self, f"on_{name}", None)
            if handler is None and type(self).on_message is not Node.on_message:
                handler = self.on_message  # the catch-all of nodes without declared inputs (the recorder)
            if handler is None:
                raise NodeError(f"node {self.name}: input {name!r} has no handler on_{name}()")
            self._handlers[name] = handler
            self._subs[name] = Subscriber(
                name, spec["topic"], spec["endpoints"], spec.get("delivery", "reliable"),
                self._ctx, port.type if port else None, borrow=bool(port and port.borrowed), security=sec,
            )
        self._control = self._ctx.socket(zmq.SUB)
        self._control.setsockopt(zmq.SUBSCRIBE, b"")
        self._report = self._ctx.socket(zmq.PUSH)
        self._report.setsockopt(zmq.LINGER, 3000)
        if "control" in self.config:
            self._connect(self._control, self.config["control"])
            self._connect(self._report, self.config["report"])
        self._started = "control" not in self.config

    def _connect(self, sock: zmq.Socket, endpoint: str) -> None:
        if self._security is not None:
            self._security.client(sock, endpoint)
        sock.connect(endpoint)

    def _report_event(self, event: str, **data: Any) -> None:
        if "report" in self.config:
            self._report.send_json({"node": self.name, "event": event, **data})

    def _install_signals(self) -> None:
        def on_signal(signum: int, _frame: Any) -> None:
            if self._stopping:
                self._hard_stop = True
            self._stopping = True
            self._stop_at = time.monotonic()

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)

    def _poll_control(self, timeout_ms: int = 0) -> None:
        if not self._control.poll(timeout_ms, zmq.POLLIN):
            return
        while True:
            try:
                cmd = self._control.recv_string(zmq.NOBLOCK)
            except zmq.Again:
                return
            if cmd == "start":
                self._started = True
            elif cmd == "stop" and not self._stopping:
                self._stopping = True
                self._stop_at = time.monotonic()
            elif cmd.startswith("gone "):
                self._peer_gone(cmd[5:])

    def _peer_gone(self, node: str) -> None:
        """A peer finished or died for good: its streams have ended, EOS seen or not, and a lossless output
        no longer waits for it to listen again."""
        if node in self._gone:
            return
        self._gone.add(node)
        for name, spec in self.config.get("inputs", {}).items():
            for endpoint in spec.get("publishers", {}).get(node, []):
                if name in self._subs:
                    self._subs[name].end_stream(endpoint)
        for name, spec in self.config.get("outputs", {}).items():
            if spec.get("readers", {}).get(node) == "reliable" and name in self._pubs:
                self._pubs[name].expected -= 1

    def _handle(self, name: str, handler: Any, msg: Message, origin_ns: int, live: bool, lease: Any = None) -> None:
        """Run one handler. With a `lease` (a `latest` sample read in place from shared memory) what the
        handler publishes is held until it returns, then sent if the slot was not overwritten meanwhile
        (the seqlock looked at again), else dropped and counted: torn input never leaves the node."""
        self.topic = self._subs[name].topic
        self.now = msg.header.stamp_ns
        self._origin_ns = origin_ns
        self.live = live
        self._published_at = None
        if origin_ns:
            self._arrivals.append((self._clock_ns() - origin_ns) / 1e6)
        self._doing = (name, msg.header.seq, time.monotonic())
        cpu0 = time.thread_time()
        if lease is None:
            handler(msg)
        else:
            self._held = []
            try:
                handler(msg)
            finally:
                held, self._held = self._held, None
            if lease.intact():
                for output, out, origin, out_live in held:
                    self._pubs[output].publish(out, origin, out_live)
                    if self._published_at is None:
                        self._published_at = self._clock_ns()
            else:
                self._lapped += 1
                self._subs[name].dropped += 1
        self._cpu_s += time.thread_time() - cpu0
        self._doing = None
        if origin_ns:  # to this node's first output (what the next node waits for), or to the end of handling
            self._latencies.append(((self._published_at or self._clock_ns()) - origin_ns) / 1e6)
        self._count_handled()

    def _count_handled(self) -> None:
        self._handled += 1
        now = time.monotonic()
        self._first_wall = self._first_wall or now
        self._last_wall = now

    def _stats(self, final: bool = False) -> NodeStats:
        self.before_stats()
        lat = np.array(self._latencies) if self._latencies else None
        span = self._last_wall - self._first_wall
        usage = resource.getrusage(resource.RUSAGE_SELF)
        n = self._handled
        cpu_s = usage.ru_utime + usage.ru_stime - self._cpu_at_start
        return NodeStats(
            header=Header(seq=0, stamp_ns=self.now, frame_id=self.name),
            node=self.name,
            final=final,
            inputs={
                k: InputStats(received=s.received, dropped=s.dropped, rejected=s.rejected, lost=s.lost)
                for k, s in self._subs.items()
            },
            published={k: p.sent for k, p in self._pubs.items()},
            handled=self._handled,
            rate_hz=(self._handled - 1) / span if span > 0 else 0.0,
            latency_ms_p50=float(np.percentile(lat, 50)) if lat is not None else None,
            latency_ms_p99=float(np.percentile(lat, 99)) if lat is not None else None,
            cpu_ms_per_msg=cpu_s * 1e3 / n if n else None,
            rss_mb=usage.ru_maxrss / 1024,
            pss_mb=_pss_mb(),
            extra={**self._extra_stats, **({"refused": self._guard.refused} if self._guard else {}),
                   **({"lapped": self._lapped} if self._lapped else {}),
                   "handler_cpu_ms": self._cpu_s * 1e3 / max(self._handled, 1),
                   **({"arrival_ms_p50": float(np.percentile(self._arrivals, 50))} if self._arrivals else {})},
        )

    def _publish_stats(self, final: bool = False) -> NodeStats:
        stats = self._stats(final)
        for pub in self._pubs.values():
            if pub.topic == STATS_TOPIC:
                pub.publish(stats)
        return stats

    def _wait_ready(self) -> None:
        expected = self.config.get("outputs", {})
        for name, pub in self._pubs.items():
            want = expected[name].get("subscribers", {})
            if not pub.wait_for_subscribers(want, READY_TIMEOUT_S):
                if self._stopping:
                    return
                raise NodeError(
                    f"node {self.name}: output {pub.topic} got {pub.subscribers} subscribers, "
                    f"expected {want} within {READY_TIMEOUT_S:.0f} s"
                )
        next_report = 0.0
        while not self._started and not self._stopping:
            if time.monotonic() >= next_report:  # repeated: the launcher's answer may predate our subscription
                self._report_event("ready")
                next_report = time.monotonic() + 0.5
            self._poll_control(50)
        usage = resource.getrusage(resource.RUSAGE_SELF)
        self._cpu_at_start = usage.ru_utime + usage.ru_stime  # start-up (imports, LUTs) is not per-message cost

    # -- heartbeat -----------------------------------------------------------------
    def _beat(self) -> dict[str, Any]:
        """What the main thread is doing now, and the counters that show whether it progresses (read from the
        heartbeat thread: plain attribute reads, no socket of the main thread)."""
        now = time.monotonic()
        doing = self._doing
        return {
            "node": self.name, "event": "beat", "handled": self._handled,
            "doing": None if doing is None else {"what": doing[0], "seq": doing[1], "for_s": round(now - doing[2], 3)},
            "blocked": {p.topic: round(now - p.blocked_since, 3) for p in list(self._pubs.values())
                        if p.blocked_since and p.topic != STATS_TOPIC},
            "inputs": {k: {"topic": s.topic, "seq": s.last_seq, "received": s.received, "lost": s.lost,
                           "ended": s.ended} for k, s in list(self._subs.items())},
            "published": {p.topic: p.last_seq for p in list(self._pubs.values()) if p.topic != STATS_TOPIC},
        }

    def _heartbeat(self) -> None:
        sock = self._ctx.socket(zmq.PUSH)
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.SNDHWM, 4)  # a launcher that does not read (stopped itself) gets no backlog
        self._connect(sock, self.config["report"])
        try:
            while not self._beat_stop.wait(HEARTBEAT_S):
                try:
                    sock.send_json(self._beat(), zmq.NOBLOCK)
                except zmq.Again:
                    pass
        finally:
            sock.close()

    def _report_gaps(self) -> None:
        """Frames missing from a lossless input, told to the launcher at once: the count must outlive us."""
        for name, sub in self._subs.items():
            while sub.gaps:
                first, last = sub.gaps.pop(0)
                self._report_event("lost", input=name, topic=sub.topic, first=first, last=last)

    def run(self) -> int:
        self._install_signals()
        self._open()
        beat: threading.Thread | None = None
        try:
            self.setup()
            gc.freeze()  # what setup built lives as long as the node: collections stop walking it (-7 % CPU)
            self._wait_ready()
            if "report" in self.config:
                beat = threading.Thread(target=self._heartbeat, name="heartbeat", daemon=True)
                beat.start()
            if self._subs:
                self._loop_inputs()
            else:
                self._loop_source()
            self.on_end()
        except Stopped:
            self.on_end()
        finally:
            for sub in self._subs.values():
                sub.close()  # unsubscribes: upstream may now exit
            self._end_outputs([p for p in self._pubs.values() if p.topic != STATS_TOPIC])
            final = self._publish_stats(final=True)
            self._end_outputs([p for p in self._pubs.values() if p.topic == STATS_TOPIC])
            self._report_gaps()
            self._report_event("final", stats=final.model_dump(mode="json"))
            for s in self._subs.values():
                if s.rejected:
                    self.log(f"{s.name}: rejected {s.rejected} malformed message(s); last: {s.last_error}")
            self._beat_stop.set()
            if beat is not None:
                beat.join()  # its socket closes before the context ends
            self._close()
        return 0

    def _end_outputs(self, pubs: list[Publisher]) -> None:
        """EOS on each output, then wait until its subscribers have read it and left.

        Messages still queued in a socket buffer when a process exits can be
        lost by ZeroMQ, so a publisher outlives its subscribers' last read.
        """
        for pub in pubs:
            pub.end_of_stream()
        deadline = time.monotonic() + EXIT_WAIT_S
        for pub in pubs:
            pub.wait_for_unsubscribed(lambda: time.monotonic() > deadline or self._hard_stop)

    def _close(self) -> None:
        """Flush queued sends before the interpreter frees the buffers they point into."""
        for pub in self._pubs.values():
            pub.close()
        self._control.close(linger=0)
        self._report.close()
        if self._guard is not None:
            self._guard.close()  # its monitors close before the context ends
        self._ctx.term()

    def _loop_source(self) -> None:
        next_stats = time.monotonic() + STATS_PERIOD_S
        while not self._stopping:
            self._doing = ("step", self._handled, time.monotonic())
            if not self.step():
                break
            self._doing = None
            self._count_handled()
            self._poll_control()
            if time.monotonic() > next_stats:
                self._publish_stats()
                next_stats = time.monotonic() + STATS_PERIOD_S

    def _loop_inputs(self) -> None:
        poller = zmq.Poller()
        by_socket = {}
        for name, sub in self._subs.items():
            for sock in sub.sockets:
                poller.register(sock, zmq.POLLIN)
                by_socket[sock] = (name, sub, self._handlers[name])
        poller.register(self._control, zmq.POLLIN)
        next_stats = time.monotonic() + STATS_PERIOD_S
        # /stats never keeps a node alive: two nodes watching each other's stats would wait forever
        data = [s for s in self._subs.values() if s.topic != STATS_TOPIC] or list(self._subs.values())
        while not all(s.ended for s in data):
            if self._stopping and time.monotonic() - self._stop_at > DRAIN_TIMEOUT_S:
                break
            events = dict(poller.poll(100))
            if self._control in events:
                self._poll_control()
            for sock in events:
                if sock is self._control:
                    continue
                name, sub, handler = by_socket[sock]
                for env in sub.receive(sock):
                    if sub.gaps:
                        self._report_gaps()
                    if env.message is not None:
                        self._handle(name, handler, env.message, env.origin_ns, env.live, env.lease)
            for sub in self._subs.values():
                while sub.just_closed:
                    poller.unregister(sub.just_closed.pop())
            if time.monotonic() > next_stats:
                self._publish_stats()
                next_stats = time.monotonic() + STATS_PERIOD_S

    def on_message(self, msg: Message) -> None:  # pragma: no cover - replaced by on_<input>
        raise NotImplementedError


def _pss_mb() -> float:
    """Proportional resident size: shared pages (libraries, shared-memory rings) split among their users,
    so the nodes' figures add up to what the graph really holds."""
    try:
        for line in open("/proc/self/smaps_rollup"):
            if line.startswith("Pss:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def run_node(cls: type[Node], config: dict[str, Any]) -> int:
    """Process entry: run the node, turning user-fixable problems into one line + exit 2."""
    try:
        node = cls(config)
        return node.run()
    except NodeError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 2


def load_config(path: str) -> dict[str, Any]:
    with open(path) as fh:
        return json.load(fh)

