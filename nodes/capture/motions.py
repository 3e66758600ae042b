"""Motions for the fake camera: time -> absolute member angles and root position.

Scripted motions are written as absolute angles (what a viewer sees), mild
enough that the body stays in a VGA frame. `motion:=FILE.bvh` plays a BVH
file instead (body.bvh does the forward kinematics and the projection).
`motion:=mocap:NAME[@YAW]` plays real 3-D motion capture through a pinhole
camera (body.mocap): a DeepMimic clip by name (`mocap:walk@30`), a DeepMimic
`.txt`, or `mocap:FILE.bvh@YAW` / `FILE.bvh@YAW`; YAW in degrees turns the
actor to its own left. Such a clip plays once, with real proportions,
foreshortening, depth and members leaving the frame (Pose.visible). With a
`view` (a calibrated camera of a rig, `cameras.Camera`), the clip stands in the
rig's world instead (body.mocap.in_rig_world) and is filmed by that camera, lens
and all, so each camera of a rig films the same actor; its 3-D truth is `world`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from body import mocap
from body.bvh import BvhError, bvh_member_angles, read_bvh
from body.model import BodyModel, Segment, forward_kinematics

if TYPE_CHECKING:
    from cameras import Camera

TAU = 2 * math.pi


@dataclass
class Pose:
    abs_deg: dict[str, float]
    root: tuple[float, float]
    turn: float = 0.0  # sideways turn in degrees: widths shrink by cos(turn)
    length_factor: dict[str, float] = field(default_factory=dict)
    # a 3-D motion (real motion capture, projected by a camera) gives its members' image segments directly,
    # in 640x480 body-model pixels; the renderer scales them to its frame and draws far members first
    segments: dict[str, Segment] | None = None
    depth: dict[str, float] = field(default_factory=dict)  # camera distance of each member's middle, metres
    visible: dict[str, float] = field(default_factory=dict)  # share of the member's true length on screen
    width_factor: dict[str, float] = field(default_factory=dict)  # apparent width vs the model's (turns, depth)
    frame_px: bool = False  # segments are in the frame's own pixels (a calibrated camera's), not 640x480's
    world: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] | None = None  # 3-D truth


def _s(t: float, hz: float, phase: float = 0.0) -> float:
    return math.sin(TAU * hz * t + phase)


def _rest(body: BodyModel) -> dict[str, float]:
    return {n: s.abs_deg for n, s in forward_kinematics(body, {}).items()}


def wave(t: float, rest: dict[str, float]) -> dict[str, float]:
    up = min(1.0, t / 1.0)
    return {
        "upper_arm_left": -160 + up * (70 + 8 * _s(t, 0.4)),
        "forearm_left": -160 + up * (130 + 35 * _s(t, 1.2)),
    }


def arms_up_down(t: float, rest: dict[str, float]) -> dict[str, float]:
    k = 0.5 - 0.5 * math.cos(TAU * 0.35 * t)  # 0 = down, 1 = up
    return {
        "upper_arm_left": -160 + 135 * k, "forearm_left": -168 + 148 * k,
        "upper_arm_right": 160 - 135 * k, "forearm_right": 168 - 148 * k,
    }


def jumping_jack(t: float, rest: dict[str, float]) -> dict[str, float]:
    k = 0.5 - 0.5 * math.cos(TAU * 0.6 * t)
    return {
        "upper_arm_left": -160 + 115 * k, "forearm_left": -168 + 130 * k,
        "upper_arm_right": 160 - 115 * k, "forearm_right": 168 - 130 * k,
        "thigh_left": -174 + 20 * k, "shin_left": -172 + 22 * k,
        "thigh_right": 174 - 20 * k, "shin_right": 172 - 22 * k,
    }


def walk(t: float, rest: dict[str, float]) -> dict[str, float]:
    a = _s(t, 0.8)
    return {
        "thigh_left": -174 + 16 * max(a, 0), "shin_left": -172 - 10 * max(a, 0),
        "thigh_right": 174 - 16 * max(-a, 0), "shin_right": 172 + 10 * max(-a, 0),
        "upper_arm_left": -160 - 8 * a, "forearm_left": -168 - 14 * a,
        "upper_arm_right": 160 - 8 * a, "forearm_right": 168 - 14 * a,
    }


def cross_arms(t: float, rest: dict[str, float]) -> dict[str, float]:
    k = 0.5 - 0.5 * math.cos(TAU * 0.3 * t)
    return {
        "upper_arm_left": -160 + 12 * k, "forearm_left": -168 - 98 * k,
        "upper_arm_right": 160 - 12 * k, "forearm_right": 168 + 98 * k,
    }


def squat(t: float, rest: dict[str, float]) -> dict[str, float]:
    k = 0.5 - 0.5 * math.cos(TAU * 0.35 * t)
    return {
        "thigh_left": -174 + 60 * k, "shin_left": -172 - 14 * k,
        "thigh_right": 174 - 60 * k, "shin_right": 172 + 14 * k,
        "upper_arm_left": -160 + 70 * k, "forearm_left": -168 + 80 * k,
        "upper_arm_right": 160 - 70 * k, "forearm_right": 168 - 80 * k,
    }


def turn(t: float, rest: dict[str, float]) -> dict[str, float]:
    return {"upper_arm_left": -150 + 10 * _s(t, 0.5), "upper_arm_right": 150 - 10 * _s(t, 0.5)}


SCRIPTED: dict[str, Callable[[float, dict[str, float]], dict[str, float]]] = {
    "wave": wave, "arms_up_down": arms_up_down, "jumping_jack": jumping_jack, "walk": walk,
    "cross_arms": cross_arms, "squat": squat, "turn": turn, "still": lambda t, r: {},
}


class Motion:
    """A motion for one body: `pose(t)` in seconds; `duration` in seconds (None = endless)."""

    def __init__(self, name: str, body: BodyModel, fps: float = 30.0, view: Camera | None = None) -> None:
        self.name = name
        self.body = body
        self.rest = _rest(body)
        self.bvh = None
        self.mocap: _Mocap3d | None = None
        if _is_mocap(name) or (view is not None and name.lower().endswith(".bvh")):
            self.mocap = _Mocap3d(name, body, fps, view)
            self.duration = self.mocap.duration
        elif view is not None:
            raise ValueError(f"motion {name!r} is drawn in 2-D and cannot be filmed by a rig's camera: use "
                             f"mocap:NAME[@YAW] (NAME one of {', '.join(mocap.clip_names()) or '(none installed)'}) "
                             "or a .bvh file")
        elif name.lower().endswith(".bvh"):
            try:
                self.bvh = bvh_member_angles(read_bvh(Path(name)), body)
            except (OSError, BvhError) as exc:
                raise ValueError(f"motion {name}: {exc}") from None
            self.duration: float | None = len(self.bvh.frames) * self.bvh.frame_time
        elif name in SCRIPTED:
            self.fn = SCRIPTED[name]
            self.duration = None
        else:
            raise ValueError(f"unknown motion {name!r} (built-in: {', '.join(SCRIPTED)}, mocap:NAME[@YAW] with NAME "
                             f"one of {', '.join(mocap.clip_names()) or '(pybullet_data not installed)'}, "
                             "a DeepMimic .txt or a .bvh file)")

    def pose(self, t: float) -> Pose:
        if self.mocap is not None:
            return self.mocap.pose(t)
        x0, y0 = self.body.position
        if self.bvh is not None:
            i = min(round(t / self.bvh.frame_time), len(self.bvh.frames) - 1)
            angles, root = self.bvh.frames[i]
            absd = {**self.rest, **{k: v for k, v in angles.items() if v is not None}}
            return Pose(absd, (x0 + root[0], y0 + root[1]))
        absd = {**self.rest, **{k: v for k, v in self.fn(t, self.rest).items() if k in self.rest}}
        root = (x0, y0)
        pose = Pose(absd, root)
        if self.name == "jumping_jack":
            pose.root = (x0, y0 - 12 * abs(_s(t, 0.6)))
        elif self.name == "squat":
            k = 0.5 - 0.5 * math.cos(TAU * 0.35 * t)
            pose.root = (x0, y0 + 32 * k)
        elif self.name == "walk":
            pose.root = (x0 + 4 * _s(t, 0.8), y0 - 3 * abs(_s(t, 0.8)))
        elif self.name == "turn":
            pose.turn = 70 * (0.5 - 0.5 * math.cos(TAU * 0.2 * t))
        return pose


def _split_yaw(name: str) -> tuple[str, float]:
    """`walk@30` -> ("walk", 30.0); a path with an @ that is not a number keeps it."""
    head, sep, tail = name.rpartition("@")
    if sep:
        try:
            return head, float(tail)
        except ValueError:
            pass
    return name, 0.0


def _is_mocap(name: str) -> bool:
    base = _split_yaw(name)[0].lower()
    return name.startswith("mocap:") or base.endswith(".txt") or (base.endswith(".bvh") and "@" in name)


class _Mocap3d:
    """A 3-D clip projected once at construction; `pose(t)` picks the frame (no wrap: it plays once)."""

    def __init__(self, name: str, body: BodyModel, fps: float, view: Camera | None = None) -> None:
        clip_name, yaw = _split_yaw(name.removeprefix("mocap:"))
        unknown = [m for m in body.members if m not in mocap.MEMBERS]
        if unknown:
            raise ValueError(f"motion {name}: the body's members {', '.join(unknown)} have no joints in motion "
                             f"capture (known: {', '.join(mocap.MEMBERS)})")
        try:
            if clip_name.lower().endswith(".bvh"):
                clip = mocap.read_bvh_mocap(Path(clip_name), body, fps)
            elif clip_name.lower().endswith(".txt") or "/" in clip_name:
                clip = mocap.read_deepmimic(Path(clip_name), fps)
            else:
                clip = mocap.read_deepmimic(mocap.clip_path(clip_name), fps, clip_name)
        except (OSError, BvhError) as exc:  # MocapError is a ValueError and names the clip already
            raise ValueError(f"motion {name}: {exc}") from None
        missing = [m for m in body.members if m not in clip.members]
        if missing:
            raise ValueError(f"motion {name}: the clip has no joints for {', '.join(missing)}")
        self.yaw = yaw
        if view is None:
            self.camera: mocap.Camera | mocap.RigView = mocap.frame_camera(clip, yaw)
            scale = 1.0
        else:
            clip = mocap.in_rig_world(clip, yaw)
            self.camera = mocap.RigView(view)
            scale = min(view.width / 640, view.height / 480)  # the renderer widens by it again
        self.clip = clip
        self.projection = proj = mocap.project(clip, self.camera)
        self.duration = clip.duration
        self.fps = fps
        idx = {m: proj.members.index(m) for m in proj.members if m in body.members}
        wf = proj.width_factor(mocap.reference_px_per_m(body, clip)) / scale
        self._frames: list[Pose] = []
        for f in range(clip.frames):
            j, e = proj.joint[f].tolist(), proj.end[f].tolist()
            segs = {m: Segment((j[i][0], j[i][1]), (e[i][0], e[i][1]),
                               float(proj.abs_deg[f, i]), float(proj.length[f, i]))
                    for m, i in idx.items()}
            root = proj.root[f].tolist()
            self._frames.append(Pose(
                {m: s.abs_deg for m, s in segs.items()}, (root[0], root[1]), 0.0, {}, segs,
                {m: float(proj.depth[f, i]) for m, i in idx.items()},
                {m: float(proj.visible[f, i]) for m, i in idx.items()},
                {m: float(wf[f, i]) for m, i in idx.items()}, view is not None,
                {m: (tuple(clip.members[m][f, 0].tolist()), tuple(clip.members[m][f, 1].tolist())) for m in idx}
                if view is not None else None))

    def pose(self, t: float) -> Pose:
        i = int(np.clip(round(t * self.fps), 0, len(self._frames) - 1))
        return self._frames[i]
