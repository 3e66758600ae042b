"""motion.glb: a skinned character and its motion as one glTF 2.0 binary, written with numpy, struct and json.

What any glTF viewer, a web page, Blender, Godot or Unity plays as it is: the
rig's joints as nodes (each End Site as a joint of its own, `<joint>_end`, so a
viewer shows whole bones), one skin, one mesh bound to it in the rig's rest pose
(the T-pose, hips at the origin), and one animation: each member joint's
rotation (about Z in 2-D; any, from a 3-D run) and the hips' translation, keyed at
the source's frame times.
Units are metres, Y up, the character facing +Z (glTF's own convention).
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from body.rig import Rig, quaternions, rot_z

ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
FLOAT, UNSIGNED_SHORT, UNSIGNED_INT = 5126, 5123, 5125
TYPES = {1: "SCALAR", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


@dataclass
class SkinData:
    """A mesh in the rig's rest pose, metres: per vertex up to four (rig joint index, weight)."""

    positions: np.ndarray  # (v, 3)
    normals: np.ndarray  # (v, 3)
    colours: np.ndarray  # (v, 3) linear RGB 0-1
    joints: np.ndarray  # (v, 4) rig joint indices
    weights: np.ndarray  # (v, 4), rows summing to 1
    indices: np.ndarray  # (3 t,) uint32


class _Bin:
    """The binary chunk: buffer views and accessors appended as arrays arrive."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, component: int, target: int | None = None, bounds: bool = False) -> int:
        dtype = {FLOAT: np.float32, UNSIGNED_SHORT: np.uint16, UNSIGNED_INT: np.uint32}[component]
        a = np.ascontiguousarray(array, dtype=dtype)
        width = 1 if a.ndim == 1 else int(np.prod(a.shape[1:]))
        self.data += b"\0" * (-len(self.data) % 4)
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": a.nbytes}
        if target is not None:
            view["target"] = target
        self.data += a.tobytes()
        self.views.append(view)
        acc = {"bufferView": len(self.views) - 1, "componentType": component, "count": int(a.shape[0]),
               "type": TYPES[width]}
        if bounds:
            flat = a.reshape(a.shape[0], width)
            acc["min"], acc["max"] = flat.min(axis=0).tolist(), flat.max(axis=0).tolist()
        self.accessors.append(acc)
        return len(self.accessors) - 1


def glb_bytes(rig: Rig, skin: SkinData, times: np.ndarray, rotations: np.ndarray, roots: np.ndarray,
              name: str = "character") -> bytes:
    """`times` (f,) seconds from 0, increasing; `rotations` each joint's own, relative to its parent: (f, joints)
    degrees about Z (Rig.rotations, 2-D) or (f, joints, 3, 3) matrices (Rig.local_rotations); `roots` (f, 3) the
    hips' position in metres (Rig.root_position, or the world's in 3-D)."""
    rest, ends = rig.rest_positions()
    joints = rig.joints
    names = [j.name for j in joints] + [f"{j.name}_end" for j in joints if j.end is not None]
    world = np.vstack([rest, ends[~np.isnan(ends[:, 0])]])
    parents = [j.parent for j in joints] + [i for i, j in enumerate(joints) if j.end is not None]
    nodes: list[dict] = []
    for i, n in enumerate(names):
        offset = world[i] - (world[parents[i]] if parents[i] >= 0 else 0.0)
        if parents[i] < 0:
            offset = np.array([0.0, rig.hip_height, 0.0])  # at rest it stands on the floor
        node: dict = {"name": n, "translation": [float(v) for v in offset]}
        kids = [k for k, p in enumerate(parents) if p == i]
        if kids:
            node["children"] = kids
        nodes.append(node)
    b = _Bin()
    ibm = np.tile(np.eye(4, dtype=np.float32), (len(names), 1, 1))
    ibm[:, :3, 3] = -world  # joints carry no rotation at rest: the inverse bind is a translation
    attributes = {
        "POSITION": b.add(skin.positions, FLOAT, ARRAY_BUFFER, bounds=True),
        "NORMAL": b.add(skin.normals, FLOAT, ARRAY_BUFFER),
        "COLOR_0": b.add(skin.colours, FLOAT, ARRAY_BUFFER),
        "JOINTS_0": b.add(skin.joints, UNSIGNED_SHORT, ARRAY_BUFFER),
        "WEIGHTS_0": b.add(skin.weights, FLOAT, ARRAY_BUFFER),
    }
    primitive = {"attributes": attributes, "indices": b.add(skin.indices, UNSIGNED_INT, ELEMENT_ARRAY_BUFFER),
                 "material": 0}
    skin_json = {"joints": list(range(len(names))), "skeleton": 0,
                 "inverseBindMatrices": b.add(ibm.transpose(0, 2, 1).reshape(-1, 16), FLOAT)}  # column-major
    time_acc = b.add(np.asarray(times, np.float64), FLOAT, bounds=True)
    samplers, channels = [], []

    def animate(node: int, path: str, values: np.ndarray) -> None:
        samplers.append({"input": time_acc, "output": b.add(values, FLOAT), "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})

    animate(0, "translation", np.asarray(roots))
    rotations = np.asarray(rotations, np.float64)
    if rotations.ndim == 2:
        rotations = np.array([[rot_z(a) for a in frame] for frame in rotations]).reshape(*rotations.shape, 3, 3)
    q = quaternions(rotations)
    for f in range(1, len(q)):  # each key on the same side as the last: the viewer interpolates the short way
        q[f] *= np.where(np.sum(q[f] * q[f - 1], axis=-1) < 0, -1.0, 1.0)[:, None]
    for i, j in enumerate(joints):
        if j.member is not None:
            animate(i, "rotation", q[:, i])
    mesh_node = len(nodes)
    nodes.append({"name": name, "mesh": 0, "skin": 0})
    doc = {
        "asset": {"version": "2.0", "generator": "EasyMocap body/gltf.py"},
        "scene": 0, "scenes": [{"nodes": [0, mesh_node]}], "nodes": nodes,
        "meshes": [{"name": name, "primitives": [primitive]}],
        "materials": [{"name": "vertex colours", "pbrMetallicRoughness": {
            "baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.8}}],
        "skins": [skin_json],
        "animations": [{"name": "motion", "samplers": samplers, "channels": channels}],
        "buffers": [{"byteLength": len(b.data) + (-len(b.data) % 4)}],
        "bufferViews": b.views, "accessors": b.accessors,
    }
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    data = bytes(b.data) + b"\0" * (-len(b.data) % 4)
    total = 12 + 8 + len(text) + 8 + len(data)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(text), b"JSON") + text
            + struct.pack("<I4s", len(data), b"BIN\0") + data)


def write_glb(path: Path, rig: Rig, skin: SkinData, times: np.ndarray, rotations: np.ndarray, roots: np.ndarray,
              name: str = "character") -> None:
    """`glb_bytes` into `path`, whole or not at all (a temporary name, then renamed)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(glb_bytes(rig, skin, times, rotations, roots, name))
    tmp.replace(path)
