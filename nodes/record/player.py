"""Player node: republishes recorded topics with their recorded headers.

    - node:
        name: player
        module: nodes.record.player
        params: {path: session.mcap, topics: [/markers], rate: 0, loop: false, start_offset: 0}

`rate: 0` plays as fast as the graph takes the messages (lossless); `rate: 1`
at the recorded pace (recorded stamps, not the arrival times, set the pace).
`path` may name a split log (`mcap_io.log_files`): its splits play as one.
"""

from __future__ import annotations

import time

from mcap.exceptions import McapError
from mcap.reader import make_reader

from graph import Node, NodeError, NodeParams, Port
from messages import MESSAGE_TYPES
from nodes.record.mcap_io import VIEW_OF, LogError, LogSource, log_files, read_log


class PlayerParams(NodeParams):
    path: str
    topics: list[str] = []  # empty: every recorded topic but /stats
    rate: float = 0.0
    loop: bool = False
    start_offset: float = 0.0  # seconds from the start of the log


def recorded_topics(source: LogSource) -> dict[str, str]:
    """topic -> message type name, from the channels and schemas of every split (Foxglove's views are not
    ours): one split may lack a topic that another has."""
    out = {}
    for path in log_files(source):
        try:
            with open(path, "rb") as fh:
                summary = make_reader(fh).get_summary()
        except (OSError, McapError, ValueError, EOFError) as exc:
            raise LogError(f"{path}: cannot read the log's summary ({exc})") from None
        if summary is None:
            raise LogError(f"{path}: the log has no summary (truncated?); `python -m launch.replay info` reads it")
        for ch in summary.channels.values():
            schema = summary.schemas.get(ch.schema_id)
            if schema is not None and VIEW_OF not in ch.metadata:
                out.setdefault(ch.topic, schema.name.removeprefix("easymocap."))
    return out


def port_name(topic: str) -> str:
    return topic.strip("/").replace("/", "_") or "root"


class PlayerNode(Node):
    Params = PlayerParams

    @classmethod
    def ports(cls, params: PlayerParams) -> tuple[dict[str, Port], dict[str, Port]]:
        try:
            recorded = recorded_topics(params.path)
        except LogError:
            return {}, {}  # setup() reports the problem as one line
        wanted = params.topics or [t for t in recorded if t != "/stats"]
        return {}, {port_name(t): Port(t, MESSAGE_TYPES[recorded[t]]) for t in wanted
                    if t in recorded and recorded[t] in MESSAGE_TYPES}

    def setup(self) -> None:
        path = self.params.path
        try:
            recorded = recorded_topics(path)
        except LogError as exc:
            raise NodeError(str(exc)) from None
        missing = [t for t in self.params.topics if t not in recorded]
        if missing:
            raise NodeError(f"player: {path} has no topic {missing[0]} (recorded: {', '.join(sorted(recorded))})")
        _, outputs = self.ports(self.params)
        self.by_topic = {p.topic: name for name, p in outputs.items()}
        self._restart()
        self.played = 0

    def _restart(self) -> None:
        self.messages = read_log(self.params.path, list(self.by_topic))
        self.t0_log: int | None = None
        self.t0_wall = time.monotonic()

    def step(self) -> bool:
        try:
            m = next(self.messages, None)
        except LogError as exc:
            self.log(str(exc))
            return False
        if m is None:
            if self.params.loop and self.played:
                self._restart()
                return True
            self.log(f"played {self.played} messages")
            return False
        if self.t0_log is None:
            self.t0_log = m.log_time
        offset = (m.log_time - self.t0_log) / 1e9
        if offset < self.params.start_offset:
            return True
        if self.params.rate > 0:
            delay = self.t0_wall + (offset - self.params.start_offset) / self.params.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        self.begin_sample(m.message.header, live=self.params.rate > 0)
        self.publish(self.by_topic[m.topic], m.message)
        self.played += 1
        return True


NODE = PlayerNode
