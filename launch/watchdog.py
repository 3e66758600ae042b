"""The launcher's watchdog: which node holds the graph up, since when, and what it left undone.

Every node beats twice a second from a thread of its own (graph/node.py):
what its main thread is doing, its counters, and which of its publishers wait
on back-pressure. From that the watchdog tells three things apart:

* frozen: no beat for `STALL_S` (SIGSTOP, swapped out, the interpreter stuck);
* stuck: beating, but one handler (or a source's step) has run for `STALL_S`;
* starved of nothing: it made no progress for `STALL_S` although its
  publishers sent it more since (inputs wait).

A node whose own publisher is blocked is not stalled: it waits on whoever
reads it, and the line naming that reader says so ("the graph waits on
segment: capture blocked 3.1 s on /camera/image"). Each stall is one line
when found (within `STALL_S` + a beat, under the 5 s the launcher promises)
and one when it ends, is in `watchdog.json` beside `graph.json` (for
`launch.tools stats`) and in summary.json.

Frames a lossless input misses (a gap in the capture's sequence numbers, told
by the node that sees it, at once) are kept as ranges of seqs per node that
missed them, with the reason: the restart of the stage that held them. A
frame one reader missed may have reached another (a recorder behind the
pipeline when the stage died), so each range says who missed it; a frame seen
missing again further down the same reader's path (the skeleton after the
components) counts once in the total.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from launch.plan import Plan

STALL_S = 3.0  # beats come every 0.5 s: six missed, or one handler this long, is a stall
MAX_RANGES = 200  # lost seq ranges kept for summary.json (the count is always whole)


@dataclass
class Stall:
    node: str
    started: float  # monotonic: the last beat (frozen), the handler's start (stuck) or the last progress
    why: str
    line: str = ""
    ended: float = 0.0
    action: str = ""  # what stall_timeout did: killed / stopped the graph

    def as_json(self, t0: float, now: float) -> dict[str, Any]:
        return {"node": self.node, "at_s": round(self.started - t0, 3),
                "for_s": round((self.ended or now) - self.started, 3), "why": self.why,
                "ongoing": not self.ended, **({"action": self.action} if self.action else {})}


@dataclass
class Health:
    """What the watchdog knows of one running process of a node."""

    since: float  # watched from (the graph's start, or the respawned process's readiness)
    beat: dict[str, Any] | None = None
    beat_at: float = 0.0
    handled: int = -1
    progress_at: float = 0.0
    waiting_since: float = 0.0  # since when its publishers have sent more than it took, without progress
    stall: Stall | None = None


@dataclass
class Watchdog:
    plan: Plan
    stall_s: float = STALL_S
    started: float = field(default_factory=time.monotonic)
    health: dict[str, Health] = field(default_factory=dict)
    stalls: list[Stall] = field(default_factory=list)  # every stall of the run, ongoing ones included
    restarts: dict[str, list[str]] = field(default_factory=dict)  # node -> why each restart happened
    lost: dict[tuple[str, str], list[list[Any]]] = field(default_factory=dict)  # (namespace, reader) -> ranges

    def __post_init__(self) -> None:
        self.nodes = {n.name: n for n in self.plan.nodes}
        self.lossless = {n.name: any(i["delivery"] == "reliable" for i in n.inputs.values()) for n in self.plan.nodes}

    # -- events from the supervisor ----------------------------------------------------
    def watch(self, name: str, now: float) -> None:
        """A process of `name` runs (the graph started, or it came back): expect its beats from now."""
        self.health[name] = Health(since=now, beat_at=now, progress_at=now)

    def unwatch(self, name: str, now: float) -> None:
        h = self.health.get(name)
        if h is not None and h.stall is not None:
            self._end(h, now)
        if h is not None:
            h.since = -1.0  # exited: not watched until it runs again

    def restarted(self, name: str, why: str) -> None:
        self.restarts.setdefault(name, []).append(why)

    def on_beat(self, rep: dict[str, Any], now: float) -> None:
        h = self.health.get(rep["node"])
        if h is None or h.since < 0:
            return
        h.beat, h.beat_at = rep, now
        if rep["handled"] != h.handled:
            h.handled, h.progress_at, h.waiting_since = rep["handled"], now, 0.0

    def on_lost(self, rep: dict[str, Any]) -> None:
        """A node saw frames `first`..`last` missing on a lossless input."""
        node = self.nodes.get(rep["node"])
        inp = node.inputs.get(rep["input"], {}) if node else {}
        pubs = list(inp.get("publishers", {}))
        ns = next((self.nodes[p].source.spec.namespace for p in pubs
                   if p in self.nodes and self.nodes[p].source), "")
        restarted = [p for p in pubs if self.restarts.get(p)]
        if restarted:
            reason = f"{restarted[0]} restarted ({self.restarts[restarted[0]][-1]}) while holding them"
        else:
            reason = f"missing upstream of {', '.join(pubs) or '?'} on {rep['topic']}"
        _add_range(self.lost.setdefault((ns, rep["node"]), []), int(rep["first"]), int(rep["last"]), reason)

    # -- the check, each turn of the supervisor's loop -------------------------------------
    def check(self, now: float) -> tuple[list[Stall], list[Stall]]:
        """(stalls found now, stalls that ended now)."""
        found, ended = [], []
        for name, h in self.health.items():
            if h.since < 0:
                continue
            why, started = self._stalled(name, h, now)
            if why and h.stall is None:
                h.stall = Stall(name, started, why)
                h.stall.line = self.describe(name, now)
                self.stalls.append(h.stall)
                found.append(h.stall)
            elif not why and h.stall is not None:
                ended.append(self._end(h, now))
        return found, ended

    def over(self, name: str, timeout: float, now: float) -> Stall | None:
        """The ongoing stall of `name` if it has lasted past `timeout` and nothing was done about it yet."""
        h = self.health.get(name)
        s = h.stall if h else None
        return s if s is not None and not s.action and now - s.started > timeout else None

    def _end(self, h: Health, now: float) -> Stall:
        stall = h.stall
        assert stall is not None
        stall.ended = now
        h.stall = None
        return stall

    def _stalled(self, name: str, h: Health, now: float) -> tuple[str, float]:
        silent = now - h.beat_at
        beat = h.beat or {}
        doing = beat.get("doing")
        if silent > self.stall_s:
            last = f"; last seen {_doing(doing)}" if h.beat else ""
            return f"no heartbeat for {silent:.1f} s (stopped or frozen{last})", h.beat_at
        if beat.get("blocked"):
            return "", 0.0  # waiting on a reader: that reader is the one to name
        if doing and doing["for_s"] + silent > self.stall_s and silent < 1.0:  # a fresh beat says it is stuck
            return f"{_doing(doing)} for {doing['for_s'] + silent:.1f} s", now - doing["for_s"] - silent
        # counters of two processes' beats are never quite in step: a backlog counts once it has lasted
        if not any(self._queued(name, h, k) for k in beat.get("inputs", {})):
            h.waiting_since = 0.0
        elif not h.waiting_since:
            h.waiting_since = now
        if h.waiting_since and now - h.waiting_since > self.stall_s:
            return f"no progress for {now - h.progress_at:.1f} s while its inputs wait", h.waiting_since
        return "", 0.0

    def _queued(self, name: str, h: Health, input_name: str) -> int:
        """Samples one input of `name` has yet to take: its publishers' newest sequence number less the newest
        it has received (samples carry the capture's seq, whichever process sent them)."""
        i = (h.beat or {}).get("inputs", {}).get(input_name)
        inp = self.nodes[name].inputs.get(input_name)
        if i is None or i["ended"] or inp is None:
            return 0
        sent = max((self._last_published(p, inp["topic"]) for p in inp["publishers"]), default=-1)
        return max(0, sent - i["seq"]) if sent >= 0 else 0

    def _last_published(self, node: str, topic: str) -> int:
        h = self.health.get(node)
        return int((h.beat or {}).get("published", {}).get(topic, -1)) if h is not None else -1

    def describe(self, name: str, now: float) -> str:
        """The one line: who, why, how full its inputs are, and who waits on it."""
        h = self.health[name]
        assert h.stall is not None
        beat = h.beat or {}
        held = []
        topics = {i["topic"] for i in self.nodes[name].inputs.values() if i["delivery"] == "reliable"}
        for other, oh in self.health.items():
            for topic, for_s in ((oh.beat or {}).get("blocked") or {}).items():
                if topic in {o["topic"] for o in self.nodes[name].outputs.values()}:
                    continue  # its own wait
                if topic in topics and other != name and oh.since >= 0:
                    held.append(f"{other} blocked {for_s:.1f} s on {topic}")
        queues = []
        for k, i in beat.get("inputs", {}).items():
            if i["ended"]:
                continue
            queued = self._queued(name, h, k)
            mode = self.nodes[name].inputs[k]["delivery"]
            full = any(i["topic"] in part for part in held)
            queues.append(f"{k} {queued} queued" + (" (full)" if full else "" if mode == "reliable" else
                                                     " (latest: only the newest is read)"))
        text = f"watchdog: {name} stalled: {h.stall.why}"
        if queues:
            text += "; inputs " + ", ".join(queues)
        if held:
            text += f"; the graph waits on {name}: " + ", ".join(held)
        elif not self.lossless.get(name, False) or not topics:
            text += "; nothing waits on it"
        return text

    # -- reports ---------------------------------------------------------------------
    def lost_summary(self) -> dict[str, Any]:
        """frames: distinct frames some reader missed; by_reason; ranges [namespace, reader, first, last, reason]."""
        union: dict[str, list[list[Any]]] = {}
        for (ns, _), rs in self.lost.items():
            for first, last, reason in rs:
                _add_range(union.setdefault(ns, []), first, last, reason)
        reasons: dict[str, int] = {}
        for rs in union.values():
            for first, last, reason in rs:
                reasons[reason] = reasons.get(reason, 0) + last - first + 1
        ranges = [[ns, node, *r] for (ns, node), rs in self.lost.items() for r in rs]
        return {"frames": sum(reasons.values()), "by_reason": reasons, "ranges": ranges[:MAX_RANGES]}

    def state(self, now: float) -> dict[str, Any]:
        """watchdog.json: per node its state now, every stall so far, the frames lost."""
        nodes = {}
        for name in self.nodes:
            h = self.health.get(name)
            if h is None:
                state = "starting"
            elif h.since < 0:
                state = "exited"
            elif h.stall is not None:
                state = "stalled"
            else:
                state = "ok"
            nodes[name] = {"state": state, "restarts": len(self.restarts.get(name, [])),
                           **({"stalled_s": round(now - h.stall.started, 1), "line": h.stall.line}
                              if h is not None and h.stall is not None else {})}
        return {"updated": time.time(), "nodes": nodes,
                "stalls": [s.as_json(self.started, now) for s in self.stalls], "lost": self.lost_summary()}

    def write(self, path: Path, now: float) -> None:
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            tmp.write_text(json.dumps(self.state(now), indent=1))
            os.replace(tmp, path)
        except OSError:
            pass  # a log folder that went away: the launcher's own lines still say it all

    def summary(self, now: float) -> dict[str, Any]:
        """What summary.json gets."""
        per = {}
        for name in self.nodes:
            mine = [s for s in self.stalls if s.node == name]
            per[name] = {"stalls": len(mine), "stalled_s": round(sum((s.ended or now) - s.started for s in mine), 3),
                         "restarts": len(self.restarts.get(name, []))}
        return {"stall_s": self.stall_s, "nodes": per, "stalls": [s.as_json(self.started, now) for s in self.stalls],
                "restarts": self.restarts, "lost": self.lost_summary()}


def _doing(doing: dict[str, Any] | None) -> str:
    if doing is None:
        return "idle, waiting for input"
    if doing["what"] == "step":
        return "producing a sample"
    return f"handling {doing['what']} seq {doing['seq']}"


def _add_range(ranges: list[list[Any]], first: int, last: int, reason: str) -> None:
    """Add [first, last] where no range covers it yet (the first report of a frame keeps its reason)."""
    pieces = [(first, last)]
    for a, b, _ in ranges:
        pieces = [p for lo, hi in pieces for p in ((lo, min(hi, a - 1)), (max(lo, b + 1), hi)) if p[0] <= p[1]]
    ranges.extend([lo, hi, reason] for lo, hi in pieces)
    ranges.sort(key=lambda r: r[0])
