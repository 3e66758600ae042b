"""Joining streams of unsynchronised sources by source time: one policy for every node that pairs samples.

Webcams are not synchronised: two frames belong together when their stamps are within `tolerance_ns` (half a
frame period), never by sequence number (two cameras count from different starts and drop different frames).
`StampJoin` keeps each stream's samples in stamp order and emits a set as soon as every stream has one
within the tolerance of the earliest waiting; a sample that can no longer be matched (another stream has moved
past it) is dropped as unpaired, one older than the last set emitted as late. Nothing is ever mixed: a set
holds one sample per stream or is not emitted. Memory is bounded: a stream that stops leaves at most
`max_wait` samples of each other stream waiting (then the oldest are dropped as unpaired).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass
class JoinStats:
    sets: int = 0
    unpaired: dict[str, int] = field(default_factory=dict)  # per stream: dropped without a partner
    late: dict[str, int] = field(default_factory=dict)  # per stream: arrived after its moment was emitted
    spread_ns: deque[int] = field(default_factory=lambda: deque(maxlen=5000))  # newest - oldest stamp per set

    def spread_ms(self, q: float) -> float | None:
        """A percentile of how far apart each set's stamps were (the cameras' lack of synchronisation)."""
        if not self.spread_ns:
            return None
        ordered = sorted(self.spread_ns)
        return ordered[min(len(ordered) - 1, int(q / 100 * len(ordered)))] / 1e6


class StampJoin(Generic[T]):
    """`push(stream, stamp_ns, sample)` -> the sets completed, each a list in `streams` order."""

    def __init__(self, streams: Sequence[str], tolerance_ns: int, max_wait: int = 30) -> None:
        if len(set(streams)) != len(streams) or not streams:
            raise ValueError(f"streams must be distinct and not empty, got {list(streams)}")
        self.streams = list(streams)
        self.tolerance_ns = tolerance_ns
        self.max_wait = max_wait
        self.queues: dict[str, deque[tuple[int, T]]] = {s: deque() for s in self.streams}
        self.stats = JoinStats(unpaired={s: 0 for s in self.streams}, late={s: 0 for s in self.streams})
        self.last_ns: int | None = None  # the stamp of the last set emitted (its earliest)
        self.ended: set[str] = set()

    def push(self, stream: str, stamp_ns: int, sample: T) -> list[list[T]]:
        q = self.queues[stream]
        if (self.last_ns is not None and stamp_ns <= self.last_ns + self.tolerance_ns) or (q and stamp_ns <= q[-1][0]):
            self.stats.late[stream] += 1  # its moment is gone (or it is out of order within its stream)
            return []
        q.append((stamp_ns, sample))
        while len(q) > self.max_wait:
            q.popleft()
            self.stats.unpaired[stream] += 1
        return self._emit()

    def end(self, stream: str) -> None:
        """A stream ended: what the others hold (and will get) can no longer be paired."""
        self.ended.add(stream)
        self._emit()

    def _emit(self) -> list[list[T]]:
        out = []
        while True:
            if any(not self.queues[s] for s in self.streams):
                if self.ended & {s for s in self.streams if not self.queues[s]}:
                    for s in self.streams:  # a stream that ended empty: nothing left can be paired
                        self.stats.unpaired[s] += len(self.queues[s])
                        self.queues[s].clear()
                return out
            heads = {s: self.queues[s][0][0] for s in self.streams}
            first = min(heads, key=heads.__getitem__)
            if max(heads.values()) - heads[first] <= self.tolerance_ns:
                stamps = [self.queues[s].popleft() for s in self.streams]
                self.stats.sets += 1
                self.stats.spread_ns.append(max(heads.values()) - heads[first])
                self.last_ns = heads[first]
                out.append([sample for _, sample in stamps])
            else:  # another stream has moved past the earliest: it will never have a partner there
                self.queues[first].popleft()
                self.stats.unpaired[first] += 1
