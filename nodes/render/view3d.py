"""The character in 3-D: seen from a virtual camera (a camera of the rig, or an orbit), and the 3-D skeleton
projected back into each camera's image.

World coordinates are those of `cameras.yaml` (DESIGN.md: metres, Y up, X to the right as the first camera
sees it, Z towards it). The character is the 2-D renderer's skinned mesh (character.py, model pixels in the
T-pose); each member's skinning matrix scales it to metres, turns it by the member's world rotation from the
T-pose (body.rig: the same rotations motion.bvh and motion.glb carry) and puts it at the member's joint as the
rig's forward kinematics places it, so the character is the motion file's skeleton. The virtual camera is a
pinhole (a calibrated camera's K, R, t without its lens distortion); the overlays project with the lens.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from body.model import BodyModel
from body.rig import Rig
from cameras import Camera, look_at
from messages import BodyPose3d
from nodes.render.renderer import CharacterRenderer

ORBIT = "orbit"
ORBIT_RADIUS_M = 3.6  # from the actor's hips, along the floor
ORBIT_HEIGHT_M = 1.7
ORBIT_FOV_DEG = 55.0  # across the image
AIM_HEIGHT_M = 0.9  # the virtual cameras look at the actor's middle
FLOOR_HALF_M = 3.0  # the floor: a checkerboard of 0.5 m tiles, 6 m across, under the world's origin
TILE_M = 0.5


def gl_projection(K: np.ndarray, width: int, height: int, near: float = 0.05, far: float = 50.0) -> np.ndarray:
    """OpenCV camera coordinates (x right, y down, z forward) to clip space for a pinhole with intrinsics K,
    the image's top row first in the framebuffer (as the 2-D renderer draws: no flip after each read)."""
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    return np.array([
        [2 * fx / width, 2 * s / width, 2 * (cx + 0.5) / width - 1, 0.0],
        [0.0, 2 * fy / height, 2 * (cy + 0.5) / height - 1, 0.0],
        [0.0, 0.0, (far + near) / (far - near), -2 * far * near / (far - near)],
        [0.0, 0.0, 1.0, 0.0]])


def pinhole(camera: Camera, width: int, height: int) -> Camera:
    """`camera` without its lens distortion, its intrinsics scaled to a `width` x `height` image."""
    sx, sy = width / camera.width, height / camera.height
    K = camera.K.copy()
    K[0] *= sx
    K[1] *= sy
    return Camera(camera.name, width, height, K, np.zeros(5), camera.R, camera.t)


def orbit_camera(angle_deg: float, target: np.ndarray, width: int, height: int) -> Camera:
    """A level pinhole on a circle around `target`'s spot on the floor, `angle_deg` from the world's +Z (the
    first camera's side), aimed at the actor's middle."""
    a = math.radians(angle_deg)
    aim = np.array([target[0], AIM_HEIGHT_M, target[2]])
    centre = aim + np.array([ORBIT_RADIUS_M * math.sin(a), ORBIT_HEIGHT_M - AIM_HEIGHT_M, ORBIT_RADIUS_M * math.cos(a)])
    f = width / 2 / math.tan(math.radians(ORBIT_FOV_DEG) / 2)
    K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    R = look_at(centre, aim)
    return Camera(ORBIT, width, height, K, np.zeros(5), R, -R @ centre)


FLOOR_VERTEX = """
#version 330
uniform mat4 mvp;
in vec3 in_pos;
in vec3 in_col;
out vec3 v_col;
void main() {
    gl_Position = mvp * vec4(in_pos, 1.0);
    v_col = in_col;
}
"""
FLOOR_FRAGMENT = """
#version 330
in vec3 v_col;
out vec4 f_colour;
void main() {
    f_colour = vec4(v_col, 1.0);
}
"""


def _floor(background: tuple[float, float, float]) -> np.ndarray:
    """Vertex rows (position, colour) of a checkerboard floor at Y = 0: flat colours, as it lies under one light
    (the lit shader cost llvmpipe 6 ms a frame over the half of the image the floor fills)."""
    light = np.array(background) * 1.8 + 0.05
    dark = np.array(background) * 1.3 + 0.03
    n = round(2 * FLOOR_HALF_M / TILE_M)
    rows = []
    for i in range(n):
        for k in range(n):
            x0, z0 = -FLOOR_HALF_M + i * TILE_M, -FLOOR_HALF_M + k * TILE_M
            corners = [(x0, z0), (x0 + TILE_M, z0), (x0 + TILE_M, z0 + TILE_M), (x0, z0 + TILE_M)]
            colour = light if (i + k) % 2 == 0 else dark
            for c in (0, 1, 2, 0, 2, 3):
                x, z = corners[c]
                rows.append([x, 0.0, z, *colour])
    return np.array(rows, np.float32)


@dataclass
class Pose3d:
    """What the 3-D character is drawn from: each member's world rotation from the T-pose (Rig.world_3d) and
    the hips' world position; `shown` the members with a direction (the others hidden, as in 2-D)."""

    root: np.ndarray
    world: dict[str, np.ndarray]
    shown: set[str]


