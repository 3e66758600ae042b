"""Offscreen OpenGL character (moderngl over EGL) and the OpenCV overlay.

World coordinates are pixels with Y up (Y = height - image y), Z towards the
camera: a member's mesh (base at the origin, pointing up +Y) is rotated by
its absolute angle about Z and moved to its joint, exactly the angle
convention of DESIGN.md.
"""

from __future__ import annotations

import ctypes.util
import math
from pathlib import Path

import cv2
import numpy as np

from body.model import BodyModel, forward_kinematics
from messages import BodyPose, MarkerSet
from nodes.render.character import load_character, member_meshes

VERTEX_SHADER = """
#version 330
uniform mat4 mvp;
uniform mat4 model;
in vec3 in_pos;
in vec3 in_norm;
in vec3 in_col;
out vec3 v_norm;
out vec3 v_col;
void main() {
    gl_Position = mvp * model * vec4(in_pos, 1.0);
    v_norm = mat3(model) * in_norm;
    v_col = in_col;
}
"""
FRAGMENT_SHADER = """
#version 330
uniform vec3 light_dir;
in vec3 v_norm;
in vec3 v_col;
out vec4 f_colour;
void main() {
    vec3 n = normalize(v_norm);
    float diffuse = max(dot(n, light_dir), 0.0);
    vec3 h = normalize(light_dir + vec3(0.0, 0.0, 1.0));
    float spec = pow(max(dot(n, h), 0.0), 24.0) * 0.25;
    f_colour = vec4(v_col * (0.38 + 0.62 * diffuse) + vec3(spec), 1.0);
}
"""
# arms in front of the torso, legs behind it (pixels towards the camera)
DEPTH = {"upper_arm_left": 40.0, "upper_arm_right": 40.0, "forearm_left": 45.0, "forearm_right": 45.0,
         "thigh_left": -8.0, "thigh_right": -8.0, "shin_left": -8.0, "shin_right": -8.0, "head": 5.0}


class RenderError(RuntimeError):
    pass


def create_context():
    import moderngl

    if ctypes.util.find_library("EGL") is None:
        raise RenderError("no OpenGL: libEGL.so.1 is missing (install libegl1 and libgl1-mesa-dri / Mesa)")
    try:
        return moderngl.create_standalone_context(backend="egl")
    except Exception as exc:  # moderngl raises plain Exception
        raise RenderError(f"no OpenGL context through EGL ({exc}); install Mesa (libegl-mesa0, libgl1-mesa-dri)"
                          ) from None


def _ortho(width: float, height: float) -> np.ndarray:
    """World pixels to clip space, upside down: OpenGL reads rows bottom first, so the framebuffer's first
    row must be the image's top one (a flipped copy after every read cost 0.1 ms)."""
    m = np.eye(4, dtype=np.float32)
    m[0, 0], m[1, 1], m[2, 2] = 2 / width, -2 / height, -1 / 1000
    m[0, 3], m[1, 3] = -1, 1
    return m


def _model(x: float, y: float, z: float, angle_deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1]], np.float32)


