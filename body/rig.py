"""The rig motion.bvh and motion.glb carry: a joint tree in metres, a T-pose at rest, our names or Mixamo's.

Animators' tools expect three things of a motion file that our body model does
not give: real units, a rest pose they know (the T-pose: arms out sideways, legs
straight down) and joint names they recognise. A `Rig` is that tree, built once
from the body model; per frame it turns the solved relative angles into each
joint's rotation about Z (the image plane: X right, Y up, Z towards the camera)
and the hips' image position into metres.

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

from dataclasses import dataclass, replace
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

    def rest_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions at rest (hips at the origin) of every joint and of every End Site (NaN if none)."""
        pos = np.zeros((len(self.joints), 3))
        ends = np.full((len(self.joints), 3), np.nan)
        for i, j in enumerate(self.joints):
            pos[i] = j.offset + (pos[j.parent] if j.parent >= 0 else 0.0)
            if j.end is not None:
                ends[i] = pos[i] + j.end
        return pos, ends

    def rotations(self, rel: dict[str, float | None]) -> np.ndarray:
        """Each joint's rotation about Z relative to its parent (degrees, (-180, 180]): a member's joint
        turns it from the T-pose to its solved direction; a member never seen keeps the model's rest angle."""
        absolute: dict[str, float] = {}
        turn: dict[str, float] = {}  # a member's world turn away from its T-pose direction
        for name in self.body.order:
            m = self.body.members[name]
            r = rel.get(name)
            absolute[name] = (m.angle if r is None else r) + (absolute[m.father] if m.father else 0.0)
            turn[name] = absolute[name] - self.rest_abs[name]
        world = np.zeros(len(self.joints))
        local = np.zeros(len(self.joints))
        for i, j in enumerate(self.joints):
            above = world[j.parent] if j.parent >= 0 else 0.0
            world[i] = turn[j.member] if j.member is not None else above
            local[i] = wrap(world[i] - above)
        return local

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
