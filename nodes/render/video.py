"""MP4 files written frame by frame; the final name appears only once the file is complete."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np


class VideoFile:
    """`.NAME.mp4` while writing (MPEG-4 part 2, which OpenCV's wheel can encode), renamed on close."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path = path
        self.part = path.with_name("." + path.name)  # OpenCV picks the container from the extension
        self.fps = fps
        self.writer: cv2.VideoWriter | None = None
        self.frames = 0

    def write(self, bgr: np.ndarray) -> None:
        if self.writer is None:
            h, w = bgr.shape[:2]
            self.writer = cv2.VideoWriter(str(self.part), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self.writer.isOpened():
                raise OSError(f"cannot write video {self.part}")
            self.size = (w, h)
        if (bgr.shape[1], bgr.shape[0]) != self.size:
            bgr = cv2.resize(bgr, self.size)
        self.writer.write(bgr)
        self.frames += 1

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()
            os.replace(self.part, self.path)
            self.writer = None
