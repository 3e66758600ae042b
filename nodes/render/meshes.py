"""Meshes: the seed's Alias RTG files, Wavefront OBJ, and procedural shapes.

A mesh is a triangle soup with per-vertex normals and colours, in the
member's own frame: its base at the origin, pointing up +Y (the seed's Maya
parts are modelled that way), X to the image's right, Z towards the camera.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class MeshError(ValueError):
    pass


@dataclass
class Mesh:
    positions: np.ndarray  # (n, 3) float32, n = 3 * triangles
    normals: np.ndarray
    colours: np.ndarray

    @staticmethod
    def concat(meshes: list[Mesh]) -> Mesh:
        return Mesh(*(np.concatenate([getattr(m, f) for m in meshes]).astype(np.float32)
                      for f in ("positions", "normals", "colours")))

    @property
    def triangles(self) -> int:
        return len(self.positions) // 3

    def height(self) -> float:
        return float(self.positions[:, 1].max() - min(0.0, float(self.positions[:, 1].min())))

    def interleaved(self) -> np.ndarray:
        return np.hstack([self.positions, self.normals, self.colours]).astype(np.float32)

    def indexed(self) -> tuple[np.ndarray, np.ndarray]:
        """(unique interleaved vertices in order of first use, uint32 index per corner): triangles share
        corners five times over in the seed's meshes, and llvmpipe shades a shared vertex once."""
        return indexed(self.interleaved())


