"""Characters: which mesh each member wears (a small YAML file), and the built-in Gingy.

    name: my_character
    background: [0.08, 0.09, 0.12]      # RGB 0-1
    ground: true
    members:
      torso: {mesh: torso.obj, scale: 1.0, offset: [0, 0, 0]}   # paths relative to this file
      head:  {mesh: "builtin:gingy"}                             # the procedural gingerbread part
      shin_left: {mesh: cylinder}                                # the seed's white cylinder
Members not listed wear a white oriented cylinder, as in the seed.

The renderer draws a character as one skinned mesh (`skinned_character`): every
member's mesh placed in the T-pose, each vertex tied to its member, and where two
built-in Gingy limbs meet (elbows, knees) one tube runs on through a ball at the
joint, its vertices blended between the two members, so the limb bends in one
piece instead of two capsules parting at the joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from body.gltf import SkinData
from body.model import BodyModel, forward_kinematics
from body.rig import Rig, t_pose
from graph.yamlfile import find_builtin_or_file, load_model
from nodes.render.meshes import Mesh, MeshError, capsule, cylinder, ellipsoid, indexed, load_obj, load_rtg, tube

CHARACTER_DIR = Path(__file__).resolve().parent / "characters"
DOUGH = (0.76, 0.45, 0.16)
ICING = (0.97, 0.97, 0.95)


class CharacterError(ValueError):
    pass


class MemberLook(BaseModel):
    model_config = ConfigDict(extra="forbid")
    mesh: str = "builtin:gingy"
    scale: float | tuple[float, float, float] = 1.0
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Character(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = "custom"
    background: tuple[float, float, float] = (0.08, 0.09, 0.12)
    ground: bool = True
    default_mesh: str = "cylinder"
    members: dict[str, MemberLook] = Field(default_factory=dict)


def load_character(name_or_path: str | Path) -> tuple[Character, Path]:
    path = find_builtin_or_file(name_or_path, CHARACTER_DIR, "character", CharacterError)
    return load_model(path, Character, CharacterError), path.parent


DETAIL = {"rings": 4, "segments": 8}  # icing, eyes, buttons: a few pixels wide, 64 triangles do
# arms in front of the torso, legs behind it (pixels towards the camera)
DEPTH = {"upper_arm_left": 40.0, "upper_arm_right": 40.0, "forearm_left": 45.0, "forearm_right": 45.0,
         "thigh_left": -8.0, "thigh_right": -8.0, "shin_left": -8.0, "shin_right": -8.0, "head": 5.0}
BONES = 16  # skinning matrices the shader holds: one per member, the last one the ground's (never moves)


def gingy_part(member: str, length: float, width: float, open_base: bool = False, open_end: bool = False) -> Mesh:
    """A gingerbread member in pixels: rounded dough, icing zigzags, face and buttons. A limb joined in one
    piece to its father (`open_base`) or its child (`open_end`) runs on as a tube to that joint."""
    r = width / 2
    z = r * 0.9  # icing sits on the front surface
    if member == "head":
        rx, ry = max(r, length * 0.45), length / 2
        parts = [ellipsoid((0, ry, 0), (rx, ry, rx * 0.55), DOUGH)]
        for sx in (-1, 1):
            parts.append(ellipsoid((sx * rx * 0.38, ry * 1.2, rx * 0.5), (rx * 0.16, rx * 0.2, rx * 0.1), ICING,
                                   **DETAIL))
            parts.append(ellipsoid((sx * rx * 0.38, ry * 1.17, rx * 0.58), (rx * 0.07, rx * 0.09, rx * 0.05),
                                   (0.1, 0.08, 0.08), **DETAIL))
            parts.append(ellipsoid((sx * rx * 0.4, ry * 1.52, rx * 0.48), (rx * 0.22, rx * 0.05, rx * 0.05),
                                   (0.35, 0.8, 0.85), **DETAIL))
        for k in range(7):  # the smile
            a = -0.9 + 1.8 * k / 6
            parts.append(ellipsoid((rx * 0.42 * a, ry * (0.62 - 0.22 * (1 - a * a)), rx * 0.52),
                                   (rx * 0.09,) * 2 + (rx * 0.05,), (0.85, 0.14, 0.2), **DETAIL))
        return Mesh.concat(parts)
    if member == "torso":
        parts = [ellipsoid((0, length / 2, 0), (r * 1.2, length * 0.58, r * 0.55), DOUGH)]
        for y in (0.45, 0.68):
            parts.append(ellipsoid((0, length * y, r * 0.55), (r * 0.16, r * 0.2, r * 0.1), (0.42, 0.2, 0.55), **DETAIL))
        for k in range(9):  # zigzag icing at the waist
            x = -r * 0.8 + k * r * 0.2
            y = length * (0.14 if k % 2 else 0.19)
            parts.append(ellipsoid((x, y, r * 0.52), (r * 0.12, r * 0.06, r * 0.06), ICING, **DETAIL))
        return Mesh.concat(parts)
    if open_base or open_end:
        parts = [tube(r, 0.0 if open_base else r, length if open_end else length - r, DOUGH)]
        parts += [ellipsoid((0, y, 0), (r,) * 3, DOUGH, rings=8, segments=16)
                  for y, is_open in ((r, open_base), (length - r, open_end)) if not is_open]
    else:
        parts = [capsule(r, length, DOUGH)]
    for k in range(5):  # icing squiggle near the free end (wrists, ankles)
        x = -r * 0.6 + k * r * 0.3
        y = length * (0.82 if k % 2 else 0.87)
        parts.append(ellipsoid((x, y, z), (r * 0.2, r * 0.08, r * 0.08), ICING, **DETAIL))
    return Mesh.concat(parts)


def member_meshes(body: BodyModel, character: Character, base: Path, joined: dict[str, str] | None = None
                  ) -> dict[str, Mesh]:
    """Each member's mesh in pixels, base at the joint, pointing up +Y.

    A mesh file is stretched along Y to its member's length; across (X, Z)
    every file mesh shares one scale, the root's, so the character keeps the
    proportions it was modelled with.
    """
    out = {}
    across: float | None = None
    for name in [body.root, *[n for n in body.members if n != body.root]]:
        m = body.members[name]
        look = character.members.get(name, MemberLook(mesh=character.default_mesh))
        try:
            if look.mesh == "builtin:gingy":
                joins = joined or {}
                mesh = gingy_part(name, m.length, m.width, name in joins, name in joins.values())
            elif look.mesh == "cylinder":
                mesh = cylinder(m.width / 2, m.length, (1.0, 1.0, 1.0))
            else:
                path = (base / look.mesh) if not Path(look.mesh).is_absolute() else Path(look.mesh)
                if not path.is_file():
                    raise CharacterError(f"member {name}: mesh file {path} not found")
                mesh = load_rtg(path) if path.suffix.lower() == ".rtg" else load_obj(path)
                k = m.length / max(mesh.height(), 1e-9)
                across = across or k
                stretch = np.array([across, k, across], np.float32)
                normals = mesh.normals / stretch
                normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
                mesh = Mesh(mesh.positions * stretch, normals.astype(np.float32), mesh.colours)
        except MeshError as exc:
            raise CharacterError(str(exc)) from None
        scale = look.scale if isinstance(look.scale, tuple) else (look.scale,) * 3
        out[name] = Mesh(mesh.positions * scale + look.offset, mesh.normals, mesh.colours)
    return out


def joined_limbs(body: BodyModel, character: Character) -> dict[str, str]:
    """member -> its father, where both wear the built-in Gingy limb and the member hangs off the father's
    end: the joints (elbows, knees) the character bends in one piece."""
    def limb(name: str) -> bool:
        look = character.members.get(name, MemberLook(mesh=character.default_mesh))
        return look.mesh == "builtin:gingy" and name not in ("torso", "head") and name != body.root

    out = {}
    for name, m in body.members.items():
        if m.father and limb(name) and limb(m.father) and abs(m.offset) < 1e-9 \
                and abs(m.fixation - body.members[m.father].length) < 1e-9:
            out[name] = m.father
    return out


def placement(x: float, y: float, z: float, angle_deg: float) -> np.ndarray:
    """A member's frame (base at the origin, pointing up +Y) turned by its abs angle about Z and moved to its
    joint (X right, Y up): DESIGN.md's angle convention."""
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1]], np.float32)


