"""BVH for the body model: an incremental writer (DESIGN.md's contract) and a reader.

Writer: the joints of a `body.rig.Rig` (one per member, named as the member,
at the member's joint; or Mixamo's tree), at rest in the T-pose. Each joint has
`Zrotation Xrotation Yrotation`, the Euler angles of its rotation relative to
its parent (R = Rz Rx Ry). In 2-D (`write`) a member's Zrotation is its `rel`
angle less its T-pose one, X and Y always 0, the image plane X-Y; in 3-D
(`write_pose`, the world of `cameras.yaml`) all three turn. X right, Y up;
units are metres (or the model's pixels, for the fake camera).

Reader: any BVH (ours, CMU- or Mixamo-style names); joint positions by
forward kinematics, projected onto the X-Y plane, mapped onto members.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from body.model import BodyModel, abs_angle
from body.rig import Rig, euler_zxy


class BvhError(ValueError):
    pass


# -- writer -------------------------------------------------------------------
FRAMES_FIELD = 12  # "Frames:" is rewritten in place, padded to this width


def _numbers(values) -> str:
    return " ".join(f"{round(v, 6) + 0.0:.6f}" for v in values)  # rounded, + 0.0: no "-0.000000"


class BvhWriter:
    """`rig` None: our member names in the model's pixels, Y = `height` (the image's) - image y, the fake
    camera's `motion:=FILE.bvh`; a rig: its names and metres, the first frame's hips on the floor's origin at
    the rig's hip height (DESIGN.md's world without a calibration board)."""

    def __init__(self, path: Path, body: BodyModel, frame_time: float, height: float, rig: Rig | None = None
                 ) -> None:
        self.path = path
        self.rig = rig or Rig.build(body, "members")
        self.origin: tuple[float, float] | None = None if rig else (0.0, height)
        self.lift = self.rig.hip_height if rig else 0.0
        self.frames = 0
        self.fh: IO[str] = open(path, "w")
        lines = ["HIERARCHY"]
        self._joint(0, 0, lines)
        lines += ["MOTION", "Frames: " + "0".ljust(FRAMES_FIELD)]
        self.fh.write("\n".join(lines) + "\n")
        self._frames_pos = self.fh.tell() - FRAMES_FIELD - 1
        self.fh.write(f"Frame Time: {frame_time:.9f}\n")
        self.fh.flush()

    def _joint(self, index: int, depth: int, lines: list[str]) -> None:
        pad = "  " * depth
        j = self.rig.joints[index]
        if j.parent < 0:
            lines += [f"ROOT {j.name}", "{", f"  OFFSET {_numbers(j.offset)}",
                      "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
        else:
            lines += [f"{pad}JOINT {j.name}", f"{pad}{{", f"{pad}  OFFSET {_numbers(j.offset)}",
                      f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation"]
        for kid in (k for k, c in enumerate(self.rig.joints) if c.parent == index):
            self._joint(kid, depth + 1, lines)
        if j.end is not None:
            lines += [f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {_numbers(j.end)}", f"{pad}  }}"]
        lines.append(f"{pad}}}")

    def write(self, root: tuple[float, float], rel: dict[str, float | None]) -> None:
        """One 2-D frame: the hips' image position and each member's rel angle (None: never seen)."""
        if self.origin is None:
            self.origin = root
        self.write_pose(self.rig.root_position(root, self.origin, self.lift),
                        self.rig.local_rotations(self.rig.world_2d(rel)))

    def write_pose(self, root: tuple[float, float, float] | np.ndarray, local: np.ndarray) -> None:
        """One frame: the root joint's position (rig units) and every joint's rotation relative to its parent
        ((joints, 3, 3), `Rig.local_rotations`)."""
        vals = [float(v) for v in root]
        for m in local:
            vals += euler_zxy(m)
        self.fh.write(_numbers(vals) + "\n")
        self.frames += 1

    def flush(self) -> None:
        """Make the file on disk valid for the frames written so far."""
        self.fh.flush()
        pos = self.fh.tell()
        self.fh.seek(self._frames_pos)
        self.fh.write(str(self.frames).ljust(FRAMES_FIELD))
        self.fh.seek(pos)
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self) -> None:
        self.flush()
        self.fh.close()


# -- reader -------------------------------------------------------------------
@dataclass
class BvhJoint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    end: np.ndarray | None = None  # End Site offset


@dataclass
class Bvh:
    joints: list[BvhJoint]
    frame_time: float
    motion: np.ndarray  # frames x channels

    def positions(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """World positions of every joint and of every End Site (NaN where none)."""
        n = len(self.joints)
        pos = np.zeros((n, 3))
        ends = np.full((n, 3), np.nan)
        rots = [np.eye(3)] * n
        values = self.motion[frame]
        col = 0
        for i, j in enumerate(self.joints):
            local_t = j.offset.copy()
            r = np.eye(3)
            for ch in j.channels:
                v = values[col]
                col += 1
                if ch.endswith("position"):
                    local_t["XYZ".index(ch[0])] += v
                else:
                    r = r @ _rot(ch[0], v)
            if j.parent < 0:
                rots[i] = r
                pos[i] = local_t
            else:
                rots[i] = rots[j.parent] @ r
                pos[i] = pos[j.parent] + rots[j.parent] @ local_t
            if j.end is not None:
                ends[i] = pos[i] + rots[i] @ j.end
        return pos, ends


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def read_bvh(path: Path) -> Bvh:
    try:
        tokens = path.read_text().split()
    except UnicodeDecodeError:
        raise BvhError(f"{path}: not a text BVH file") from None
    it = iter(tokens)
    joints: list[BvhJoint] = []
    stack: list[int] = []
    try:
        if next(it) != "HIERARCHY":
            raise BvhError(f"{path}: does not start with HIERARCHY")
        pending_end = False
        for tok in it:
            if tok in ("ROOT", "JOINT"):
                joints.append(BvhJoint(next(it), stack[-1] if stack else -1, np.zeros(3)))
            elif tok == "End":
                next(it)
                pending_end = True
            elif tok == "{":
                stack.append(-2 if pending_end else len(joints) - 1)
            elif tok == "}":
                stack.pop()
                pending_end = False
            elif tok == "OFFSET":
                off = np.array([float(next(it)) for _ in range(3)])
                if pending_end:
                    joints[[s for s in stack if s >= 0][-1]].end = off
                else:
                    joints[-1].offset = off
            elif tok == "CHANNELS":
                joints[-1].channels = [next(it) for _ in range(int(next(it)))]
            elif tok == "MOTION":
                break
        if next(it) != "Frames:":
            raise BvhError(f"{path}: missing 'Frames:'")
        n = int(next(it))
        if next(it) != "Frame" or next(it) != "Time:":
            raise BvhError(f"{path}: missing 'Frame Time:'")
        frame_time = float(next(it))
        values = [float(v) for v in it]
    except (StopIteration, ValueError, IndexError) as exc:
        raise BvhError(f"{path}: malformed BVH ({exc or 'unexpected end'})") from None
    width = sum(len(j.channels) for j in joints)
    if not joints or width == 0 or n <= 0 or len(values) < n * width or frame_time <= 0:
        raise BvhError(f"{path}: no usable motion ({n} frames, {len(values)} values, {width} channels)")
    return Bvh(joints, frame_time, np.array(values[: n * width]).reshape(n, width))


ALIASES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # member: (start joint names, end joint names); names compared lower-case without separators
    "torso": (("torso", "hips", "pelvis", "root"), ("neck", "neck1", "spine3", "chest2", "upperchest", "head")),
    "head": (("head", "neck"), ("headend", "headtop", "headtopend", "@end")),
    "upper_arm_left": (("upperarmleft", "leftarm", "leftupperarm", "lshoulder", "larm"), ("@child",)),
    "forearm_left": (("forearmleft", "leftforearm", "leftlowerarm", "lelbow", "lforearm"), ("@child",)),
    "upper_arm_right": (("upperarmright", "rightarm", "rightupperarm", "rshoulder", "rarm"), ("@child",)),
    "forearm_right": (("forearmright", "rightforearm", "rightlowerarm", "relbow", "rforearm"), ("@child",)),
    "thigh_left": (("thighleft", "leftupleg", "leftthigh", "lhip", "lthigh", "leftupperleg"), ("@child",)),
    "shin_left": (("shinleft", "leftleg", "leftshin", "lknee", "lshin", "leftlowerleg"), ("@child",)),
    "thigh_right": (("thighright", "rightupleg", "rightthigh", "rhip", "rthigh", "rightupperleg"), ("@child",)),
    "shin_right": (("shinright", "rightleg", "rightshin", "rknee", "rshin", "rightlowerleg"), ("@child",)),
}


def _norm(name: str) -> str:
    return name.split(":")[-1].lower().replace("_", "").replace("-", "").replace(" ", "")


@dataclass
class MemberMotion:
    frame_time: float
    frames: list[tuple[dict[str, float | None], tuple[float, float]]]


def member_plan(bvh: Bvh, body: BodyModel) -> dict[str, tuple[int, int | str]]:
    """Each member's (start joint, end joint or "@end" = the start's End Site) in this BVH."""
    names = [_norm(j.name) for j in bvh.joints]
    children = {i: [k for k, j in enumerate(bvh.joints) if j.parent == i] for i in range(len(bvh.joints))}
    plan: dict[str, tuple[int, int | str]] = {}
    for member in body.members:
        starts, ends = ALIASES.get(member, ((_norm(member),), ("@child",)))
        start = next((names.index(s) for s in starts if s in names), None)
        if start is None:
            continue
        end: int | str | None = None
        for e in ends:
            if e == "@child" or (e == "@end" and not children[start]):
                end = children[start][0] if children[start] else "@end"
                break
            if e in names and names.index(e) != start:
                end = names.index(e)
                break
        if end is not None:
            plan[member] = (start, end)
    if "torso" not in plan:
        raise BvhError("cannot find the hips/torso joint in this BVH")
    return plan


def bvh_member_angles(bvh: Bvh, body: BodyModel) -> MemberMotion:
    """Per frame: each member's abs angle in the image, and the root offset (pixels)."""
    plan = member_plan(bvh, body)
    p0, _ = bvh.positions(0)
    t0 = plan["torso"][1]
    ref_len = np.linalg.norm((p0[t0] if isinstance(t0, int) else p0[0]) - p0[plan["torso"][0]])
    scale = body.members["torso"].length / ref_len if ref_len > 1e-9 else 1.0
    frames = []
    for f in range(len(bvh.motion)):
        pos, ends = bvh.positions(f)
        angles: dict[str, float | None] = {}
        for member, (s, e) in plan.items():
            a = pos[s]
            b = ends[s] if e == "@end" else pos[e]
            d = b - a
            if np.isnan(d).any() or math.hypot(d[0], d[1]) < 1e-9:
                angles[member] = None
                continue
            angles[member] = abs_angle(float(d[0]), float(-d[1]))
        root = pos[plan["torso"][0]] - p0[plan["torso"][0]]
        frames.append((angles, (float(root[0] * scale), float(-root[1] * scale))))
    return MemberMotion(bvh.frame_time, frames)
