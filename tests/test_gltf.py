"""motion.glb read back by a small glTF 2.0 reader of our own: structure, keyframes, and the skinned mesh."""

import json
import math
import struct

import numpy as np
import pytest

from body.gltf import write_glb
from body.model import forward_kinematics, load_body, wrap
from body.rig import Rig
from nodes.render.character import load_character, skin_data, skinned_character

BODY = load_body("full_body")
COMPONENTS = {5126: np.float32, 5123: np.uint16, 5125: np.uint32}
WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def read_glb(path):
    """(the JSON document, accessor index -> array), checking the container as the spec lays it out."""
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    json_len, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON" and json_len % 4 == 0
    doc = json.loads(data[20:20 + json_len])
    bin_len, kind = struct.unpack_from("<I4s", data, 20 + json_len)
    assert kind == b"BIN\0" and bin_len == doc["buffers"][0]["byteLength"]
    blob = data[28 + json_len:28 + json_len + bin_len]

    def accessor(i):
        a = doc["accessors"][i]
        view = doc["bufferViews"][a["bufferView"]]
        assert view["byteOffset"] % 4 == 0
        arr = np.frombuffer(blob, COMPONENTS[a["componentType"]], a["count"] * WIDTH[a["type"]], view["byteOffset"])
        return arr.reshape(a["count"], WIDTH[a["type"]]) if WIDTH[a["type"]] > 1 else arr

    return doc, accessor


def quat_z(q):
    """Degrees about Z of a unit quaternion (x, y, z, w) that turns about Z only."""
    assert abs(q[0]) < 1e-7 and abs(q[1]) < 1e-7
    return math.degrees(2 * math.atan2(q[2], q[3]))


def world_at(doc, accessor, frame):
    """Each node's world matrix at a keyframe: rest translations, animated rotations and hips translation."""
    nodes = doc["nodes"]
    local = {i: (np.array(n.get("translation", [0, 0, 0]), float), 0.0) for i, n in enumerate(nodes)}
    anim = doc["animations"][0]
    for ch in anim["channels"]:
        out = accessor(anim["samplers"][ch["sampler"]]["output"])[frame]
        t, a = local[ch["target"]["node"]]
        local[ch["target"]["node"]] = (np.array(out, float), a) if ch["target"]["path"] == "translation" \
            else (t, quat_z(out))
    parent = {k: i for i, n in enumerate(nodes) for k in n.get("children", [])}
    world = {}

    def matrix(i):
        if i not in world:
            t, a = local[i]
            c, s = math.cos(math.radians(a)), math.sin(math.radians(a))
            m = np.array([[c, -s, 0, t[0]], [s, c, 0, t[1]], [0, 0, 1, t[2]], [0, 0, 0, 1]])
            world[i] = matrix(parent[i]) @ m if i in parent else m
        return world[i]

    return [matrix(i) for i in range(len(nodes))]


@pytest.mark.parametrize("naming", ["members", "mixamo"])
def test_motion_glb_reads_back_as_the_motion_and_the_character_skinned_to_it(tmp_path, naming):
    rig = Rig.build(BODY, naming, 1.75)
    character, base = load_character("gingy")
    skin = skin_data(skinned_character(BODY, character, base), rig)
    poses = [{"torso": 10.0 * k, "upper_arm_left": -120 + 40 * k, "forearm_left": 90 - 60 * k,
              "thigh_right": 150.0, "shin_right": -30.0 * k} for k in range(4)]
    times = np.array([0.0, 0.04, 0.07, 0.11])  # the source's, not a fixed rate
    roots = np.array([rig.root_position((320 + 20 * k, 272 - 5 * k), (320, 272), rig.hip_height) for k in range(4)])
    write_glb(tmp_path / "motion.glb", rig, skin, times, np.array([rig.rotations(p) for p in poses]), roots)
    doc, accessor = read_glb(tmp_path / "motion.glb")
    assert len(doc["skins"]) == len(doc["animations"]) == len(doc["meshes"]) == 1
    names = [n["name"] for n in doc["nodes"]]
    assert names[:len(rig.joints)] == [j.name for j in rig.joints]
    anim = doc["animations"][0]
    assert {s["input"] for s in anim["samplers"]} == {anim["samplers"][0]["input"]}
    assert accessor(anim["samplers"][0]["input"]) == pytest.approx(times)
    prim = doc["meshes"][0]["primitives"][0]["attributes"]
    weights, joints = accessor(prim["WEIGHTS_0"]), accessor(prim["JOINTS_0"]).astype(int)
    assert np.allclose(weights.sum(axis=1), 1, atol=1e-6) and (weights >= 0).all()
    blended = (weights.max(axis=1) < 0.999).sum()
    assert blended > 100  # elbows and knees bend in one piece
    ibm = accessor(doc["skins"][0]["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    position = accessor(prim["POSITION"]).astype(float)
    joint_nodes = doc["skins"][0]["joints"]
    at = {j.member: names.index(j.name) for j in rig.joints if j.member}
    end = {"torso": "head" if naming == "members" else "Neck", "upper_arm_left": "forearm_left"
           if naming == "members" else "LeftForeArm", "forearm_left": "forearm_left_end"
           if naming == "members" else "LeftHand"}
    for k, rel in enumerate(poses):
        world = world_at(doc, accessor, k)
        truth = forward_kinematics(BODY, rel)
        for member, tip in end.items():
            a, b = world[at[member]][:3, 3], world[names.index(tip)][:3, 3]
            got = math.degrees(math.atan2(-(b[0] - a[0]), b[1] - a[1]))
            assert wrap(got - truth[member].abs_deg) == pytest.approx(0, abs=1e-4), (k, member)
        # the mesh, skinned as a viewer skins it: the forearm's own vertices lie along the forearm
        skins = np.stack([world[joint_nodes[j]] @ ibm[j] for j in range(len(joint_nodes))])
        homo = np.hstack([position, np.ones((len(position), 1))])
        posed = np.einsum("vk,vkij,vj->vi", weights, skins[joints], homo)[:, :2]
        own = (joints[:, 0] == at["forearm_left"]) & (weights[:, 0] > 0.999)
        a, b = world[at["forearm_left"]][:3, 3][:2], world[names.index(end["forearm_left"])][:3, 3][:2]
        t = np.clip((posed[own] - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        off = np.linalg.norm(posed[own] - (a + t[:, None] * (b - a)), axis=1)
        assert off.max() <= BODY.members["forearm_left"].width / 2 * rig.metres_per_px * 1.3, k
    height = position[:, 1].max() - position[:, 1].min()
    assert height == pytest.approx(1.75, rel=0.03)  # the character as tall as the actor
