"""Typed message schemas: the one place every topic's payload is defined.

Every message is a pydantic model with a `header`. numpy arrays are declared
with `array(dtype, ndim)` so the codec can send them as their own zero-copy
frames and the recorder can describe them in a JSON Schema.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, PlainValidator, WithJsonSchema

SCHEMA_VERSION = 1
# extra=forbid: a misspelt field is an error, not data loss; NaN and infinities keep their value on the wire
STRICT = ConfigDict(extra="forbid", ser_json_inf_nan="constants")


class ArraySpec:
    """Metadata marker for an ndarray field: which dtype and rank it must have."""

    def __init__(self, dtype: str, ndim: int) -> None:
        self.dtype = np.dtype(dtype)
        self.ndim = ndim

    def validate(self, value: Any) -> np.ndarray:
        if not isinstance(value, np.ndarray):
            raise ValueError(f"expected a numpy array, got {type(value).__name__}")
        if value.dtype != self.dtype or value.ndim != self.ndim:
            raise ValueError(
                f"expected a {self.ndim}-D {self.dtype} array, got {value.ndim}-D {value.dtype}"
            )
        return value


def array(dtype: str, ndim: int) -> Any:
    """An ndarray field type; in JSON Schema it is the codec's binary frame description."""
    spec = ArraySpec(dtype, ndim)
    return Annotated[
        np.ndarray,
        spec,
        PlainValidator(spec.validate),
        PlainSerializer(lambda a: None, when_used="json"),
        WithJsonSchema(
            {
                "type": "null",
                "description": (
                    f"binary frame: C-contiguous {spec.dtype.name} array of rank {ndim}; "
                    "dtype and shape are in the envelope's 'a' list"
                ),
                "x-dtype": spec.dtype.name,
                "x-ndim": ndim,
            }
        ),
    ]


class Message(BaseModel):
    """Base of every payload."""

    model_config = ConfigDict(**STRICT, arbitrary_types_allowed=True, frozen=False)
    version: ClassVar[int] = SCHEMA_VERSION
    header: Header

    @classmethod
    def array_fields(cls) -> tuple[str, ...]:
        cached = cls.__dict__.get("_array_fields_cache")
        if cached is None:
            cached = tuple(
                name
                for name, info in cls.model_fields.items()
                if any(isinstance(m, ArraySpec) for m in info.metadata)
            )
            cls._array_fields_cache = cached  # type: ignore[attr-defined]
        return cached


class Header(BaseModel):
    """Source time travels with every sample; nodes never read the wall clock for logic."""

    model_config = ConfigDict(**STRICT, frozen=True)
    seq: int = Field(ge=0)
    stamp_ns: int = Field(ge=0, description="source timestamp (capture time) in ns")
    frame_id: str = "camera"


Message.model_rebuild()


class Image(Message):
    """A camera frame, BGR like OpenCV (`/camera/image`)."""

    encoding: str = "bgr8"
    fps: float = Field(gt=0, default=30.0, description="source frame rate")
    data: array("uint8", 3)


class LabelImage(Message):
    """One byte per pixel: 0 = none, i = colours[i-1] (`/segment/labels`)."""

    colours: list[str]
    fps: float = Field(gt=0, default=30.0, description="source frame rate")
    data: array("uint8", 2)
    still: array("uint8", 2) = Field(default_factory=lambda: np.zeros((0, 0), np.uint8), description=(
        "half resolution, 255 where the room's own colour shows, unchanged for seconds (a sofa, a mug: not "
        "a fabric); empty when not learned"))


class MarkerBox(BaseModel):
    model_config = STRICT
    colour: str
    rank: int = Field(ge=0, description="0 = biggest component of this colour")
    area: int = Field(gt=0, description="pixels")
    centroid: tuple[float, float]
    center: tuple[float, float] = Field(description="oriented box centre (x, y), pixels")
    size: tuple[float, float] = Field(description="oriented box (width, height) as minAreaRect")
    angle_deg: float = Field(description="minAreaRect angle")
    axis: tuple[float, float] = Field(description="unit principal axis (dx, dy), image coords")
    length: float = Field(ge=0, description="extent along the principal axis, pixels")
    width: float = Field(ge=0, description="extent across the principal axis, pixels")
    static: float = Field(0.0, ge=0.0, le=1.0, description=(
        "share of its pixels that have shown this colour for seconds: the room's own things do, fabric moves"))


