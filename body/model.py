"""The body model: the seed's Member tree, its YAML files and forward kinematics.

One home for capture (draws it), skeleton (solves it) and render (poses it).
A member hangs off its father at `fixation` (0 = the father's base, its length
= its end) and `offset` pixels sideways (positive = to the image's right when
the father points up; the seed had no offset, so shoulders sat on the spine).
Angles follow DESIGN.md: degrees, 0 = up, positive counter-clockwise in the
image, `abs = degrees(atan2(-dx, -dy))` with y down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from graph.yamlfile import find_builtin_or_file, load_model

BODY_DIR = Path(__file__).resolve().parent
COLOURS = ("blue", "red", "pink", "yellow", "green")
MARKER_SPAN = (0.14, 0.86)  # a marker's fabric covers this part of its member's length (README's layout)
MARKER_WIDTH = 0.92  # ... and this share of its width
# how each marker colour is drawn where a person looks (overlay.mp4, Foxglove's views): vivid, told apart at a glance
DISPLAY_BGR = {"blue": (255, 200, 0), "red": (0, 0, 255), "pink": (180, 60, 255), "yellow": (0, 230, 255),
               "green": (0, 255, 0)}


class BodyError(ValueError):
    """An invalid body file: the message names the file and the member."""


class Member(BaseModel):
    model_config = ConfigDict(extra="forbid")
    father: str | None = None
    length: float = Field(gt=0)
    width: float = Field(gt=0, default=20.0)
    fixation: float = Field(ge=0, default=0.0)
    offset: float = 0.0
    angle: float = Field(0.0, description="rest angle relative to the father, degrees")
    colour: Literal["blue", "red", "pink", "yellow", "green"] | None = None
    mesh: str | None = None


class BodyModel(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    position: tuple[float, float] = Field(description="rest root (hips) position in a 640x480 frame")
    stature: float | None = Field(None, gt=0, description="the actor's standing height in these pixels (default: "
                                  "the T-pose's height; a model without legs must say)")
    members: dict[str, Member]

    @model_validator(mode="after")
    def _check_tree(self) -> BodyModel:
        roots = [n for n, m in self.members.items() if m.father is None]
        if len(roots) != 1:
            raise ValueError(f"a body has exactly one root member (no father), found {roots or 'none'}")
        for name, m in self.members.items():
            if m.father is not None and m.father not in self.members:
                raise ValueError(f"member {name!r}: unknown father {m.father!r}")
            seen = {name}
            f = m.father
            while f is not None:
                if f in seen:
                    raise ValueError(f"member {name!r}: father chain has a cycle through {f!r}")
                seen.add(f)
                f = self.members[f].father
            if m.father is not None and m.fixation > self.members[m.father].length + 1e-9:
                raise ValueError(
                    f"member {name!r}: fixation {m.fixation} is beyond its father's length "
                    f"{self.members[m.father].length}"
                )
        return self

    @property
    def root(self) -> str:
        return next(n for n, m in self.members.items() if m.father is None)

    @property
    def order(self) -> list[str]:
        """Members with every father before its children (file order otherwise)."""
        done: list[str] = []
        pending = list(self.members)
        while pending:
            for n in list(pending):
                f = self.members[n].father
                if f is None or f in done:
                    done.append(n)
                    pending.remove(n)
        return done

    def children(self, name: str) -> list[str]:
        return [n for n, m in self.members.items() if m.father == name]

    def rest_angles(self) -> dict[str, float]:
        return {n: m.angle for n, m in self.members.items()}

    def marker_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for m in self.members.values():
            if m.colour:
                counts[m.colour] = counts.get(m.colour, 0) + 1
        return counts


def load_body(name_or_path: str | Path) -> BodyModel:
    """A built-in body (`full_body`, `upper_body`) or a YAML file."""
    return load_model(find_builtin_or_file(name_or_path, BODY_DIR, "body", BodyError), BodyModel, BodyError)


# -- geometry ---------------------------------------------------------------------
def direction(abs_deg: float) -> tuple[float, float]:
    a = math.radians(abs_deg)
    return -math.sin(a), -math.cos(a)


def abs_angle(dx: float, dy: float) -> float:
    a = math.degrees(math.atan2(-dx, -dy))
    return 180.0 if a == -180.0 else a


def wrap(deg: float) -> float:
    """Into (-180, 180]."""
    d = math.fmod(deg, 360.0)
    if d <= -180.0:
        d += 360.0
    elif d > 180.0:
        d -= 360.0
    return d


def wrap_array(deg: np.ndarray) -> np.ndarray:
    """`wrap` for arrays, into [-180, 180) (the two differ only at exactly 180)."""
    return (np.asarray(deg, np.float64) + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class Segment:
    joint: tuple[float, float]
    end: tuple[float, float]
    abs_deg: float
    length: float


def forward_kinematics(
    body: BodyModel,
    rel: dict[str, float],
    root: tuple[float, float] | None = None,
    scale: float = 1.0,
    length_factor: dict[str, float] | None = None,
) -> dict[str, Segment]:
    """Joint and end of every member from relative angles (missing = rest angle)."""
    root = root or body.position
    out: dict[str, Segment] = {}
    for name in body.order:
        m = body.members[name]
        r = rel.get(name, m.angle)
        if m.father is None:
            a = wrap(r)
            joint = root
        else:
            f = out[m.father]
            a = wrap(f.abs_deg + r)
            fdx, fdy = direction(f.abs_deg)
            t = m.fixation / body.members[m.father].length * f.length
            # perpendicular to the father, to the image's right when the father points up
            px, py = -fdy, fdx
            joint = (f.joint[0] + fdx * t + px * m.offset * scale, f.joint[1] + fdy * t + py * m.offset * scale)
        dx, dy = direction(a)
        length = m.length * scale * (length_factor or {}).get(name, 1.0)
        out[name] = Segment(joint, (joint[0] + dx * length, joint[1] + dy * length), a, length)
    return out


def relative_from_absolute(body: BodyModel, abs_deg: dict[str, float | None]) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for name, m in body.members.items():
        a = abs_deg.get(name)
        if a is None:
            out[name] = None
        elif m.father is None:
            out[name] = a
        else:
            fa = abs_deg.get(m.father)
            out[name] = None if fa is None else wrap(a - fa)
    return out
