"""`source:=FILE.mcap`: the recorded camera stream (and its ground truth) instead of a camera.

A split log (its first file, its folder or its session name: `mcap_io.log_files`) plays as one."""

from __future__ import annotations

from pathlib import Path

from messages import GroundTruth, Image
from nodes.capture.sources import Frame, Source, SourceError
from nodes.record.mcap_io import LogError, log_files, read_all, read_log


class McapSource(Source):
    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            files = log_files(path)  # a split missing from a set stops here, before any frame
        except LogError as exc:
            raise SourceError(str(exc)) from None
        truths, _ = read_all(files, ["/camera/truth"])
        self.truths = {m.message.header.seq: m.message for m in truths if isinstance(m.message, GroundTruth)}
        self.messages = read_log(files, ["/camera/image"])
        try:
            first = self._next()
        except LogError as exc:
            raise SourceError(str(exc)) from None
        if first is None:
            raise SourceError(f"{path}: the log has no /camera/image messages (record with record:=true)")
        self._first: Frame | None = first

    def _next(self) -> Frame | None:
        for m in self.messages:
            if isinstance(m.message, Image):
                img = m.message
                self.fps = img.fps
                return Frame(img.data, header=img.header, truth_msg=self.truths.get(img.header.seq))
        return None

    def read(self) -> Frame | None:
        if self._first is not None:
            frame, self._first = self._first, None
        else:
            try:
                frame = self._next()
            except LogError as exc:
                self.note = str(exc)
                return None
        if frame is not None:
            self.frames_read += 1
        return frame
