"""Capture node: the graph's only clock reader. `/camera/image` (+ `/camera/truth`).

    - node:
        name: capture
        module: nodes.capture
        params: {source: synthetic, motion: wave, frames: 300, realtime: false}

`view: cam1` makes it one camera of a rig (`cameras:`, a cameras.yaml or `fake`, the fake rig): the fake
camera films the 3-D motion as that camera does and also publishes its 3-D truth (`/camera/truth3d`); any
source's frames must have the size that camera was calibrated at (else one line, exit 2).

`realtime: true` paces frames at the source's rate and marks the stream live
(subscribers with `latest` delivery then keep only the newest frame);
`false` sends every frame as fast as the graph takes them (lossless).
"""

from __future__ import annotations

import math
import time

from body.model import BodyError, load_body
from cameras import RigError
from cameras.fake import FAKE_RIG, load_rig
from graph import Node, NodeError, NodeParams, Port
from messages import GroundTruth, GroundTruth3d, Header, Image, MemberPose, MemberPose3d
from nodes.capture.sources import SourceError, SyntheticSource, Truth, open_source
from nodes.capture.synthetic import PRESETS, Realism


class CaptureParams(NodeParams):
    source: str | int = "synthetic"
    realtime: bool = False
    frames: int = 0  # stop after N frames; 0 = the whole source (synthetic: 300)
    fps: float = 30.0  # image folders and the fake camera
    motion: str = "wave"
    body: str = "full_body"
    preset: str = "plain"  # fake camera realism: plain, mild, studio, hard (see nodes/capture/synthetic.py)
    realism: dict[str, float | int | bool | str] = {}  # per-knob overrides of the preset
    width: int = 640
    height: int = 480
    seed: int = 0
    view: str = ""  # this camera's name in `cameras` (a rig of several cameras); empty = a camera alone
    cameras: str = FAKE_RIG  # the rig's cameras.yaml, or `fake` (the fake rig)


SYNTHETIC_DEFAULT_FRAMES = 300


def truth_message(header: Header, truth: Truth, members: list[str]) -> GroundTruth:
    return GroundTruth(
        header=header, root=truth.root, occluded=truth.occluded, visible=truth.visible,
        members=[MemberPose(name=n, abs_deg=truth.abs_deg[n], rel_deg=truth.rel_deg[n], conf=1.0,
                            joint=truth.joints[n][0], end=truth.joints[n][1]) for n in members],
    )


def truth3d_message(header: Header, world: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]],
                     members: list[str]) -> GroundTruth3d:
    def unit(j: tuple[float, ...], e: tuple[float, ...]) -> tuple[float, float, float]:
        d = [b - a for a, b in zip(j, e, strict=True)]
        n = math.sqrt(sum(v * v for v in d)) or 1.0
        return d[0] / n, d[1] / n, d[2] / n

    return GroundTruth3d(header=header, root=world["torso"][0] if "torso" in world else None, members=[
        MemberPose3d(name=n, direction=unit(*world[n]), conf=1.0, joint=world[n][0], end=world[n][1])
        for n in members if n in world])


class CaptureNode(Node):
    Params = CaptureParams
    outputs = {"image": Port("/camera/image", Image), "truth": Port("/camera/truth", GroundTruth),
               "truth3d": Port("/camera/truth3d", GroundTruth3d)}

    def setup(self) -> None:
        p = self.params
        if p.preset not in PRESETS:
            raise NodeError(f"capture: unknown preset {p.preset!r} (use {', '.join(PRESETS)})")
        try:
            self.view = load_rig(p.cameras, [p.view])[p.view] if p.view else None
            realism = Realism.model_validate({**PRESETS[p.preset].model_dump(), **p.realism})
            self.body = load_body(p.body)
            self.source = open_source(p.source, body=self.body, motion=p.motion, fps=p.fps, width=p.width,
                                      height=p.height, realism=realism, seed=p.seed, view=self.view)
        except (SourceError, BodyError, RigError) as exc:
            raise NodeError(str(exc)) from None
        except ValueError as exc:
            raise NodeError(f"capture: {exc}") from None
        self.limit = p.frames or (SYNTHETIC_DEFAULT_FRAMES if isinstance(self.source, SyntheticSource)
                                  and self.source.length is None else 0)
        self.live = p.realtime or self.source.live
        self.shape: tuple[int, ...] | None = None
        self.seq = 0
        self.t0 = 0.0
        self.log(f"source {p.source}: {self.source.fps:g} fps, {'realtime' if self.live else 'lossless'}")

    def step(self) -> bool:
        if self.limit and self.seq >= self.limit:
            return False
        if self.params.realtime and not self.source.live and self.seq:
            # wait first, then make the frame: published at once, while its pixels are still in the cache
            delay = self.t0 + self.seq / self.source.fps - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        frame = self.source.read()
        if frame is None:
            if self.source.note:
                self.log(self.source.note)
            return False
        if self.shape is None:
            self.shape = frame.image.shape
            self.t0 = time.monotonic()
            if self.view is not None:
                try:
                    self.view.check_frame(self.shape[1], self.shape[0], f"capture {self.params.source}")
                except RigError as exc:
                    raise NodeError(str(exc)) from None
        elif frame.image.shape != self.shape:
            raise NodeError(f"capture: frame {self.seq} is {frame.image.shape[1]}x{frame.image.shape[0]}, "
                            f"earlier frames were {self.shape[1]}x{self.shape[0]}; a stream keeps one frame size")
        if frame.header is not None:
            header = frame.header  # a log keeps its recorded seq and stamp: replay is bit-identical
        else:
            stamp = time.time_ns() if self.source.live else round(self.seq * 1e9 / self.source.fps)
            header = Header(seq=self.seq, stamp_ns=stamp)
        self.begin_sample(header, live=self.live)
        self.publish("image", Image(header=header, fps=self.source.fps, data=frame.image))
        if (frame.truth is not None or frame.truth_msg is not None) and self.wanted("truth"):
            self.publish("truth", truth_message(header, frame.truth, list(self.body.members))
                         if frame.truth is not None else frame.truth_msg)
        if frame.world is not None and self.wanted("truth3d"):
            self.publish("truth3d", truth3d_message(header, frame.world, list(self.body.members)))
        self.seq += 1
        return True

    def on_end(self) -> None:
        self.source.close()
        self.log(f"captured {self.seq} frames")
