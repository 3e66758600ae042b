"""Message schemas and the wire codec (see schemas.py and codec.py)."""

from messages.codec import CodecError, Envelope, decode, encode, encode_eos, is_eos
from messages.schemas import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    BodyPose,
    BodyPose3d,
    GroundTruth,
    GroundTruth3d,
    Header,
    Image,
    InputStats,
    LabelImage,
    MarkerBox,
    MarkerSet,
    MemberPose,
    MemberPose3d,
    Message,
    NodeStats,
    centre_key,
)

__all__ = [
    "MESSAGE_TYPES", "SCHEMA_VERSION", "BodyPose", "BodyPose3d", "CodecError", "Envelope", "GroundTruth",
    "GroundTruth3d",
    "Header", "Image", "InputStats", "LabelImage", "MarkerBox", "MarkerSet", "MemberPose", "MemberPose3d",
    "Message", "NodeStats", "centre_key", "decode", "encode", "encode_eos", "is_eos",
]
