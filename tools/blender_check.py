"""Import a motion.bvh or motion.glb into Blender (bpy) and print, as JSON, each joint's world head and tail
per frame (a .glb: at each of its keyframes, with their times) and at rest.

Run with a Python that has `bpy` (`make test` installs .venv-blender):
    .venv-blender/bin/python tools/blender_check.py motion.bvh > joints.json
    .venv-blender/bin/python tools/blender_check.py motion.bvh --file-axes > joints.json
    .venv-blender/bin/python tools/blender_check.py motion.glb --fps 30 > joints.json

Positions are Blender's (Z up) unless `--file-axes`: then in the file's own axes (X right, Y up, Z towards the
first camera: DESIGN.md's world), the import's axis conversion undone, so a 3-D run's motion.bvh reads in the
frame of its motion3d.csv.
"""

from __future__ import annotations

import argparse
import json
import os
import sys


def main(argv: list[str]) -> int:
    import bpy

    ap = argparse.ArgumentParser()
    ap.add_argument("path")
    ap.add_argument("--fps", type=int, default=30, help="a .glb's scene rate: its keyframes land on whole frames")
    ap.add_argument("--file-axes", action="store_true", help="positions in the file's axes (Y up), not Blender's")
    ns = ap.parse_args(argv)

    def at(v) -> list[float]:  # Blender's world (Z up) -> the file's: both importers take its Y up to Blender's Z
        return [v[0], v[2], -v[1]] if ns.file_axes else list(v)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    if ns.path.endswith(".glb"):
        scene.render.fps = ns.fps
        result = bpy.ops.import_scene.gltf(filepath=ns.path)
    else:
        result = bpy.ops.import_anim.bvh(filepath=ns.path, axis_forward="-Z", axis_up="Y", rotate_mode="NATIVE",
                                         update_scene_fps=True, update_scene_duration=True)
    if "FINISHED" not in result:
        print(json.dumps({"error": f"import returned {result}"}))
        return 1
    arm = next(o for o in scene.objects if o.type == "ARMATURE")
    if arm.animation_data and arm.animation_data.action:  # a .glb: exactly its keyframes
        keys = sorted({round(k.co[0], 4) for fc in arm.animation_data.action.fcurves for k in fc.keyframe_points})
    else:
        keys = list(range(scene.frame_start, scene.frame_end + 1))
    frames = []
    for f in keys:
        scene.frame_set(int(f), subframe=f - int(f))
        frames.append({pb.name: [at(arm.matrix_world @ pb.head), at(arm.matrix_world @ pb.tail)]
                       for pb in arm.pose.bones})
    rest = {b.name: [at(arm.matrix_world @ b.head_local), at(arm.matrix_world @ b.tail_local)]
            for b in arm.data.bones}  # the rest pose (the armature's own): how tall the skeleton is
    meshes = [o for o in scene.objects if o.type == "MESH"]
    print(json.dumps({"fps": scene.render.fps, "keys": keys, "frames": frames, "rest": rest,
                      "meshes": [{"name": o.name, "vertices": len(o.data.vertices),
                                  "groups": sorted(g.name for g in o.vertex_groups)} for o in meshes]}))
    return 0


if __name__ == "__main__":
    code = main(sys.argv[1:])
    sys.stdout.flush()
    os._exit(code)  # bpy 4.2 as a module can crash in its own teardown after a glTF import: the output is whole