class Renderer3d(CharacterRenderer):
    """The skinned character in the world, through a pinhole camera; `view(camera)` before `render_3d`."""

    def __init__(self, body: BodyModel, character: str = "gingy", width: int = 640, height: int = 480,
                 actor_height: float = 1.75) -> None:
        super().__init__(body, character, width, height)
        self.rig = Rig.build(body, "members", actor_height)
        self.model_rig = self.rig
        self.stretch: dict[str, np.ndarray] | None = None  # each member's piece along its bone: the actor's bones
        self.at = {j.member: i for i, j in enumerate(self.rig.joints)}
        self.bind_at = self.skin.bind[:, :3, 3].astype(np.float64)  # each member's joint in the bind pose, px
        self.flat = self.ctx.program(vertex_shader=FLOOR_VERTEX, fragment_shader=FLOOR_FRAGMENT)
        self.floor = self.ctx.vertex_array(self.flat, [(self.ctx.buffer(_floor(self.character.background).tobytes()),
                                                        "3f 3f", "in_pos", "in_col")])
        self.camera: Camera | None = None

    def view(self, camera: Camera) -> None:
        """Look through `camera` (its lens ignored: `pinhole` first for a rig's camera of another size)."""
        self.camera = camera
        V = np.eye(4)
        V[:3, :3], V[:3, 3] = camera.R, camera.t
        mvp = gl_projection(camera.K, self.width, self.height) @ V
        for prog in (self.prog, self.flat):
            prog["mvp"].write(mvp.astype(np.float32).T.copy().tobytes())
        eye = -camera.R[2]  # towards the camera
        light = camera.R.T @ np.array([0.35, -0.55, -0.76])  # from above, to the camera's right, in front
        self.prog["light_dir"].value = tuple(light / np.linalg.norm(light))
        self.prog["eye_dir"].value = tuple(eye)

    def set_lengths(self, lengths: Mapping[str, float], attach: Mapping[str, np.ndarray] | None = None) -> None:
        """The actor's own bones (metres, as pose3d learned them): the rig's joints where those lengths put them,
        and each member's piece of the character stretched from its joint along its bone by its learned over
        its modelled length (`Rig.stretch`: as thick as before); `attach`: the shoulders and hips where the
        actor's are (`body.rig.Attachments`)."""
        self.rig = self.model_rig.with_lengths(lengths, attach)
        scale = self.model_rig.length_scales(lengths)
        self.stretch = {n: self.model_rig.stretch(n, s) for n, s in scale.items()}

    def bones_3d(self, pose: Pose3d) -> np.ndarray:
        """(members, 4, 4) skinning matrices: bind pose (px) -> the member's place in the world (metres)."""
        pos, _ = self.rig.positions(pose.root, pose.world)
        k = self.rig.metres_per_px
        out = np.zeros((len(self.skin.names), 4, 4))
        for i, name in enumerate(self.skin.names):
            m = np.eye(4)
            m[:3, :3] = pose.world[name] * k if self.stretch is None else pose.world[name] * k @ self.stretch[name]
            m[:3, 3] = pos[self.at[name]] - m[:3, :3] @ self.bind_at[i]
            out[i] = m
        return out

    def render_3d(self, pose: Pose3d) -> np.ndarray:
        """BGR image of the character in `pose` through the current view, on the floor."""
        if self.camera is None:
            raise RuntimeError("Renderer3d.view(camera) first")
        n = len(self.skin.names)
        self.bones[:n] = self.bones_3d(pose)
        self.shown[:n] = [name in pose.shown for name in self.skin.names]
        return self._draw(self.floor if self.character.ground else None)


def pose_from_message(msg: BodyPose3d, take) -> Pose3d:
    """A `/body/pose3d` message through a `body.rig.Take3d` (its root's twist carried over frames)."""
    directions = {m.name: m.direction for m in msg.members}
    root, world = take.frame(msg.root, directions, {m.name: m.joint for m in msg.members})
    return Pose3d(root, world, {n for n, d in directions.items() if d is not None})


def draw_skeleton3d(image: np.ndarray, camera: Camera, members: Mapping[str, tuple[tuple, tuple, float]]
                    ) -> np.ndarray:
    """`image` with the 3-D skeleton projected into it through `camera` (lens included): each member's
    (joint, free end, conf) in the world, brighter = surer, a red dot at each joint; members behind the
    camera are left out."""
    out = image.copy()
    for joint, end, conf in members.values():
        uv = camera.project(np.array([joint, end], np.float64))
        if not np.isfinite(uv).all() or np.abs(uv).max() > 1e5:
            continue
        shade = int(80 + 175 * conf)
        j, e = (round(uv[0, 0]), round(uv[0, 1])), (round(uv[1, 0]), round(uv[1, 1]))
        cv2.line(out, j, e, (shade, shade, shade), 3, cv2.LINE_AA)
        cv2.circle(out, j, 4, (40, 40, 255), -1, cv2.LINE_AA)
    return out


def bone_lengths(msg: BodyPose3d, body: BodyModel) -> dict[str, float]:
    """The marked members' lengths in a `/body/pose3d` message (metres, joint to free end): pose3d's learned
    bones (a member without a marker, the head, is not measured: it takes the others' scale)."""
    return {m.name: float(np.linalg.norm(np.subtract(m.end, m.joint))) for m in msg.members
            if m.joint is not None and m.end is not None and m.name in body.members and body.members[m.name].colour}


def skeleton_of(msg: BodyPose3d) -> dict[str, tuple[tuple, tuple, float]]:
    return {m.name: (m.joint, m.end, m.conf) for m in msg.members if m.joint is not None and m.end is not None}
