"""3-D render node: `/body/pose3d` (+ each camera's `/NAME/camera/image`) -> render.mp4, overlay_NAME.mp4,
motion.glb, preview.

    - node:
        name: render
        module: nodes.render.node3d
        params: {views: [cam0, cam1], cameras: cameras.yaml, view: cam0, out: runs/demo, character: gingy,
                 actor_height: 1.75, skeleton: members, preview: "off"}

render.mp4: the character in the world (view.py), seen from `view`: a camera of the rig (its calibrated
pinhole, the first camera by default) or `orbit` (a virtual camera circling the actor at `orbit_deg_per_s`,
starting on the first camera's side). overlay_NAME.mp4 per camera of `views` whose images reach the node: its
frames with the 3-D skeleton projected back through that camera's calibration (lens included), each paired
with its pose by the set's source stamps (`BodyPose3d.stamps_ns`). motion.glb: the character skinned to the
rig (`skeleton`'s names), keyed with the 3-D rotations motion.bvh carries (`fill_gaps`, offline: the gaps
filled as pose3d fills motion.bvh's). The character's bones are the actor's own, as pose3d learned them (each
message's joint to free end; `actor_height` metres tall until then, and for a member without a marker at the
others' scale): render.mp4's from each frame's message, motion.glb's from the last, its mesh refitted to them
(each vertex carried by its members' scales about their joints, as the render does).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from pydantic import Field

from body.gaps import filled_directions
from body.gltf import SkinData, write_glb
from body.model import BodyError, load_body
from body.rig import Attachments, Rig, RigError, Take3d
from cameras import Camera, CameraNames
from cameras import RigError as CameraRigError
from cameras.fake import FAKE_RIG, load_rig
from graph import NodeError, NodeParams, Port
from messages import BodyPose3d, Image, NodeStats
from nodes.render.character import CharacterError, skin_data
from nodes.render.node import RenderNode
from nodes.render.renderer import RenderError
from nodes.render.view3d import (
    ORBIT,
    Renderer3d,
    bone_lengths,
    draw_skeleton3d,
    orbit_camera,
    pinhole,
    pose_from_message,
    skeleton_of,
)

BUFFER = 90  # frames per camera kept while waiting for their pose


def refit_skin(skin: SkinData, model: Rig, rig: Rig, scales: dict[str, float]) -> SkinData:
    """`skin` (bound to `model`'s rest pose) bound to `rig`'s (`model.with_lengths`): each vertex where its
    members carry it, each member's piece stretched from its joint along its bone by `scales` (`Rig.stretch`,
    as the render does; the weights sum to 1)."""
    at, to = model.rest_positions()[0], rig.rest_positions()[0]
    by = np.stack([model.stretch(model.owner(k), scales[model.owner(k)]) for k in range(len(model.joints))])
    j, w = skin.joints, skin.weights
    moved = to[j] + np.einsum("vkij,vkj->vki", by[j], skin.positions[:, None, :] - at[j])  # (v, 4, 3)
    return replace(skin, positions=np.einsum("vk,vki->vi", w, moved))


class Render3dParams(NodeParams):
    views: CameraNames = Field(default_factory=lambda: ["cam0", "cam1"], min_length=1)  # cameras with an overlay
    cameras: str = FAKE_RIG  # cameras.yaml, or `fake` (the fake rig)
    view: str = "cam0"  # the character's virtual camera: a camera of the rig, or orbit
    orbit_deg_per_s: float = 20.0
    body: str = "full_body"
    character: str = "gingy"
    out: str = ""  # folder for render.mp4, overlay_NAME.mp4, motion.glb, snapshots; empty = none
    width: int = Field(640, gt=0)
    height: int = Field(480, gt=0)
    fps: float = Field(30.0, gt=0)  # the videos' rate
    preview: int | bool | str = False  # a port on 127.0.0.1, or off
    snapshot_every: int = Field(0, ge=0)  # write render_<seq>.png every N frames (0 = never)
    actor_height: float = Field(1.75, gt=0)  # metres: the character's and motion.glb's scale
    skeleton: Literal["members", "mixamo"] = "members"  # motion.glb's joint names
    fill_gaps: bool = Field(False, description="offline: motion.glb with each member's short unsure gaps drawn "
                                               "between its sure ends, as pose3d's `fill_gaps` files")


class Render3dNode(RenderNode):
    """The 2-D render node's outputs (videos, preview, motion.glb at the end) for a 3-D pose."""

    Params = Render3dParams
    inputs = {"pose3d": Port("/body/pose3d", BodyPose3d), "stats": Port("/stats", NodeStats, optional=True)}

    @classmethod
    def ports(cls, params: Render3dParams) -> tuple[dict[str, Port], dict[str, Port]]:
        images = {f"image_{v}": Port(f"/{v}/camera/image", Image, optional=True) for v in params.views}
        return dict(cls.inputs) | images, {}

    def setup(self) -> None:
        p = self.params
        try:
            self.body = load_body(p.body)
            wanted = list(p.views) + ([p.view] if p.view != ORBIT and p.view not in p.views else [])
            try:
                self.cameras: dict[str, Camera] = load_rig(p.cameras, wanted)
            except CameraRigError as exc:
                if p.view in p.views or p.view == ORBIT:
                    raise
                raise NodeError(f"render: unknown view {p.view!r}: use orbit or a camera of the rig "
                                f"({', '.join(p.views)}) ({exc})") from None
            self.renderer = Renderer3d(self.body, p.character, p.width, p.height, p.actor_height)
            self.rig = Rig.build(self.body, p.skeleton, p.actor_height)
        except (BodyError, CameraRigError, CharacterError, RenderError, RigError) as exc:
            raise NodeError(f"render: {exc}") from None
        if p.view != ORBIT:
            self.renderer.view(pinhole(self.cameras[p.view], p.width, p.height))
        self.take = Take3d(self.renderer.rig)
        self.images: dict[str, dict[int, Image]] = {v: {} for v in p.views}
        self.connected = {v for v in p.views if f"image_{v}" in self.config.get("inputs", {})}
        self.by_topic = {f"/{v}/camera/image": v for v in p.views}
        self.pending: list[BodyPose3d] = []
        self.videos = {}
        self.motion: list[BodyPose3d] = []  # for motion.glb
        self.first_stamp: int | None = None
        self.lengths: dict[str, float] = {}  # the actor's bones in the last message
        self.attach = Attachments(self.renderer.model_rig)  # and its shoulders and hips, as the messages show
        self.out = Path(p.out) if p.out else None
        if self.out:
            try:
                self.out.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise NodeError(f"render: cannot create {self.out}: {exc.strerror}") from None
        self._open_preview(p.preview)

    def on_message(self, msg: Image) -> None:  # the cameras' images: one input per view
        buf = self.images[self.by_topic[self.topic]]
        buf[msg.header.stamp_ns] = msg
        while len(buf) > BUFFER:
            del buf[min(buf)]
        self._flush_pending()

    def on_pose3d(self, msg: BodyPose3d) -> None:
        self.pending.append(msg)
        self.motion.append(msg)
        self._flush_pending()

    def _ready(self, pose: BodyPose3d) -> bool:
        """Every connected camera's frame of this set is here, or can no longer come (a newer one has)."""
        for v in self.connected:
            stamp = pose.stamps_ns.get(v)
            buf = self.images[v]
            if stamp is not None and stamp not in buf and not any(s >= stamp for s in buf):
                return False
        return True

    def _flush_pending(self, final: bool = False) -> None:
        while self.pending and (final or self._ready(self.pending[0])):
            self._draw(self.pending.pop(0))

    def _draw(self, msg: BodyPose3d) -> None:
        p = self.params
        if self.first_stamp is None:
            self.first_stamp = msg.header.stamp_ns
        lengths = bone_lengths(msg, self.body)
        learning = not self.attach.learned
        if learning or lengths.keys() != self.lengths.keys() or any(
                abs(lengths[n] - self.lengths[n]) > 1e-6 for n in lengths):
            self.renderer.set_lengths(lengths, self.attach.offsets())
            self.take.rig = self.renderer.rig  # the root's twist fitted to the actor's shoulders and hips
            self.lengths = lengths
        pose = pose_from_message(msg, self.take)
        if learning:
            self.attach.update(pose.world[self.body.root], {m.name: m.joint for m in msg.members},
                               {m.name: m.conf for m in msg.members})
        if p.view == ORBIT:
            t = (msg.header.stamp_ns - self.first_stamp) / 1e9
            start = math.degrees(math.atan2(self.cameras[p.views[0]].centre[0], self.cameras[p.views[0]].centre[2]))
            self.renderer.view(orbit_camera(start + p.orbit_deg_per_s * t, pose.root, p.width, p.height))
        character = self.renderer.render_3d(pose)
        skeleton = skeleton_of(msg)
        overlays: dict[str, np.ndarray] = {}
        for v in p.views:
            image = self.images[v].get(msg.stamps_ns.get(v, -1))
            if image is not None:
                overlays[v] = draw_skeleton3d(image.data, self.cameras[v], skeleton)
            for old in [s for s in self.images[v] if s < msg.stamps_ns.get(v, 0)]:
                del self.images[v][old]
        if self.out:
            self._write("render.mp4", character, p.fps)
            for v, frame in overlays.items():
                self._write(f"overlay_{v}.mp4", frame, p.fps)
            if p.snapshot_every and msg.header.seq % p.snapshot_every == 0:
                cv2.imwrite(str(self.out / f"render_{msg.header.seq:06d}.png"), character)
        if self.preview is not None:
            self.preview.push(overlays.get(p.views[0]), character)

    def _write_glb(self) -> None:
        lengths = bone_lengths(self.motion[-1], self.body)  # the actor's bones, as learned by the end
        rig = self.rig.with_lengths(lengths, self.attach.offsets())
        take = Take3d(rig)
        start = self.motion[0].header.stamp_ns
        times, rotations, roots = [], [], []
        filled = self.params.fill_gaps and not self.stopping  # a run stopped: pose3d's files stay as solved
        said = filled_directions(self.body, self.motion) if filled else [
            {m.name: m.direction for m in msg.members} for msg in self.motion]
        for msg, directions in zip(self.motion, said, strict=True):
            root, world = take.frame(msg.root, directions, {m.name: m.joint for m in msg.members})
            times.append((msg.header.stamp_ns - start) / 1e9)
            rotations.append(rig.local_rotations(world))
            roots.append(root)
        path = self.out / "motion.glb"
        skin = refit_skin(skin_data(self.renderer.skin, self.rig), self.rig, rig, self.rig.length_scales(lengths))
        try:
            write_glb(path, rig, skin, np.array(times), np.array(rotations),
                      np.array(roots), self.renderer.character.name)
        except OSError as exc:
            raise NodeError(f"render: cannot write {path}: {exc.strerror}") from None
        self.log(f"{path} ({len(times)} keyframes)")


NODE = Render3dNode
