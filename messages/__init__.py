"""Message schemas and the wire codec (see schemas.py and codec.py)."""

from messages.codec import CodecError, Envelope, decode, encode, encode_eos
from messages.schemas import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    BodyPose,
    GroundTruth,
    Header,
    Image,
    InputStats,
    LabelImage,
    MarkerBox,
    MarkerSet,
    MemberPose,
    Message,
    NodeStats,
)

__all__ = [
    "MESSAGE_TYPES", "SCHEMA_VERSION", "BodyPose", "CodecError", "Envelope", "GroundTruth",
    "Header", "Image", "InputStats", "LabelImage", "MarkerBox", "MarkerSet", "MemberPose",
    "Message", "NodeStats", "decode", "encode", "encode_eos",
]
