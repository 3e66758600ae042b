"""Render node: `/body/pose` (+ `/camera/image`, `/markers`) -> render.mp4, overlay.mp4, preview.

    - node:
        name: render
        module: nodes.render
        params: {out: runs/demo, character: gingy, preview: 8080, snapshot_every: 0, actor_height: 1.75,
                 skeleton: members}

With `out`, motion.glb too: the character skinned to the motion's rig (body.rig: `actor_height` metres tall,
`skeleton`'s joint names), keyed at each pose's source time, written at the end of the stream. With
`glb_motion` (full_body.yaml: the skeleton's motion.csv) its keys are that file's rows where they are the
poses' frames: offline the skeleton rewrites it from the clip solved both ways before it ends its stream, so
motion.glb moves as motion.csv and motion.bvh do.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from pydantic import Field

from body.gltf import write_glb
from body.model import BodyError, load_body
from body.motion_csv import read_motion_rows
from body.rig import Rig, RigError
from graph import Node, NodeError, NodeParams, Port
from messages import BodyPose, Image, MarkerSet, NodeStats
from nodes.render.character import CharacterError, skin_data
from nodes.render.renderer import CharacterRenderer, RenderError, draw_overlay
from nodes.render.video import VideoFile

BUFFER = 90  # frames of images/markers kept while waiting for their pose


class RenderParams(NodeParams):
    body: str = "full_body"
    character: str = "gingy"
    out: str = ""  # folder for render.mp4 / overlay.mp4 / snapshots; empty = none
    width: int = 640
    height: int = 480
    preview: int | bool | str = False  # a port on 127.0.0.1, or off
    snapshot_every: int = 0  # write render_<seq>.png every N frames (0 = never)
    actor_height: float = Field(1.75, gt=0)  # metres: motion.glb's scale
    skeleton: Literal["members", "mixamo"] = "members"  # motion.glb's joint names
    glb_motion: str = ""  # a motion.csv to key motion.glb from, where its frames are the poses' (else the poses)


class RenderNode(Node):
    Params = RenderParams
    inputs = {
        "pose": Port("/body/pose", BodyPose),
        "image": Port("/camera/image", Image, optional=True),
        "markers": Port("/markers", MarkerSet, optional=True),
        "stats": Port("/stats", NodeStats, optional=True),
    }

    def setup(self) -> None:
        p = self.params
        try:
            self.body = load_body(p.body)
            self.renderer = CharacterRenderer(self.body, p.character, p.width, p.height)
            self.rig = Rig.build(self.body, p.skeleton, p.actor_height)
        except (BodyError, CharacterError, RenderError, RigError) as exc:
            raise NodeError(f"render: {exc}") from None
        self.images: dict[int, Image] = {}
        self.markers: dict[int, MarkerSet] = {}
        self.pending: list[BodyPose] = []
        self.videos: dict[str, VideoFile] = {}
        self.motion: list[tuple[int, int, tuple[float, float], dict[str, float | None]]] = []  # for motion.glb
        self.out = Path(p.out) if p.out else None
        if self.out:
            self.out.mkdir(parents=True, exist_ok=True)
        self._open_preview(p.preview)
        self.wants_image = "image" in self.config.get("inputs", {})

    def _open_preview(self, port: int | bool | str) -> None:
        self.preview = None
        if port not in (False, None, "off", "", 0) and str(port).isdigit():
            from nodes.render.preview import Preview

            try:
                self.preview = Preview(int(port))
            except OSError as exc:
                raise NodeError(f"render: preview port {port}: {exc.strerror} (choose another port)") from None
            self.log(f"preview on {self.preview.address}")

    def on_image(self, msg: Image) -> None:
        self.images[msg.header.seq] = msg
        self._trim(self.images)
        self._flush_pending()

    def on_markers(self, msg: MarkerSet) -> None:
        self.markers[msg.header.seq] = msg
        self._trim(self.markers)

    def on_stats(self, msg: NodeStats) -> None:
        if self.preview is not None:
            self.preview.set_stats(msg.node, {
                "rate_hz": msg.rate_hz, "latency_ms_p50": msg.latency_ms_p50, "latency_ms_p99": msg.latency_ms_p99,
                "dropped": sum(i.dropped for i in msg.inputs.values())})

    def on_pose(self, msg: BodyPose) -> None:
        self.pending.append(msg)
        self.motion.append((msg.header.seq, msg.header.stamp_ns, msg.root, {m.name: m.rel_deg for m in msg.members}))
        self._flush_pending()

    def _trim(self, buf: dict) -> None:
        while len(buf) > BUFFER:
            del buf[min(buf)]

    def _flush_pending(self, final: bool = False) -> None:
        while self.pending:
            pose = self.pending[0]
            seq = pose.header.seq
            newer_image = any(s >= seq for s in self.images)
            if self.wants_image and not final and seq not in self.images and not newer_image:
                return  # its frame has not arrived yet
            self.pending.pop(0)
            self._draw(pose)

    def _draw(self, pose: BodyPose) -> None:
        seq = pose.header.seq
        image = self.images.get(seq) or (self.images[max(self.images)] if self.images else None)
        size = (image.data.shape[1], image.data.shape[0]) if image is not None else None
        character = self.renderer.render(self.renderer.segments_from_pose(pose, size))
        overlay = draw_overlay(image.data, self.markers.get(seq), pose) if image is not None else None
        fps = image.fps if image is not None else 30.0
        if self.out:
            self._write("render.mp4", character, fps)
            if overlay is not None:
                self._write("overlay.mp4", overlay, fps)
            if self.params.snapshot_every and seq % self.params.snapshot_every == 0:
                cv2.imwrite(str(self.out / f"render_{seq:06d}.png"), character)
        if self.preview is not None:
            self.preview.push(overlay, character)
        for old in [s for s in self.images if s < seq]:
            del self.images[old]
        for old in [s for s in self.markers if s < seq]:
            del self.markers[old]

    def _write(self, name: str, frame, fps: float) -> None:
        if name not in self.videos:
            self.videos[name] = VideoFile(self.out / name, fps)
        self.videos[name].write(frame)

    def on_end(self) -> None:
        self._flush_pending(final=True)
        for v in self.videos.values():
            v.close()
        if self.videos:
            self.log(", ".join(f"{v.path} ({v.frames} frames)" for v in self.videos.values()))
        if self.out and self.motion:
            self._write_glb()
        if self.preview is not None:
            self.preview.close()
        self.renderer.release()

    def _final_motion(self) -> list[tuple[int, int, tuple[float, float], dict[str, float | None]]]:
        """The poses' motion, or `glb_motion`'s rows where they are the same frames (read once the skeleton,
        upstream, has ended its stream: it wrote them before)."""
        path = Path(self.params.glb_motion) if self.params.glb_motion else None
        try:
            rows = read_motion_rows(path, self.body) if path is not None and path.is_file() else []
            if [r.frame for r in rows] != [seq for seq, _, _, _ in self.motion]:
                return self.motion
            return [(seq, stamp, r.root, r.rel_deg) for (seq, stamp, _, _), r in zip(self.motion, rows, strict=True)]
        except (OSError, ValueError, KeyError, csv.Error) as exc:
            self.log(f"warning: motion.glb keyed from the poses: cannot read {path}: {exc}")
            return self.motion

    def _write_glb(self) -> None:
        motion = self._final_motion()
        start, origin = motion[0][1], motion[0][2]
        times = np.array([(stamp - start) / 1e9 for _, stamp, _, _ in motion])
        rotations = np.array([self.rig.rotations(rel) for _, _, _, rel in motion])
        roots = np.array([self.rig.root_position(root, origin, self.rig.hip_height) for _, _, root, _ in motion])
        path = self.out / "motion.glb"
        try:
            write_glb(path, self.rig, skin_data(self.renderer.skin, self.rig), times, rotations, roots,
                      self.renderer.character.name)
        except OSError as exc:
            raise NodeError(f"render: cannot write {path}: {exc.strerror}") from None
        self.log(f"{path} ({len(times)} keyframes)")