class CharacterRenderer:
    def __init__(self, body: BodyModel, character: str | Path = "gingy", width: int = 640, height: int = 480,
                 samples: int = 0) -> None:
        self.body = body
        self.width, self.height = width, height
        self.character, base = load_character(character)
        meshes = member_meshes(body, self.character, base)
        self.triangles = sum(m.triangles for m in meshes.values())
        self.ctx = create_context()
        self.ctx.enable(self.ctx.DEPTH_TEST)
        self.prog = self.ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader=FRAGMENT_SHADER)
        self.prog["light_dir"].value = tuple(np.array([0.35, 0.55, 0.76]) / np.linalg.norm([0.35, 0.55, 0.76]))
        self.prog["mvp"].write(_ortho(width, height).T.copy().tobytes())
        self.vaos = {}
        for name, mesh in meshes.items():
            vertices, indices = mesh.indexed()
            self.vaos[name] = self.ctx.vertex_array(
                self.prog, [(self.ctx.buffer(vertices.tobytes()), "3f 3f 3f", "in_pos", "in_norm", "in_col")],
                index_buffer=self.ctx.buffer(indices.tobytes()), index_element_size=4)
        ground = np.array([[0, 0, -300], [width, 0, -300], [width, height * 0.07, -300],
                           [0, 0, -300], [width, height * 0.07, -300], [0, height * 0.07, -300]], np.float32)
        g = np.hstack([ground, np.tile([0, 0, 1], (6, 1)), np.tile(np.array(self.character.background) * 1.8 + 0.05,
                                                                   (6, 1))]).astype(np.float32)
        self.ground = self.ctx.vertex_array(self.prog, [(self.ctx.buffer(g.tobytes()), "3f 3f 3f", "in_pos",
                                                         "in_norm", "in_col")])
        self.fbo = self.ctx.simple_framebuffer((width, height), samples=samples)
        self.resolve = self.ctx.simple_framebuffer((width, height)) if samples else self.fbo
        self.identity = np.eye(4, dtype=np.float32).tobytes()
        self._rgba = np.empty((height, width, 4), np.uint8)

    def segments_from_pose(self, pose: BodyPose, frame_size: tuple[int, int] | None = None
                           ) -> dict[str, tuple[tuple[float, float], float]]:
        """Joint (image pixels, rescaled to the render size) and abs angle of every member."""
        sx = self.width / frame_size[0] if frame_size else 1.0
        sy = self.height / frame_size[1] if frame_size else 1.0
        scale = min(sx, sy)
        rel = {m.name: m.rel_deg for m in pose.members if m.rel_deg is not None}
        root = (pose.root[0] * sx, pose.root[1] * sy)
        fk = forward_kinematics(self.body, rel, root, self._body_scale(pose) * scale)
        return {n: (s.joint, s.abs_deg) for n, s in fk.items()}

    def _body_scale(self, pose: BodyPose) -> float:
        torso = next((m for m in pose.members if m.name == self.body.root and m.joint and m.end), None)
        if torso is None:
            return 1.0
        length = math.hypot(torso.end[0] - torso.joint[0], torso.end[1] - torso.joint[1])
        return length / self.body.members[self.body.root].length if length > 0 else 1.0

    def render(self, segments: dict[str, tuple[tuple[float, float], float]]) -> np.ndarray:
        """BGR image of the character with each member at (joint, abs angle)."""
        self.fbo.use()
        self.fbo.clear(*self.character.background, 1.0, depth=1.0)
        if self.character.ground:
            self.prog["model"].write(self.identity)
            self.ground.render()
        for name, vao in self.vaos.items():
            if name not in segments:
                continue
            (x, y), angle = segments[name]
            self.prog["model"].write(_model(x, self.height - y, DEPTH.get(name, 0.0), angle).T.copy().tobytes())
            vao.render()
        if self.resolve is not self.fbo:
            self.ctx.copy_framebuffer(self.resolve, self.fbo)
        # RGBA is the framebuffer's own layout: Mesa copies it out 4-5x quicker than it packs RGB
        self.resolve.read_into(self._rgba, components=4)
        return cv2.cvtColor(self._rgba, cv2.COLOR_RGBA2BGR)

    def rest_segments(self) -> dict[str, tuple[tuple[float, float], float]]:
        fk = forward_kinematics(self.body, {})
        return {n: (s.joint, s.abs_deg) for n, s in fk.items()}

    def release(self) -> None:
        self.ctx.release()


OVERLAY_BGR = {"blue": (255, 200, 0), "red": (0, 0, 255), "pink": (180, 60, 255), "yellow": (0, 230, 255),
               "green": (0, 255, 0)}


def draw_overlay(image: np.ndarray, markers: MarkerSet | None, pose: BodyPose | None) -> np.ndarray:
    """The seed's debug window: oriented boxes of the components and the solved skeleton."""
    out = image.copy()
    if markers is not None:
        for b in markers.boxes:
            pts = cv2.boxPoints((b.center, b.size, b.angle_deg)).astype(np.int32)
            cv2.polylines(out, [pts], True, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.polylines(out, [pts], True, OVERLAY_BGR.get(b.colour, (255, 255, 255)), 1, cv2.LINE_AA)
    if pose is not None:
        for m in pose.members:
            if m.joint is None or m.end is None:
                continue
            shade = int(80 + 175 * m.conf)
            j = (round(m.joint[0]), round(m.joint[1]))
            e = (round(m.end[0]), round(m.end[1]))
            cv2.line(out, j, e, (shade, shade, shade), 3, cv2.LINE_AA)
            cv2.circle(out, j, 4, (40, 40, 255), -1, cv2.LINE_AA)
    return out