def indexed(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of `corners` (one per triangle corner) as unique rows in order of first use and an index per corner."""
    unique, first, inverse = np.unique(corners, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return unique[order], rank[inverse.ravel()].astype(np.uint32)


def _fan(indices: list[int]) -> list[tuple[int, int, int]]:
    return [(indices[0], indices[i], indices[i + 1]) for i in range(1, len(indices) - 1)]


# -- Alias "Rtg Output 4.04" ------------------------------------------------------
def load_rtg(path: Path) -> Mesh:
    """Objects with VERTEX/NORMAL/TEXCOORD/POLYGON sections; colour from USES_MATERIAL's DIFFUSE."""
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise MeshError(f"{path}: cannot read RTG file ({exc})") from None
    if not lines or not lines[0].startswith("HEADER_TITLE Alias Rtg Output"):
        raise MeshError(f"{path}: not an Alias RTG file (no 'HEADER_TITLE Alias Rtg Output')")
    materials: dict[int, np.ndarray] = {}
    parts: list[Mesh] = []
    current_mat = None
    section = None
    verts: list[list[float]] = []
    norms: list[list[float]] = []
    polys: list[tuple[list[int], list[int]]] = []

    def flush() -> None:
        if not polys:
            return
        v, n = np.array(verts, np.float32), np.array(norms, np.float32) if norms else None
        tri_v, tri_n = [], []
        for vi, ni in polys:
            for t in _fan(list(range(len(vi)))):
                tri_v += [vi[k] for k in t]
                tri_n += [ni[k] if ni else vi[k] for k in t]
        try:
            pos = v[tri_v]
            nor = n[tri_n] if n is not None else _flat_normals(pos)
        except IndexError:
            raise MeshError(f"{path}: a polygon refers to a vertex that does not exist") from None
        colour = materials.get(current_mat, np.array([0.8, 0.8, 0.8], np.float32))
        parts.append(Mesh(pos, nor, np.tile(colour, (len(pos), 1))))

    mat_id = None
    for raw in lines:
        tok = raw.split()
        if not tok:
            continue
        key = tok[0]
        if key == "MATERIAL" and len(tok) == 2:
            mat_id = int(tok[1])
        elif key == "DIFFUSE" and mat_id is not None:
            materials[mat_id] = np.clip(np.array([float(x) for x in tok[1:4]], np.float32) * 1.2, 0, 1)
        elif key == "OBJECT_START":
            verts, norms, polys, section = [], [], [], None
        elif key == "USES_MATERIAL":
            current_mat = int(tok[1])
        elif key in ("VERTEX", "NORMAL", "TEXCOORD", "POLYGON"):
            section = key
        elif key == "OBJECT_END":
            flush()
            verts, norms, polys, section = [], [], [], None
        elif section == "VERTEX" and len(tok) == 3:
            verts.append([float(x) for x in tok])
        elif section == "NORMAL" and len(tok) == 3:
            norms.append([float(x) for x in tok])
        elif section == "POLYGON" and key == "v":
            vi, ni, mode = [], [], "v"
            for t in tok[1:]:
                if t in ("v", "n", "t"):
                    mode = t
                elif mode == "v":
                    vi.append(int(t))
                elif mode == "n":
                    ni.append(int(t))
            if len(vi) >= 3:
                polys.append((vi, ni if len(ni) == len(vi) else []))
    flush()
    if not parts:
        raise MeshError(f"{path}: RTG file has no polygons")
    return Mesh.concat(parts)


# -- Wavefront OBJ -----------------------------------------------------------------
def load_obj(path: Path, colour: tuple[float, float, float] = (0.8, 0.8, 0.8)) -> Mesh:
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise MeshError(f"{path}: cannot read OBJ file ({exc})") from None
    v: list[list[float]] = []
    vn: list[list[float]] = []
    tri_v: list[int] = []
    tri_n: list[int] = []
    for raw in lines:
        tok = raw.split()
        if not tok:
            continue
        if tok[0] == "v":
            v.append([float(x) for x in tok[1:4]])
        elif tok[0] == "vn":
            vn.append([float(x) for x in tok[1:4]])
        elif tok[0] == "f":
            idx = [t.split("/") for t in tok[1:]]
            vi = [int(i[0]) - 1 if int(i[0]) > 0 else len(v) + int(i[0]) for i in idx]
            ni = [int(i[2]) - 1 if len(i) > 2 and i[2] else -1 for i in idx]
            for t in _fan(list(range(len(vi)))):
                tri_v += [vi[k] for k in t]
                tri_n += [ni[k] for k in t]
    if not tri_v:
        raise MeshError(f"{path}: OBJ file has no faces")
    try:
        pos = np.array(v, np.float32)[tri_v]
    except IndexError:
        raise MeshError(f"{path}: a face refers to a vertex that does not exist") from None
    if vn and min(tri_n) >= 0:
        nor = np.array(vn, np.float32)[tri_n]
    else:
        nor = _flat_normals(pos)
    return Mesh(pos, nor, np.tile(np.array(colour, np.float32), (len(pos), 1)))


def _flat_normals(pos: np.ndarray) -> np.ndarray:
    tri = pos.reshape(-1, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return np.repeat(n, 3, axis=0).astype(np.float32)


# -- procedural shapes ------------------------------------------------------------
def ellipsoid(centre: tuple[float, float, float], radii: tuple[float, float, float],
              colour: tuple[float, float, float], rings: int = 12, segments: int = 16) -> Mesh:
    th = np.linspace(0, math.pi, rings + 1)
    ph = np.linspace(0, 2 * math.pi, segments + 1)
    unit = np.array([[math.sin(t) * math.cos(p), math.cos(t), math.sin(t) * math.sin(p)] for t in th for p in ph])
    grid = unit.reshape(rings + 1, segments + 1, 3)
    quads = []
    for i in range(rings):
        for j in range(segments):
            a, b, c, d = grid[i, j], grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]
            quads += [a, b, c, a, c, d]
    u = np.array(quads, np.float32)
    r = np.array(radii, np.float32)
    pos = u * r + np.array(centre, np.float32)
    nor = u / np.maximum(r, 1e-6)
    nor /= np.maximum(np.linalg.norm(nor, axis=1, keepdims=True), 1e-12)
    return Mesh(pos, nor.astype(np.float32), np.tile(np.array(colour, np.float32), (len(pos), 1)))


def cylinder(radius: float = 0.5, length: float = 1.0, colour: tuple[float, float, float] = (1, 1, 1),
             segments: int = 16) -> Mesh:
    """The seed's default member: an oriented cylinder from y=0 to y=length."""
    ang = np.linspace(0, 2 * math.pi, segments + 1)
    pos, nor = [], []
    for a0, a1 in itertools.pairwise(ang):
        p = [(math.cos(a) * radius, y, math.sin(a) * radius) for a in (a0, a1) for y in (0.0, length)]
        n = [(math.cos(a), 0.0, math.sin(a)) for a in (a0, a1) for _ in (0, 1)]
        for k in (0, 1, 3, 0, 3, 2):
            pos.append(p[k])
            nor.append(n[k])
        for y, ny in ((0.0, -1.0), (length, 1.0)):
            for q in ((0, y, 0), (math.cos(a0) * radius, y, math.sin(a0) * radius),
                      (math.cos(a1) * radius, y, math.sin(a1) * radius)):
                pos.append(q)
                nor.append((0.0, ny, 0.0))
    arr = np.array(pos, np.float32)
    return Mesh(arr, np.array(nor, np.float32), np.tile(np.array(colour, np.float32), (len(arr), 1)))


def tube(radius: float, y0: float, y1: float, colour: tuple[float, float, float], step: float = 6.0,
         segments: int = 16) -> Mesh:
    """An open cylinder along Y from `y0` to `y1`, in rings `step` apart: a skinned limb bends between them."""
    ys = np.linspace(y0, y1, max(2, math.ceil((y1 - y0) / step) + 1))
    ang = np.linspace(0, 2 * math.pi, segments + 1)
    ring = np.stack([np.cos(ang), np.zeros_like(ang), np.sin(ang)], axis=1)
    quads = []
    for ya, yb in itertools.pairwise(ys):
        for a0, a1 in itertools.pairwise(range(segments + 1)):
            quads += [(a0, ya), (a0, yb), (a1, yb), (a0, ya), (a1, yb), (a1, ya)]
    nor = np.array([ring[k] for k, _ in quads], np.float32)
    pos = nor * radius + np.array([[0.0, y, 0.0] for _, y in quads], np.float32)
    return Mesh(pos.astype(np.float32), nor, np.tile(np.array(colour, np.float32), (len(pos), 1)))


def capsule(radius: float, length: float, colour: tuple[float, float, float]) -> Mesh:
    body = cylinder(radius, max(length - 2 * radius, 1e-3), colour)
    body.positions[:, 1] += radius
    caps = {"rings": 8, "segments": 16}  # half of each end sphere is inside the cylinder
    return Mesh.concat([body, ellipsoid((0, radius, 0), (radius,) * 3, colour, **caps),
                        ellipsoid((0, length - radius, 0), (radius,) * 3, colour, **caps)])
