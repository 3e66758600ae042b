"""Frame sources: camera, video file, image folder, and the fake camera.

Each gives `read() -> Frame | None` (None = end of stream) and its frame rate.
User-fixable problems raise SourceError with one line saying what to do.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from body.model import BodyModel, relative_from_absolute
from messages import GroundTruth, Header
from nodes.capture.motions import Motion
from nodes.capture.synthetic import ActorRenderer, Realism

if TYPE_CHECKING:
    from cameras import Camera

IMAGE_EXTENSIONS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"}
IGNORED_FILES = {"truth.csv", ".ds_store", "thumbs.db"}


class SourceError(Exception):
    pass


@dataclass
class Truth:
    abs_deg: dict[str, float]
    rel_deg: dict[str, float | None]
    root: tuple[float, float]
    occluded: list[str]
    joints: dict[str, tuple[tuple[float, float], tuple[float, float]]]
    visible: dict[str, float] = field(default_factory=dict)  # share of a member's length on screen; absent = 1


@dataclass
class Frame:
    image: np.ndarray
    truth: Truth | None = None
    header: Header | None = None  # a log replays its recorded seq and stamp
    truth_msg: GroundTruth | None = None  # ... and its recorded ground truth
    world: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] | None = None  # 3-D truth


class Source:
    fps: float = 30.0
    frames_read: int = 0
    live: bool = False
    note: str = ""  # why the stream ended early, if it did

    def read(self) -> Frame | None:
        raise NotImplementedError

    def close(self) -> None:
        pass


class CameraSource(Source):
    live = True

    def __init__(self, index: int) -> None:
        self.cap = cv2.VideoCapture(index)
        if not self.cap.isOpened():
            raise SourceError(f"camera {index}: no such camera (check the device index, or use source:=VIDEO)")
        self.fps = self.cap.get(cv2.CAP_PROP_FPS) or 30.0

    def read(self) -> Frame | None:
        ok, img = self.cap.read()
        if not ok:
            self.note = f"camera stopped delivering after {self.frames_read} frames"
            return None
        self.frames_read += 1
        return Frame(img)

    def close(self) -> None:
        self.cap.release()


class VideoSource(Source):
    def __init__(self, path: Path) -> None:
        if not path.is_file():
            raise SourceError(f"{path}: no such video file")
        self.path = path
        self.cap = cv2.VideoCapture(str(path))
        ok, first = self.cap.read() if self.cap.isOpened() else (False, None)
        if not ok:
            raise SourceError(f"{path}: not a video OpenCV can read (try converting it to MP4 or AVI)")
        self._first: np.ndarray | None = first
        fps = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps = fps if fps and 1 <= fps <= 1000 else 30.0
        self.expected = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)

    def read(self) -> Frame | None:
        if self._first is not None:
            img, self._first = self._first, None
        else:
            ok, img = self.cap.read()
            if not ok:
                if self.expected and self.frames_read < self.expected - 1:
                    self.note = f"{self.path}: truncated or corrupt after {self.frames_read} of {self.expected} frames"
                return None
        self.frames_read += 1
        return Frame(img)

    def close(self) -> None:
        self.cap.release()


class FolderSource(Source):
    def __init__(self, path: Path, fps: float) -> None:
        files = sorted(p for p in path.iterdir() if not p.name.startswith(".") and p.name.lower() not in IGNORED_FILES)
        others = [p.name for p in files if p.suffix.lower() not in IMAGE_EXTENSIONS]
        if others:
            raise SourceError(f"{path}: {others[0]} is not an image ({len(others)} non-image file(s)); "
                              "keep only images in the folder")
        if not files:
            raise SourceError(f"{path}: the folder has no images")
        self.files = files
        self.fps = fps

    def read(self) -> Frame | None:
        if self.frames_read >= len(self.files):
            return None
        path = self.files[self.frames_read]
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            self.note = f"{path}: unreadable image; stream ends after {self.frames_read} frames"
            return None
        self.frames_read += 1
        return Frame(img)


class SyntheticSource(Source):
    def __init__(self, body: BodyModel, motion: str, fps: float, width: int, height: int,
                 realism: Realism, seed: int, view: Camera | None = None) -> None:
        if view is not None:  # a camera of a rig films at its calibrated size
            width, height = view.width, view.height
        try:
            self.motion = Motion(motion, body, fps, view)
            self.renderer = ActorRenderer(body, width, height, realism, seed)
        except ValueError as exc:
            raise SourceError(str(exc)) from None
        self.body = body
        self.fps = fps
        self.length = round(self.motion.duration * fps) if self.motion.duration else None

    def read(self) -> Frame | None:
        i = self.frames_read
        if self.length is not None and i >= self.length:
            return None
        pose = self.motion.pose(i / self.fps)
        img, occluded, segs = self.renderer.draw(pose, i)
        absd = {n: s.abs_deg for n, s in segs.items()}
        truth = Truth(absd, relative_from_absolute(self.body, absd), segs[self.body.root].joint, occluded,
                      {n: (s.joint, s.end) for n, s in segs.items()}, dict(pose.visible))
        self.frames_read += 1
        return Frame(img, truth, world=pose.world)


def open_source(source: str | int, *, body: BodyModel, motion: str, fps: float, width: int, height: int,
                realism: Realism, seed: int, view: Camera | None = None) -> Source:
    """`view`: the fake camera films the actor as that camera of a rig (3-D motions only)."""
    text = str(source)
    if text == "synthetic":
        return SyntheticSource(body, motion, fps, width, height, realism, seed, view)
    if text == "camera":
        return CameraSource(0)
    if text.isdigit():
        return CameraSource(int(text))
    path = Path(os.path.expanduser(text))
    if path.is_dir() and not any(path.glob("*.mcap")):
        return FolderSource(path, fps)
    if path.is_dir() or path.suffix.lower() == ".mcap":  # a log, or a split log's folder
        from nodes.capture.replay import McapSource

        return McapSource(path)
    if not path.exists():
        raise SourceError(f"{text}: no such file or folder (source is synthetic, camera, a device index, "
                          "a video file, an image folder, a .mcap log or a split log's folder)")
    return VideoSource(path)
