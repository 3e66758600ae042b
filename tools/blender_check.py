"""Import a motion.bvh into Blender (bpy) and print each joint's world head/tail per frame as JSON.

Run with a Python that has `bpy` (see `make blender-venv`):
    .venv-blender/bin/python tools/blender_check.py motion.bvh > joints.json
"""

from __future__ import annotations

import json
import sys


def main(path: str) -> int:
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.import_anim.bvh(filepath=path, axis_forward="-Z", axis_up="Y", rotate_mode="NATIVE",
                                     update_scene_fps=True, update_scene_duration=True)
    if "FINISHED" not in result:
        print(json.dumps({"error": f"import_anim.bvh returned {result}"}))
        return 1
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    scene = bpy.context.scene
    frames = []
    for f in range(scene.frame_start, scene.frame_end + 1):
        scene.frame_set(f)
        joints = {}
        for pb in arm.pose.bones:
            head = arm.matrix_world @ pb.head
            tail = arm.matrix_world @ pb.tail
            joints[pb.name] = [list(head), list(tail)]
        frames.append(joints)
    print(json.dumps({"fps": scene.render.fps, "frames": frames}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
