"""Offscreen OpenGL character (moderngl over EGL) and the OpenCV overlay.

World coordinates are pixels with Y up (Y = height - image y), Z towards the
camera. The character is one skinned mesh in the T-pose (character.py), drawn
in one call: each member's matrix takes its T-pose placement to the pose's (its
absolute angle about Z, moved to its joint: DESIGN.md's angle convention), and
the vertex shader blends up to four of them per vertex (linear blend skinning).
"""

from __future__ import annotations

import ctypes.util
import math
from pathlib import Path

import cv2
import numpy as np

from body.model import DISPLAY_BGR, BodyModel, forward_kinematics
from messages import BodyPose, MarkerSet
from nodes.render.character import BONES, DEPTH, load_character, placement, skinned_character

VERTEX_SHADER = """
#version 330
uniform mat4 mvp;
uniform mat4 bones[16];
uniform float shown[16];
in vec3 in_pos;
in vec3 in_norm;
in vec3 in_col;
in vec4 in_joints;
in vec4 in_weights;
out vec3 v_norm;
out vec3 v_col;
void main() {
    ivec4 j = ivec4(in_joints);
    mat4 skin = in_weights.x * bones[j.x] + in_weights.y * bones[j.y] + in_weights.z * bones[j.z]
              + in_weights.w * bones[j.w];
    // a hidden member's triangles (all three corners its own) land outside the clip volume
    gl_Position = shown[j.x] > 0.5 ? mvp * skin * vec4(in_pos, 1.0) : vec4(2.0, 2.0, 2.0, 1.0);
    v_norm = mat3(skin) * in_norm;
    v_col = in_col;
}
"""
FRAGMENT_SHADER = """
#version 330
uniform vec3 light_dir;
uniform vec3 eye_dir;  // towards the viewer
in vec3 v_norm;
in vec3 v_col;
out vec4 f_colour;
void main() {
    vec3 n = normalize(v_norm);
    float diffuse = max(dot(n, light_dir), 0.0);
    vec3 h = normalize(light_dir + eye_dir);
    float spec = pow(max(dot(n, h), 0.0), 24.0) * 0.25;
    f_colour = vec4(v_col * (0.38 + 0.62 * diffuse) + vec3(spec), 1.0);
}
"""
LAYOUT = ("3f 3f 3f 4f 4f", "in_pos", "in_norm", "in_col", "in_joints", "in_weights")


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


class CharacterRenderer:
    def __init__(self, body: BodyModel, character: str | Path = "gingy", width: int = 640, height: int = 480,
                 samples: int = 0) -> None:
        self.body = body
        self.width, self.height = width, height
        self.character, base = load_character(character)
        self.skin = skinned_character(body, self.character, base)
        self.triangles = self.skin.triangles
        self.ctx = create_context()
        self.ctx.enable(self.ctx.DEPTH_TEST)
        self.prog = self.ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader=FRAGMENT_SHADER)
        self.prog["light_dir"].value = tuple(np.array([0.35, 0.55, 0.76]) / np.linalg.norm([0.35, 0.55, 0.76]))
        self.prog["eye_dir"].value = (0.0, 0.0, 1.0)
        self.prog["mvp"].write(_ortho(width, height).T.copy().tobytes())
        self.mesh = self.ctx.vertex_array(self.prog, [(self.ctx.buffer(self.skin.vertices.tobytes()), *LAYOUT)],
                                          index_buffer=self.ctx.buffer(self.skin.indices.tobytes()),
                                          index_element_size=4)
        self.unbind = np.linalg.inv(self.skin.bind)
        self.fathers = [self.skin.names.index(f) if (f := body.members[n].father) else -1 for n in self.skin.names]
        self.bones = np.tile(np.eye(4, dtype=np.float32), (BONES, 1, 1))  # the last one: the ground's
        self.shown = np.ones(BONES, np.float32)
        ground = np.array([[0, 0, -300], [width, 0, -300], [width, height * 0.07, -300],
                           [0, 0, -300], [width, height * 0.07, -300], [0, height * 0.07, -300]], np.float32)
        g = np.hstack([ground, np.tile([0, 0, 1], (6, 1)), np.tile(np.array(self.character.background) * 1.8 + 0.05,
                                                                   (6, 1)), np.tile([BONES - 1, 0, 0, 0, 1, 0, 0, 0],
                                                                                    (6, 1))]).astype(np.float32)
        self.ground = self.ctx.vertex_array(self.prog, [(self.ctx.buffer(g.tobytes()), *LAYOUT)])
        self.fbo = self.ctx.simple_framebuffer((width, height), samples=samples)
        self.resolve = self.ctx.simple_framebuffer((width, height)) if samples else self.fbo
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
        """BGR image of the character with each member at (joint, abs angle); members not given are hidden."""
        for i, name in enumerate(self.skin.names):  # fathers first
            if name in segments:
                (x, y), angle = segments[name]
                self.bones[i] = placement(x, self.height - y, DEPTH.get(name, 0.0), angle) @ self.unbind[i]
            elif self.fathers[i] >= 0:  # hidden: what is blended with it moves with its father
                self.bones[i] = self.bones[self.fathers[i]]
            self.shown[i] = name in segments
        return self._draw(self.ground if self.character.ground else None)

    def _draw(self, ground) -> np.ndarray:
        """The mesh with the current bones (and `ground`, a vertex array, unless None) -> BGR image."""
        self.fbo.use()
        self.fbo.clear(*self.character.background, 1.0, depth=1.0)
        self.prog["bones"].write(self.bones.transpose(0, 2, 1).tobytes())
        self.prog["shown"].write(self.shown.tobytes())
        if ground is not None:
            ground.render()
        self.mesh.render()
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


def draw_overlay(image: np.ndarray, markers: MarkerSet | None, pose: BodyPose | None) -> np.ndarray:
    """The seed's debug window: oriented boxes of the components and the solved skeleton."""
    out = image.copy()
    if markers is not None:
        for b in markers.boxes:
            pts = cv2.boxPoints((b.center, b.size, b.angle_deg)).astype(np.int32)
            cv2.polylines(out, [pts], True, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.polylines(out, [pts], True, DISPLAY_BGR.get(b.colour, (255, 255, 255)), 1, cv2.LINE_AA)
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
