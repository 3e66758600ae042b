"""Wire codec: one multipart message per sample, `[topic, envelope JSON, *array buffers]`.

The envelope carries the type name and schema version (checked on receive),
the message's scalar fields, and for each array its field, dtype and shape.
Array buffers go out as their own frames straight from numpy memory, and come
back as numpy views over the received frames: no copy, no base64.

`origin_ns` is transport metadata, not message content: the wall-clock time
the source published the sample, carried along the graph so every node can
measure latency without putting non-deterministic data into its outputs.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pydantic_core
from pydantic import ValidationError

from messages.schemas import MESSAGE_TYPES, Message

MAX_MESSAGE_BYTES = 64 * 1024 * 1024
EOS_MARK = "eos"


class CodecError(ValueError):
    """A message that cannot be decoded; the reason is safe to log and count."""


@dataclass(slots=True)
class Envelope:
    topic: str
    message: Message | None  # None for end of stream
    origin_ns: int
    live: bool

    @property
    def eos(self) -> bool:
        return self.message is None


def encode(topic: str, msg: Message, origin_ns: int = 0, live: bool = False) -> list[Any]:
    arrays = msg.array_fields()
    buffers: list[Any] = []
    spec = []
    for name in arrays:
        a = np.ascontiguousarray(getattr(msg, name))
        spec.append([name, a.dtype.str, list(a.shape)])
        buffers.append(memoryview(a).cast("B") if a.size else b"")
    # the fields through pydantic's own JSON writer: 7x quicker than json.dumps of model_dump (floats)
    fields = msg.model_dump_json(exclude=set(arrays)) if arrays else msg.model_dump_json()
    live_mark = '"l":1,' if live else ""
    env = (f'{{"t":"{type(msg).__name__}","v":{msg.version},"o":{int(origin_ns)},{live_mark}'
           f'"a":{json.dumps(spec, separators=(",", ":"))},"m":{fields}}}')
    return [topic.encode(), env.encode(), *buffers]


def encode_eos(topic: str) -> list[bytes]:
    return [topic.encode(), json.dumps({EOS_MARK: 1}).encode()]


def pack(frames: list[Any]) -> bytes:
    """Several frames as one buffer (a log record holds one message as one buffer)."""
    sizes = [len(_buffer(f)) for f in frames]
    head = np.array([len(frames), *sizes], "<u8").tobytes()
    return b"".join([head, *(_buffer(f) for f in frames)])


def unpack(frame: Any) -> list[memoryview]:
    buf = _buffer(frame)
    if len(buf) < 8:
        raise CodecError("packed message shorter than its header")
    n = int(np.frombuffer(buf[:8], "<u8")[0])
    if n < 1 or n > 64 or len(buf) < 8 * (n + 1):
        raise CodecError("packed message has a bad frame count")
    sizes = np.frombuffer(buf[8 : 8 * (n + 1)], "<u8").tolist()
    if 8 * (n + 1) + sum(sizes) != len(buf):
        raise CodecError("packed message sizes do not add up")
    out, pos = [], 8 * (n + 1)
    for size in sizes:
        out.append(buf[pos : pos + size])
        pos += size
    return out


def _buffer(frame: Any) -> memoryview:
    return frame.buffer if hasattr(frame, "buffer") else memoryview(frame)


def decode(frames: list[Any], expected: type[Message] | None = None) -> Envelope:
    """Decode a received multipart message; raise CodecError with a reason on any defect."""
    if len(frames) < 2:
        raise CodecError(f"expected at least 2 frames, got {len(frames)}")
    size = sum(len(_buffer(f)) for f in frames)
    if size > MAX_MESSAGE_BYTES:
        raise CodecError(f"message of {size} bytes exceeds the {MAX_MESSAGE_BYTES} byte limit")
    try:
        topic = bytes(_buffer(frames[0])).decode()
        env = pydantic_core.from_json(bytes(_buffer(frames[1])))  # twice as quick as json.loads on floats
    except ValueError as exc:
        raise CodecError(f"unreadable envelope: {exc}") from None
    if not isinstance(env, dict):
        raise CodecError("envelope is not a JSON object")
    if env.get(EOS_MARK):
        return Envelope(topic, None, 0, False)
    type_name = env.get("t")
    cls = MESSAGE_TYPES.get(type_name) if isinstance(type_name, str) else None
    if cls is None:
        raise CodecError(f"unknown message type {type_name!r}")
    if expected is not None and not issubclass(cls, expected):
        raise CodecError(f"expected {expected.__name__}, got {type_name}")
    if env.get("v") != cls.version:
        raise CodecError(f"{type_name} schema version {env.get('v')!r}, expected {cls.version}")
    fields = env.get("m")
    spec = env.get("a", [])
    if not isinstance(fields, dict) or not isinstance(spec, list) or len(spec) != len(frames) - 2:
        raise CodecError("envelope fields or array list malformed")
    for (name, dtype, shape), frame in zip(spec, frames[2:], strict=True):
        try:
            dt = np.dtype(dtype)
            count = math.prod(int(n) for n in shape)
        except (TypeError, ValueError) as exc:
            raise CodecError(f"bad array spec for {name!r}: {exc}") from None
        buf = _buffer(frame)
        if count * dt.itemsize != len(buf):
            raise CodecError(
                f"array {name!r} {dtype}{shape} needs {count * dt.itemsize} bytes, got {len(buf)}"
            )
        fields[name] = np.frombuffer(buf, dtype=dt).reshape(shape) if count else np.zeros(shape, dt)
    try:
        msg = cls.model_validate(fields)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise CodecError(f"invalid {type_name}: {where}: {first['msg']}") from None
    origin = env.get("o", 0)
    return Envelope(topic, msg, origin if isinstance(origin, int) else 0, bool(env.get("l")))
