"""The recorder's log split by size or time, as rosbag2 splits a bag: `session_0.mcap`, `session_1.mcap`, ...

`split: off` (the default) writes one `session.mcap`, as before. With a limit, each split is a whole MCAP
file (its own schemas, channels, metadata, summary and index: it reads alone), closed and synced before the
next one is opened, so a crash spoils at most the split being written. A split ends on a message boundary,
and a message's Foxglove views always go into its split. Time is source time (the messages' stamps), so a
run splits the same way every time; a size is about the file's (chunks are not compressed). The readers
(`mcap_io.log_files`) read a split set back as one log.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from messages import Message
from nodes.record.mcap_io import LogWriter, split_path

if TYPE_CHECKING:
    from messages.foxglove import View

SPLIT_FORMS = "off, a size (256MB; B, KB, MB, GB), a source time (60s; s, min, h), or both (256MB,60s)"
_UNITS = {"b": 1, "kb": 10**3, "mb": 10**6, "gb": 10**9, "s": 1, "min": 60, "h": 3600}
_PART = re.compile(r"(\d+(?:\.\d+)?)(b|kb|mb|gb|s|min|h)")


@dataclass(frozen=True)
class SplitLimit:
    """Where a split ends: past `bytes`, or `seconds` of source time after its first message."""

    bytes: int | None = None
    seconds: float | None = None

    @classmethod
    def parse(cls, text: str) -> SplitLimit | None:
        """`off` -> None; `256MB`, `60s`, `1.5GB,10min`; ValueError naming the accepted forms."""
        text = text.strip().lower()
        if text == "off":
            return None
        size: int | None = None
        seconds: float | None = None
        for part in text.split(","):
            m = _PART.fullmatch(part.strip())
            amount = float(m[1]) * _UNITS[m[2]] if m else 0.0
            is_size = bool(m) and m[2].endswith("b")
            if not m or amount <= 0 or (size if is_size else seconds) is not None:
                raise ValueError(f"split {text!r} is not one of the accepted forms: {SPLIT_FORMS}")
            if is_size:
                size = max(1, round(amount))
            else:
                seconds = amount
        return cls(size, seconds)

    def past_time(self, first_ns: int, stamp_ns: int) -> bool:
        """A message stamped `stamp_ns` lies past the time limit of the split begun at `first_ns`."""
        return self.seconds is not None and stamp_ns - first_ns >= self.seconds * 1e9

    def full(self, size: int) -> bool:
        return self.bytes is not None and size >= self.bytes


class SplitLog:
    """One session's log: `path` itself without a limit, else `path`'s numbered splits, opened as needed
    (no empty split is left at the end). Counts are the session's, over every split."""

    def __init__(self, path: Path, limit: SplitLimit | None, metadata: dict[str, dict[str, str]]) -> None:
        self.path = path
        self.limit = limit
        self.metadata = metadata
        self.paths: list[Path] = []
        self.counts: dict[str, int] = {}
        self.view_counts: dict[str, int] = {}
        self.current: LogWriter | None = None
        self.first_ns = 0
        self._open()  # at once: the session's file exists (with its metadata) before the first message

    def _open(self) -> None:
        path = self.path if self.limit is None else split_path(self.path, len(self.paths))
        self.current = LogWriter(path)
        self.paths.append(path)
        for name, data in self.metadata.items():
            self.current.metadata(name, data)

    def _close(self) -> None:
        if self.current is not None:
            log, self.current = self.current, None
            log.close()
            for mine, theirs in ((self.counts, log.counts), (self.view_counts, log.view_counts)):
                for topic, n in theirs.items():
                    mine[topic] = mine.get(topic, 0) + n

    def write(self, topic: str, msg: Message, views: Iterable[View] = ()) -> None:
        """`msg` and its Foxglove views, into one split; the split closes first when `msg` is past its
        time, or after, when it has reached its size."""
        stamp = msg.header.stamp_ns
        if self.limit and self.current is not None and self.current.size and \
                self.limit.past_time(self.first_ns, stamp):
            self._close()
        if self.current is None:
            self._open()
        log = self.current
        assert log is not None
        if not log.size:
            self.first_ns = stamp  # the time limit counts from the split's first message
        log.write(topic, msg)
        for view in views:
            log.write_view(topic, view, msg)
        if self.limit and self.limit.full(log.size):
            self._close()

    def flush(self) -> None:
        if self.current is not None:
            self.current.flush()

    def close(self) -> None:
        self._close()