class MarkerSet(Message):
    """Kept components per colour with oriented boxes (`/markers`)."""

    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fps: float = Field(gt=0, default=30.0, description="source frame rate")
    boxes: list[MarkerBox]


class MemberPose(BaseModel):
    model_config = STRICT
    name: str
    abs_deg: float | None = Field(description="DESIGN.md convention; None = never seen")
    rel_deg: float | None
    conf: float = Field(ge=0.0, le=1.0)
    joint: tuple[float, float] | None = None
    end: tuple[float, float] | None = None
    fabric: tuple[tuple[float, float], tuple[float, float]] | None = Field(None, description=(
        "the member's fabric as seen this frame: its box's axis, from the joint's side to the free end's, pixels "
        "(None = not seen); what a 3-D solver triangulates, unlike joint/end, which the chain places"))


def centre_key(x: float, y: float) -> tuple[float, float]:
    """A box's centre, or a fabric's midpoint, as a key: a pose's `MemberPose.fabric` is read along its box, its
    midpoint that box's centre, so a consumer of both finds the box a fabric came from by it (to 0.01 px)."""
    return round(x, 2), round(y, 2)


class BodyPose(Message):
    """Solved 2-D skeleton (`/body/pose`)."""

    root: tuple[float, float] = Field(description="hips position, pixels")
    members: list[MemberPose]


class GroundTruth(BodyPose):
    """Exact pose the fake camera drew (`/camera/truth`), same seq as its frame."""

    occluded: list[str] = Field(default_factory=list)
    visible: dict[str, float] = Field(default_factory=dict, description=(
        "share of each member's true length seen on screen (foreshortening, frame edges); absent = 1"))


Vec3 = tuple[float, float, float]


class MemberPose3d(BaseModel):
    model_config = STRICT
    name: str
    direction: Vec3 | None = Field(description="unit vector from the joint to the free end, world frame "
                                   "(DESIGN.md); None = never seen")
    conf: float = Field(ge=0.0, le=1.0)
    joint: Vec3 | None = None
    end: Vec3 | None = None
    views: int = Field(0, ge=0, description="views whose sightings of it agree this frame")


class BodyPose3d(Message):
    """Solved 3-D skeleton (`/body/pose3d`): header = the first camera's frame of the set."""

    root: Vec3 | None = Field(description="hips position, metres, world frame")
    members: list[MemberPose3d]
    stamps_ns: dict[str, int] = Field(default_factory=dict, description="each camera's source stamp in the set")


class GroundTruth3d(BodyPose3d):
    """The 3-D pose the fake rig drew (`/camera/truth3d`), same seq as its frame."""


class InputStats(BaseModel):
    model_config = STRICT
    received: int = 0
    dropped: int = 0
    rejected: int = 0
    lost: int = 0  # lossless inputs: missing from the sequence (lost upstream: a stage restarted)


class NodeStats(Message):
    """Periodic and final health of one node (`/stats`)."""

    node: str
    final: bool = False
    inputs: dict[str, InputStats] = Field(default_factory=dict)
    published: dict[str, int] = Field(default_factory=dict)
    handled: int = 0
    rate_hz: float = 0.0
    latency_ms_p50: float | None = None
    latency_ms_p99: float | None = None
    cpu_ms_per_msg: float | None = None
    rss_mb: float = 0.0  # peak resident size, shared pages counted in full
    pss_mb: float = 0.0  # resident size now, shared pages split among the processes using them
    extra: dict[str, float | int | str] = Field(default_factory=dict)


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.__name__: cls
    for cls in (Image, LabelImage, MarkerSet, BodyPose, GroundTruth, BodyPose3d, GroundTruth3d, NodeStats)
}
