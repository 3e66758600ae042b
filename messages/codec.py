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
    lease: Any = None  # a `latest` sample read in place (graph/shm.py's Lease): ask `intact()` after use

    @property
    def eos(self) -> bool:
        return self.message is None


# the hot path's fixed parts, made once: a type's envelope opening and its arrays' set; an array list's
# JSON per (field, dtype, shape) seen (a stream keeps its shapes); the topics' bytes. A VGA Image encodes in
# 5 us instead of 18, most of that the fields' JSON
_OPENING: dict[type, tuple[str, set[str]]] = {}
_SPEC: dict[tuple[Any, ...], str] = {}
_TOPIC: dict[str, bytes] = {}
EOS_FRAME = json.dumps({EOS_MARK: 1}).encode()


def encode(topic: str, msg: Message, origin_ns: int = 0, live: bool = False) -> list[Any]:
    cls = type(msg)
    arrays = cls.array_fields()
    opening = _OPENING.get(cls)
    if opening is None:
        opening = _OPENING[cls] = (f'{{"t":"{cls.__name__}","v":{cls.version},"o":', set(arrays))
    buffers: list[Any] = []
    key: list[Any] = []
    for name in arrays:
        a = np.ascontiguousarray(getattr(msg, name))
        key += (name, a.dtype.str, a.shape)
        buffers.append(memoryview(a).cast("B") if a.size else b"")
    spec = _SPEC.get(tuple(key))
    if spec is None:
        if len(_SPEC) > 4096:  # shapes that never repeat (a tool's odd sizes): bounded all the same
            _SPEC.clear()
        spec = _SPEC[tuple(key)] = json.dumps([[key[k], key[k + 1], list(key[k + 2])] for k in range(0, len(key), 3)],
                                              separators=(",", ":"))
    # the fields through pydantic's own JSON writer: 7x quicker than json.dumps of model_dump (floats)
    fields = msg.model_dump_json(exclude=opening[1]) if arrays else msg.model_dump_json()
    live_mark = ',"l":1' if live else ""
    env = f'{opening[0]}{int(origin_ns)}{live_mark},"a":{spec},"m":{fields}}}'
    head = _TOPIC.get(topic)
    if head is None:
        head = _TOPIC[topic] = topic.encode()
    return [head, env.encode(), *buffers]


def encode_eos(topic: str) -> list[bytes]:
    return [topic.encode(), EOS_FRAME]


def is_eos(frames: list[Any]) -> bool:
    """Whether a received message is an end of stream (as encode_eos writes it), without decoding it."""
    return len(frames) == 2 and _buffer(frames[1]) == EOS_FRAME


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


_DTYPES: dict[str, np.dtype] = {}
_TOPICS: dict[bytes, str] = {}


def decode(frames: list[Any], expected: type[Message] | None = None) -> Envelope:
    """Decode a received multipart message; raise CodecError with a reason on any defect."""
    if len(frames) < 2:
        raise CodecError(f"expected at least 2 frames, got {len(frames)}")
    bufs = [_buffer(f) for f in frames]
    size = sum(b.nbytes for b in bufs)
    if size > MAX_MESSAGE_BYTES:
        raise CodecError(f"message of {size} bytes exceeds the {MAX_MESSAGE_BYTES} byte limit")
    try:
        raw_topic = bytes(bufs[0])
        topic = _TOPICS.get(raw_topic)
        if topic is None:
            topic = raw_topic.decode()
            if len(_TOPICS) < 1024:
                _TOPICS[raw_topic] = topic
        env = pydantic_core.from_json(bytes(bufs[1]))  # twice as quick as json.loads on floats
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
    for item, buf in zip(spec, bufs[2:], strict=True):
        try:
            name, dtype, shape = item
            dt = _DTYPES.get(dtype) if isinstance(dtype, str) else None
            if dt is None:
                dt = np.dtype(dtype)
                if isinstance(dtype, str) and len(_DTYPES) < 64:
                    _DTYPES[dtype] = dt
            count = math.prod(int(n) for n in shape)
        except (TypeError, ValueError) as exc:
            raise CodecError(f"bad array spec for {item!r}: {exc}") from None
        if count * dt.itemsize != buf.nbytes:
            raise CodecError(
                f"array {name!r} {dtype}{shape} needs {count * dt.itemsize} bytes, got {buf.nbytes}"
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