@dataclass
class SkinnedMesh:
    """A character as one mesh in its bind pose, the T-pose (model pixels, X right, Y up, Z towards the
    camera, the hips at the origin). Each vertex row: position, normal, colour, four member indices, four
    weights; the first index is the member the vertex belongs to (the renderer hides a member by it)."""

    names: list[str]  # members, in the order of the indices
    bind: np.ndarray  # (members, 4, 4): each member's T-pose placement
    vertices: np.ndarray  # (v, 17) float32
    indices: np.ndarray  # uint32, three per triangle

    @property
    def triangles(self) -> int:
        return len(self.indices) // 3


BLEND = 1.2  # a joined joint blends over this many limb radii on each side


def _smooth(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def skinned_character(body: BodyModel, character: Character, base: Path) -> SkinnedMesh:
    """Every member's mesh in the T-pose, tied to its member; joined limbs blended near their joint, with a
    ball there, the father's width, that fills the joint's outside at any bend."""
    names = body.order
    if len(names) >= BONES:
        raise CharacterError(f"a character has at most {BONES - 1} members, body {body.name!r} has {len(names)}")
    joined = joined_limbs(body, character)
    meshes = member_meshes(body, character, base, joined)
    fk = forward_kinematics(body, t_pose(body), root=(0.0, 0.0))
    bind = np.stack([placement(fk[n].joint[0], -fk[n].joint[1], DEPTH.get(n, 0.0), fk[n].abs_deg) for n in names])
    index = {n: i for i, n in enumerate(names)}
    rows = []

    def add(mesh: Mesh, member: str, ties: list[tuple[str, np.ndarray]]) -> None:
        """`ties`: (other member, weight per vertex); the member itself keeps the rest."""
        n = len(mesh.positions)
        joints = np.zeros((n, 4), np.float32)
        weights = np.zeros((n, 4), np.float32)
        joints[:, 0] = index[member]
        weights[:, 0] = 1.0
        for k, (other, w) in enumerate(ties, start=1):
            joints[:, k], weights[:, k] = index[other], w
            weights[:, 0] -= w
        m = bind[index[member]]
        pos = mesh.positions @ m[:3, :3].T + m[:3, 3]
        rows.append(np.hstack([pos, mesh.normals @ m[:3, :3].T, mesh.colours, joints, weights]))

    for name in names:
        mesh, y = meshes[name], meshes[name].positions[:, 1]
        ties = []
        if name in joined:
            father = joined[name]
            reach = BLEND * max(body.members[name].width, body.members[father].width) / 2
            ties.append((father, 0.5 * (1 - _smooth(y / reach))))
        for child in (c for c, f in joined.items() if f == name):
            reach = BLEND * max(body.members[name].width, body.members[child].width) / 2
            ties.append((child, 0.5 * (1 - _smooth((body.members[name].length - y) / reach))))
        add(mesh, name, ties)
        if name in joined:  # rigid: blended matrices would shrink it (by cos(bend / 2)), where it is needed most
            add(ellipsoid((0, 0, 0), (body.members[joined[name]].width / 2,) * 3, DOUGH, rings=8, segments=16),
                name, [])
    vertices, indices = indexed(np.vstack(rows).astype(np.float32))
    return SkinnedMesh(names, bind, vertices, indices)


def skin_data(skinned: SkinnedMesh, rig: Rig) -> SkinData:
    """The character bound to a rig (motion.glb): metres, and each vertex's members as the rig's joints."""
    carrier = {j.member: i for i, j in enumerate(rig.joints) if j.member is not None}
    v = skinned.vertices
    members = v[:, 9:13].astype(int)
    joints = np.array([carrier[n] for n in skinned.names])[members]
    return SkinData(v[:, :3] * rig.metres_per_px, v[:, 3:6], v[:, 6:9], joints, v[:, 13:17], skinned.indices)
