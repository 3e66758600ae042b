"""Characters: which mesh each member wears (a small YAML file), and the built-in Gingy.

    name: my_character
    background: [0.08, 0.09, 0.12]      # RGB 0-1
    ground: true
    members:
      torso: {mesh: torso.obj, scale: 1.0, offset: [0, 0, 0]}   # paths relative to this file
      head:  {mesh: "builtin:gingy"}                             # the procedural gingerbread part
      shin_left: {mesh: cylinder}                                # the seed's white cylinder
Members not listed wear a white oriented cylinder, as in the seed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from body.model import BodyModel
from graph.yamlfile import find_builtin_or_file, load_model
from nodes.render.meshes import Mesh, MeshError, capsule, cylinder, ellipsoid, load_obj, load_rtg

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


def gingy_part(member: str, length: float, width: float) -> Mesh:
    """A gingerbread member in pixels: rounded dough, icing zigzags, face and buttons."""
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
    parts = [capsule(r, length, DOUGH)]
    for k in range(5):  # icing squiggle near the free end (wrists, ankles)
        x = -r * 0.6 + k * r * 0.3
        y = length * (0.82 if k % 2 else 0.87)
        parts.append(ellipsoid((x, y, z), (r * 0.2, r * 0.08, r * 0.08), ICING, **DETAIL))
    return Mesh.concat(parts)


def member_meshes(body: BodyModel, character: Character, base: Path) -> dict[str, Mesh]:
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
                mesh = gingy_part(name, m.length, m.width)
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
