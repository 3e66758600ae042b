"""Recorder node: every topic of the graph (or the chosen ones) into an MCAP file.

    - node:
        name: record
        module: nodes.record
        params: {path: runs/demo/session.mcap, topics: [], foxglove: true, foxglove_image: jpeg,  # [] = every topic
                 split: "off"}  # or 256MB, 60s, 256MB,60s: session_0.mcap, session_1.mcap, ... (split.py)

Subscribes `reliable`, so nothing is dropped (back-pressure instead). With
`foxglove` (the default), each message's Foxglove views (`messages/foxglove.py`)
go beside it, so the log opens in Foxglove with images, boxes, the skeleton and
plots; `foxglove_image: raw` makes the camera's view lossless (and as big as
the frames). The
file is flushed (chunk closed, fsync) every `flush_s` seconds, so a SIGKILL
loses at most that much. The log describes itself: the launch graph and
every node's parameters are stored as MCAP metadata (in every split).
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path
from typing import Literal

from pydantic import field_validator

from graph import Node, NodeError, NodeParams
from messages import Message
from messages.foxglove import views
from nodes.record.split import SplitLimit, SplitLog


class RecordParams(NodeParams):
    path: str = "session.mcap"
    topics: list[str] = []  # empty: every topic
    flush_s: float = 1.0
    foxglove: bool = True  # also Foxglove's views of each message (`messages/foxglove.py`)
    foxglove_image: Literal["jpeg", "raw"] = "jpeg"  # the camera's view: JPEG copy, or lossless RawImage
    split: str = "off"  # off, or a size and/or a source time per split (SplitLimit.parse)

    @field_validator("split", mode="before")
    @classmethod
    def _split_form(cls, value: object) -> object:
        """A bad form fails when the graph is planned, before anything starts; YAML reads `off` as false."""
        value = "off" if value is False else value
        if isinstance(value, str):
            SplitLimit.parse(value)
        return value


def _git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                              cwd=Path(__file__).resolve().parent).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


class RecordNode(Node):
    Params = RecordParams
    subscribes_all = True

    def setup(self) -> None:
        path = Path(self.params.path)
        graph = self.config.get("graph", {})
        metadata = {"easymocap.launch": {
            "git_revision": _git_revision(),
            "graph": json.dumps(graph.get("nodes", {})),
            "args": json.dumps(graph.get("args", {})),
            "launch_file": graph.get("file", ""),
        }}
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.log_file = SplitLog(path, SplitLimit.parse(self.params.split), metadata)
        except OSError as exc:
            raise NodeError(f"record: cannot write {path}: {exc.strerror}") from None
        self.wanted = set(self.params.topics)
        self.last_flush = time.monotonic()

    def on_message(self, msg: Message) -> None:
        if self.wanted and self.topic not in self.wanted:
            return
        shown = views(self.topic, msg, self.params.foxglove_image) if self.params.foxglove else []
        try:
            self.log_file.write(self.topic, msg, shown)
        except OSError as exc:  # a split's file could not be made (disk full, folder gone)
            raise NodeError(f"record: cannot write {self.log_file.paths[-1]}: {exc.strerror}") from None
        if time.monotonic() - self.last_flush >= self.params.flush_s:  # I/O policy, not message logic
            self.log_file.flush()
            self.last_flush = time.monotonic()

    def on_end(self) -> None:
        self.log_file.close()
        lost = {k: s.dropped + s.rejected for k, s in self._subs.items() if s.dropped or s.rejected}
        counts = ", ".join(f"{t} {n}" for t, n in sorted(self.log_file.counts.items()))
        shown = self.log_file.view_counts
        if shown:
            counts += f"; Foxglove views: {len(shown)} channels, {sum(shown.values())} messages"
        paths = self.log_file.paths
        where = str(paths[0]) if len(paths) == 1 else f"{paths[0]} .. {paths[-1].name} ({len(paths)} splits)"
        self.log(f"recorded {where}: {counts}; " + (f"LOSS: {lost}" if lost else "no loss"))
