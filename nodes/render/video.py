"""MP4 files written frame by frame; the final name appears only once the file is complete.

Encoding runs on a thread of its own (OpenCV releases the GIL while it
encodes), so the render node draws the next frame while this one is being
compressed; a short queue keeps memory bounded and applies back-pressure.
"""

from __future__ import annotations

import os
import queue
import threading
from pathlib import Path

import cv2
import numpy as np

QUEUE_FRAMES = 8


class VideoFile:
    """`.NAME.mp4` while writing (MPEG-4 part 2, which OpenCV's wheel can encode), renamed on close."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path = path
        self.part = path.with_name("." + path.name)  # OpenCV picks the container from the extension
        self.fps = fps
        self.writer: cv2.VideoWriter | None = None
        self.frames = 0
        self._queue: queue.Queue[np.ndarray | None] = queue.Queue(QUEUE_FRAMES)
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def write(self, bgr: np.ndarray) -> None:
        """Queue a frame (the array must not change afterwards: the node hands over a new one each time)."""
        if self._error is not None:
            raise OSError(f"cannot write video {self.part}: {self._error}")
        if self.writer is None:
            h, w = bgr.shape[:2]
            self.writer = cv2.VideoWriter(str(self.part), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self.writer.isOpened():
                raise OSError(f"cannot write video {self.part}")
            self.size = (w, h)
            self._thread = threading.Thread(target=self._encode, name=f"encode {self.path.name}", daemon=True)
            self._thread.start()
        if (bgr.shape[1], bgr.shape[0]) != self.size:
            bgr = cv2.resize(bgr, self.size)
        self._queue.put(bgr)
        self.frames += 1

    def _encode(self) -> None:
        assert self.writer is not None
        while (frame := self._queue.get()) is not None:
            try:
                self.writer.write(frame)
            except cv2.error as exc:  # keep draining so the node never blocks on a full queue
                self._error = exc

    def close(self) -> None:
        if self.writer is not None:
            self._queue.put(None)
            if self._thread is not None:
                self._thread.join()
            self.writer.release()
            os.replace(self.part, self.path)
            self.writer = None
