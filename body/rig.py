"""The rig motion.bvh and motion.glb carry: a joint tree in metres, a T-pose at rest, our names or Mixamo's.

Animators' tools expect three things of a motion file that our body model does
not give: real units, a rest pose they know (the T-pose: arms out sideways, legs
straight down) and joint names they recognise. A `Rig` is that tree, built once
from the body model. Per frame each member gets a world rotation that takes it
from the T-pose to its solved direction, and each joint its rotation relative to
its parent (`local_rotations`, the one path motion.bvh, motion.glb and the 3-D
character share):

- 2-D (`world_2d`): the solved relative angles, a turn about Z (the image plane:
  X right, Y up, Z towards the camera); the hips' image position into metres;
- 3-D (`world_3d`): the member's unit direction in the world frame of
  `cameras.yaml` (the same axes). A direction fixes a member's rotation up to a
  twist about itself: a limb takes the least turn from where its father carries
  it (a forearm keeps its upper arm's twist), and the root's twist (the actor
  turning about the spine) is the one that best puts its children's joints (the
  shoulders and hips) where they were solved, or else the last frame's.

Scale: `height` metres is the actor's standing height, which the body model is
`stature` pixels tall (its T-pose's height unless the model says otherwise), so
one model pixel is `height / stature` metres.

With Mixamo's names the tree is theirs (Hips, Spine, Spine1, Spine2, Neck,
Head, Left/Right Shoulder, Arm, ForeArm, Hand, UpLeg, Leg, Foot, ToeBase); the
joints that have no member of ours (the spine's, the shoulders', hands, feet)
carry whatever rotation keeps them rigid with the member they belong to, so the
joint positions give the members' angles exactly as our own tree does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from body.model import BodyModel, forward_kinematics, wrap

Naming = Literal["members", "mixamo"]
NAMINGS: tuple[str, ...] = ("members", "mixamo")
SIDES = (("Left", "left"), ("Right", "right"))
SPINE = (("Spine", 0.1), ("Spine1", 0.35), ("Spine2", 0.6))  # Mixamo's spine joints, share of the torso
FOOT = (0.12, 0.05)  # heel to toe base, toe base to tip, in statures: only along Z, never in the image


class RigError(ValueError):
    pass


def rest_direction(abs_deg: float) -> np.ndarray:
    """A direction in the image (DESIGN.md's abs angle: 0 up, 90 to the image's left) as a world vector, Y up."""
    a = math.radians(abs_deg)
    return np.array([-math.sin(a), math.cos(a), 0.0])


def rot_z(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


_EYE = np.eye(3)
_EYE.setflags(write=False)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`np.cross` of two 3-vectors, the same products and differences (so the same bits), without its ~50 us of
    array plumbing: the 3-D take calls it a dozen times a frame."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def about(axis: np.ndarray, rad: float) -> np.ndarray:
    """The rotation by `rad` about the unit `axis` (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return _EYE + math.sin(rad) * k + (1.0 - math.cos(rad)) * (k @ k)


def swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The least rotation taking unit `a` to unit `b` (about their common normal); a half turn about Z, or about
    X for `a` along Z, when they are opposite."""
    axis = cross(a, b)
    s, c = float(np.linalg.norm(axis)), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        other = np.array([1.0, 0.0, 0.0]) if abs(a[2]) > 0.9 else np.array([0.0, 0.0, 1.0])
        perp = other - a * np.dot(a, other)
        return about(perp / np.linalg.norm(perp), math.pi)
    return about(axis / s, math.atan2(s, c))


def euler_zxy(m: np.ndarray) -> tuple[float, float, float]:
    """Degrees (z, x, y) with m = Rz(z) Rx(x) Ry(y): a BVH joint's `Zrotation Xrotation Yrotation` channels."""
    x = math.asin(max(-1.0, min(1.0, float(m[2, 1]))))
    if math.cos(x) > 1e-9:
        z = math.atan2(-m[0, 1], m[1, 1])
        y = math.atan2(-m[2, 0], m[2, 2])
    else:  # X at +-90 deg: Z and Y turn about one axis; all of it on Z
        z, y = math.atan2(m[1, 0], m[0, 0]), 0.0
    return math.degrees(z), math.degrees(x), math.degrees(y)


def quaternions(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 4) unit quaternions (x, y, z, w), w >= 0 (glTF's order)."""
    m = np.asarray(m, np.float64)
    w = np.sqrt(np.maximum(0.0, 1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2])) / 2
    x = np.sqrt(np.maximum(0.0, 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2])) / 2
    y = np.sqrt(np.maximum(0.0, 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2])) / 2
    z = np.sqrt(np.maximum(0.0, 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2])) / 2
    q = np.stack([np.copysign(x, m[..., 2, 1] - m[..., 1, 2]), np.copysign(y, m[..., 0, 2] - m[..., 2, 0]),
                  np.copysign(z, m[..., 1, 0] - m[..., 0, 1]), w], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@dataclass(frozen=True)
class RigJoint:
    name: str
    parent: int  # index into Rig.joints; -1 for the root
    offset: np.ndarray  # metres from the parent's joint at rest (world axes: rest rotations are all zero)
    member: str | None  # the member whose direction this joint turns with; None: rigid with its parent
    end: np.ndarray | None = None  # a leaf's End Site offset, metres


def t_pose(body: BodyModel) -> dict[str, float]:
    """Relative angles of the T-pose: the root upright; the root's children fixed in its upper half and to a
    side (arms) straight out to that side; those fixed in its lower half (legs) straight down; every other
    member (head, forearms, shins) in line with its father."""
    root = body.root
    half = body.members[root].length / 2
    out: dict[str, float] = {}
    for name, m in body.members.items():
        if m.father == root and m.fixation > half and abs(m.offset) > 1e-9:
            out[name] = -90.0 if m.offset > 0 else 90.0  # offset > 0 is the image's right: abs -90
        elif m.father == root and m.fixation <= half:
            out[name] = 180.0
        else:
            out[name] = 0.0
    return out


def stature(body: BodyModel) -> float:
    """The actor's standing height in the model's pixels: the model's own figure, else its T-pose's height."""
    if body.stature is not None:
        return body.stature
    ys = [y for s in forward_kinematics(body, t_pose(body)).values() for y in (s.joint[1], s.end[1])]
    return max(ys) - min(ys)


@dataclass
class Rig:
    joints: list[RigJoint]
    metres_per_px: float
    hip_height: float  # metres from the floor (the soles at rest) up to the hips
    body: BodyModel
    rest_abs: dict[str, float]  # each member's absolute direction in the T-pose
    carrier: dict[str, int] = field(init=False)  # member -> the joint at the member's joint, turning with it
    rest_dir: dict[str, np.ndarray] = field(init=False)  # each member's T-pose direction, world (Y up)

    def __post_init__(self) -> None:
        self.carrier = {}
        for i, j in enumerate(self.joints):
            if j.member is not None:
                self.carrier.setdefault(j.member, i)
        self.rest_dir = {n: rest_direction(a) for n, a in self.rest_abs.items()}
        self._rest_at = self.rest_positions()[0]

    @classmethod
    def build(cls, body: BodyModel, naming: str = "members", height: float | None = None) -> Rig:
        """`height`: the actor's height in metres (None: units stay the model's pixels)."""
        if naming not in NAMINGS:
            raise RigError(f"unknown skeleton naming {naming!r} (use {' or '.join(NAMINGS)})")
        tall = stature(body)
        scale = 1.0 if height is None else height / tall
        fk = forward_kinematics(body, t_pose(body))
        top = min(min(s.joint[1], s.end[1]) for s in fk.values())
        builder = _Builder(fk, scale, tall)
        if naming == "members":
            builder.members(body)
        else:
            builder.mixamo(body)
        return cls(_depth_first(builder.joints), scale, (tall - (fk[body.root].joint[1] - top)) * scale, body,
                   {n: s.abs_deg for n, s in fk.items()})

    def owner(self, index: int) -> str:
        """The member joint `index` turns with: its own, or for a joint rigid with its parent, its parent's."""
        while self.joints[index].member is None and self.joints[index].parent >= 0:
            index = self.joints[index].parent
        return self.joints[index].member or self.body.root

    def length_scales(self, lengths: Mapping[str, float]) -> dict[str, float]:
        """Each member's `lengths` (rig units) over its modelled length here; a member not named (or not
        positive) at the named ones' median: an actor with longer bones has a bigger head too."""
        model = {name: m.length * self.metres_per_px for name, m in self.body.members.items()}
        ratio = {n: lengths[n] / model[n] for n in model if n in lengths and model[n] > 0 and lengths[n] > 0}
        typical = float(np.median(list(ratio.values()))) if ratio else 1.0
        return {n: ratio.get(n, typical) for n in model}

    def stretch(self, member: str, scale: float) -> np.ndarray:
        """(3, 3): lengthen by `scale` along `member`'s rest direction, nothing across it (its width, where
        its children sit beside it: the shoulders, the hips, are not measured)."""
        r = self.rest_dir[member]
        return np.eye(3) + (scale - 1.0) * np.outer(r, r)

    def with_lengths(self, lengths: Mapping[str, float], attach: Mapping[str, np.ndarray] | None = None) -> Rig:
        """This rig with the actor's own bone lengths (rig units; `length_scales` for members not named): every
        offset from a joint (its children's joints, its End Site) stretched along its member's rest direction
        by that member's scale (`stretch`), so every bone keeps its rest direction and each member its width;
        `attach` (`Attachments.offsets`) puts the root's children's joints (shoulders, hips) where the actor's
        are. The hips' height follows the legs (the soles stay on the floor)."""
        if not any(n in lengths for n in self.body.members) and not attach:
            return self
        scale = self.length_scales(lengths)
        by = {n: self.stretch(n, scale[n]) for n in scale}
        joints = [replace(j, offset=by[self.owner(j.parent)] @ j.offset if j.parent >= 0 else j.offset,
                          end=None if j.end is None else by[self.owner(k)] @ j.end)
                  for k, j in enumerate(self.joints)]
        if attach:
            pos = Rig(joints, self.metres_per_px, self.hip_height, self.body, self.rest_abs).rest_positions()[0]
            root = pos[self.carrier[self.body.root]]
            for name, at in attach.items():
                k = self.carrier[name]
                joints[k] = replace(joints[k], offset=joints[k].offset + (np.asarray(at) - (pos[k] - root)))
        rig = Rig(joints, self.metres_per_px, self.hip_height, self.body, self.rest_abs)
        low = np.nanmin(np.concatenate(self.rest_positions())[:, 1])
        rig.hip_height = self.hip_height + float(low - np.nanmin(np.concatenate(rig.rest_positions())[:, 1]))
        return rig

    def rest_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions at rest (hips at the origin) of every joint and of every End Site (NaN if none)."""
        pos = np.zeros((len(self.joints), 3))
        ends = np.full((len(self.joints), 3), np.nan)
        for i, j in enumerate(self.joints):
            pos[i] = j.offset + (pos[j.parent] if j.parent >= 0 else 0.0)
            if j.end is not None:
                ends[i] = pos[i] + j.end
        return pos, ends

    def world_2d(self, rel: Mapping[str, float | None]) -> dict[str, np.ndarray]:
        """Each member's world rotation from the T-pose: a turn about Z to its solved direction (a member never
        seen keeps the model's rest angle to its father)."""
        absolute: dict[str, float] = {}
        world: dict[str, np.ndarray] = {}
        for name in self.body.order:
            m = self.body.members[name]
            r = rel.get(name)
            absolute[name] = (m.angle if r is None else r) + (absolute[m.father] if m.father else 0.0)
            world[name] = rot_z(absolute[name] - self.rest_abs[name])
        return world

    def world_3d(self, directions: Mapping[str, Sequence[float] | None],
                 joints: Mapping[str, Sequence[float] | None] | None = None, last: np.ndarray | None = None
                 ) -> dict[str, np.ndarray]:
        """Each member's world rotation from the T-pose to its unit `direction` (world frame; None: never seen,
        rigid with its father). `joints` (world points of the members' joints, any missing) fix the root's
        twist; without them it keeps `last`'s (the root's world rotation the frame before), else none."""
        world: dict[str, np.ndarray] = {}
        for name in self.body.order:
            m = self.body.members[name]
            raw = directions.get(name)
            d = None if raw is None else np.asarray(raw, np.float64)
            size = np.linalg.norm(d) if d is not None and np.isfinite(d).all() else 0.0
            base = world[m.father] if m.father else (np.eye(3) if last is None else last)
            if d is None or not size > 1e-9:
                world[name] = base
                continue
            d = d / size
            w = swing(base @ self.rest_dir[name], d) @ base
            if not m.father and joints:
                w = about(d, self._twist(name, w, d, joints)) @ w
            world[name] = w
        return world

    def _twist(self, root: str, w: np.ndarray, d: np.ndarray, joints: Mapping[str, Sequence[float] | None]
               ) -> float:
        """The turn about `d` that best takes the root's children's rest joints (carried by `w`) to where they
        were solved, seen across `d` (a 2-D Procrustes fit: each child weighs by how far off the axis it is)."""
        hips = joints.get(root)
        if hips is None:
            return 0.0
        rest_root = self._rest_at[self.carrier[root]]
        num = den = 0.0
        for name, m in self.body.members.items():
            at = joints.get(name)
            if m.father != root or at is None or name not in self.carrier:
                continue
            q = w @ (self._rest_at[self.carrier[name]] - rest_root)
            p = np.asarray(at, np.float64) - np.asarray(hips, np.float64)
            q, p = q - d * np.dot(q, d), p - d * np.dot(p, d)
            num += float(np.dot(d, cross(q, p)))
            den += float(np.dot(q, p))
        return math.atan2(num, den) if math.hypot(num, den) > 1e-12 else 0.0

    def joint_world(self, world: Mapping[str, np.ndarray]) -> np.ndarray:
        """(joints, 3, 3): each joint's world rotation, a member's joint its member's, any other its parent's."""
        out = np.zeros((len(self.joints), 3, 3))
        for i, j in enumerate(self.joints):
            out[i] = world[j.member] if j.member is not None else (out[j.parent] if j.parent >= 0 else np.eye(3))
        return out

    def local_rotations(self, world: Mapping[str, np.ndarray]) -> np.ndarray:
        """(joints, 3, 3): each joint's rotation relative to its parent (a BVH frame's, a glTF node's)."""
        w = self.joint_world(world)
        parents = np.array([j.parent for j in self.joints])
        above = np.where((parents >= 0)[:, None, None], w[np.maximum(parents, 0)], np.eye(3))
        return np.einsum("jki,jkl->jil", above, w)

    def positions(self, root: Sequence[float], world: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """World positions of every joint and End Site (NaN if none) with the root joint at `root`."""
        w = self.joint_world(world)
        pos = np.zeros((len(self.joints), 3))
        ends = np.full((len(self.joints), 3), np.nan)
        for i, j in enumerate(self.joints):
            pos[i] = np.asarray(root, np.float64) if j.parent < 0 else pos[j.parent] + w[j.parent] @ j.offset
            if j.end is not None:
                ends[i] = pos[i] + w[i] @ j.end
        return pos, ends

    def rotations(self, rel: dict[str, float | None]) -> np.ndarray:
        """2-D: each joint's rotation about Z relative to its parent (degrees, (-180, 180]): a member's joint
        turns it from the T-pose to its solved direction; a member never seen keeps the model's rest angle."""
        local = self.local_rotations(self.world_2d(rel))
        return np.array([wrap(math.degrees(math.atan2(m[1, 0], m[0, 0]))) for m in local])

    def root_position(self, root: tuple[float, float], origin: tuple[float, float], lift: float
                      ) -> tuple[float, float, float]:
        """The hips in rig units: X right, Y up from image pixels (y down), `origin` mapped to (0, lift, 0)."""
        return ((root[0] - origin[0]) * self.metres_per_px, lift + (origin[1] - root[1]) * self.metres_per_px, 0.0)


def _depth_first(joints: list[RigJoint]) -> list[RigJoint]:
    """The joints in a BVH hierarchy's order (each joint's subtree before its next sibling), parents re-indexed:
    a BVH frame's channels come in that order."""
    order: list[int] = []

    def walk(i: int) -> None:
        order.append(i)
        for k, j in enumerate(joints):
            if j.parent == i:
                walk(k)

    walk(next(i for i, j in enumerate(joints) if j.parent < 0))
    new = {old: n for n, old in enumerate(order)}
    return [replace(joints[old], parent=new.get(joints[old].parent, -1)) for old in order]


class _Builder:
    """Joints placed at points of the T-pose (image pixels, y down), turned into metre offsets (Y up)."""

    def __init__(self, fk: dict, scale: float, stature_px: float) -> None:
        self.fk, self.scale, self.stature_px = fk, scale, stature_px
        self.joints: list[RigJoint] = []
        self.at: dict[str, np.ndarray] = {}

    def metres(self, px: np.ndarray) -> np.ndarray:
        return np.array([px[0], -px[1], px[2]]) * self.scale

    def add(self, name: str, parent: str | None, point: np.ndarray, member: str | None,
            end: np.ndarray | None = None) -> None:
        point = np.append(point, 0.0) if len(point) == 2 else point
        offset = self.metres(point - self.at[parent]) if parent else np.zeros(3)
        index = next(i for i, j in enumerate(self.joints) if j.name == parent) if parent else -1
        self.joints.append(RigJoint(name, index, offset, member, None if end is None else self.metres(end)))
        self.at[name] = point

    def point(self, member: str, share: float = 0.0) -> np.ndarray:
        """A point of a member: `share` of the way from its joint to its end."""
        s = self.fk[member]
        return np.array(s.joint) + share * (np.array(s.end) - np.array(s.joint))

    def members(self, body: BodyModel) -> None:
        for name in body.order:
            s = self.fk[name]
            leaf = not body.children(name)
            self.add(name, body.members[name].father, self.point(name), name,
                     np.append(np.array(s.end) - np.array(s.joint), 0.0) if leaf else None)

    def mixamo(self, body: BodyModel) -> None:
        root = body.root
        known = {root, "head"} | {f"{part}_{side}" for _, side in SIDES
                                  for part in ("upper_arm", "forearm", "thigh", "shin")}
        unknown = sorted(set(body.members) - known)
        if unknown:
            raise RigError(f"skeleton:=mixamo places {', '.join(sorted(known))}; body {body.name!r} also has "
                           f"{', '.join(unknown)} (use skeleton:=members)")
        self.add("Hips", None, self.point(root), root)
        parent = "Hips"
        for name, share in SPINE:
            self.add(name, parent, self.point(root, share), None)
            parent = name
        head = "head" if "head" in body.members else None
        self.add("Neck", "Spine2", self.point(head) if head else self.point(root, 1.0), head)
        tip = self.point(head, 1.0) if head else self.point(root, 1.15)
        self.add("Head", "Neck", self.point(head, 0.3) if head else self.point(root, 1.0), None,
                 np.append(tip - (self.point(head, 0.3) if head else self.point(root, 1.0)), 0.0))
        for side, ours in SIDES:
            arm, fore = f"upper_arm_{ours}", f"forearm_{ours}"
            if arm in body.members:
                shoulder = self.point(arm)
                spine = self.point(root, body.members[arm].fixation / body.members[root].length)
                self.add(f"{side}Shoulder", "Spine2", spine + 0.25 * (shoulder - spine), None)
                self.add(f"{side}Arm", f"{side}Shoulder", shoulder, arm)
                last = arm
                if fore in body.members:
                    self.add(f"{side}ForeArm", f"{side}Arm", self.point(fore), fore)
                    last = fore
                hand = self.point(last, 1.0)
                self.add(f"{side}Hand", f"{side}ForeArm" if last == fore else f"{side}Arm", hand, None,
                         np.append(0.15 * (hand - self.point(last)), 0.0))
            thigh, shin = f"thigh_{ours}", f"shin_{ours}"
            if thigh in body.members:
                self.add(f"{side}UpLeg", "Hips", self.point(thigh), thigh)
                last = thigh
                if shin in body.members:
                    self.add(f"{side}Leg", f"{side}UpLeg", self.point(shin), shin)
                    last = shin
                foot = np.append(self.point(last, 1.0), 0.0)
                self.add(f"{side}Foot", f"{side}Leg" if last == shin else f"{side}UpLeg", foot, None)
                self.add(f"{side}ToeBase", f"{side}Foot", foot + np.array([0.0, 0.0, FOOT[0] * self.stature_px]), None,
                         np.array([0.0, 0.0, FOOT[1] * self.stature_px]))


class Attachments:
    """Where the actor's shoulders and hips are: each of the root's children's joints (a solved 3-D frame's)
    relative to the root's joint, in the root's rest frame (its world rotation, twist included, undone); the
    component-wise median of the first `frames` frames that saw it and the root with conf >= `min_conf`. The
    3-D solver hangs an upper arm or a thigh at its own fabric, so its joint says where the actor's shoulder
    or hip is; the body model only guesses the widths."""

    def __init__(self, rig: Rig, frames: int = 60, min_conf: float = 0.5) -> None:
        self.root = rig.body.root
        self.kids = [n for n, m in rig.body.members.items()
                     if m.father == self.root and m.colour and n in rig.carrier]  # hung at their own fabric
        self.frames, self.min_conf = frames, min_conf
        self.seen: dict[str, list[np.ndarray]] = {n: [] for n in self.kids}

    def update(self, root_world: np.ndarray, joints: Mapping[str, Sequence[float] | None],
               conf: Mapping[str, float]) -> None:
        hips = joints.get(self.root)
        if hips is None or conf.get(self.root, 0.0) < self.min_conf:
            return
        for name in self.kids:
            at = joints.get(name)
            if at is not None and conf.get(name, 0.0) >= self.min_conf and len(self.seen[name]) < self.frames:
                self.seen[name].append(root_world.T @ (np.asarray(at, np.float64) - np.asarray(hips, np.float64)))

    def offsets(self) -> dict[str, np.ndarray]:
        return {n: np.median(np.array(s), axis=0) for n, s in self.seen.items() if s}

    @property
    def learned(self) -> bool:
        return all(len(s) >= self.frames for s in self.seen.values())


class Take3d:
    """A 3-D take on a rig, frame by frame: the root's last world rotation carries its twist over frames whose
    joints cannot fix it, and the last hips position a frame without one (at first: the rig standing on the
    world's origin)."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.last: np.ndarray | None = None
        self.root = np.array([0.0, rig.hip_height, 0.0])

    def frame(self, root: Sequence[float] | None, directions: Mapping[str, Sequence[float] | None],
              joints: Mapping[str, Sequence[float] | None] | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(the hips' world position, each member's world rotation) of one solved frame."""
        if root is not None and np.isfinite(root).all():
            self.root = np.asarray(root, np.float64)
        world = self.rig.world_3d(directions, joints, self.last)
        self.last = world[self.rig.body.root]
        return self.root.copy(), world
