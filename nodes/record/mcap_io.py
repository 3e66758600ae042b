"""MCAP files of our messages, through the official `mcap` package.

Encodings (each channel names its own, so the file reads without this project):
* messages without arrays: `json` (the pydantic model's JSON), schema = its
  JSON Schema (`jsonschema`): Foxglove can plot any field;
* messages with arrays (images, label images): `easymocap.frames`: the wire
  message packed into one buffer: u64 little-endian frame count N, N u64
  sizes, then the frames: topic, envelope JSON (type, version, fields, and
  for each array its field, dtype and shape), then each array's raw bytes.
  The schema is the model's JSON Schema with that description. Written as
  `easymocap.frames+zstd`: that buffer zstd-compressed (level 1: 2 ms per
  VGA frame, against 6 ms at the level 3 the mcap writer's chunk compression
  would use, for the same size), so images are lossless and compact. Chunks
  themselves are not compressed again. Plain `easymocap.frames` logs (earlier
  versions, chunk-compressed) read the same.

Beside them, the Foxglove views of each message (`messages/foxglove.py`: images, boxes, the skeleton,
plots in Foxglove's own schemas, protobuf or JSON), each channel marked with metadata `view_of` = the
topic it shows. Readers of our messages skip those channels (`read_log`), and a log without them (every
log before them) reads the same.

log_time and publish_time are the message's source stamp (header.stamp_ns),
sequence its header.seq: replay follows recorded time, never the wall clock.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING

import zstandard
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer

from messages import MESSAGE_TYPES, Message, decode, encode
from messages.codec import CodecError, pack, unpack

if TYPE_CHECKING:
    from messages.foxglove import View

FRAMES_ENCODING = "easymocap.frames"
FRAMES_ZSTD_ENCODING = "easymocap.frames+zstd"
ZSTD_LEVEL = 1
_UNZSTD = zstandard.ZstdDecompressor()  # one for every message read
VIEW_OF = "view_of"  # channel metadata of a Foxglove view: the topic of ours it shows
FRAMES_DOC = ("easymocap.frames: u64le N, N x u64le sizes, then N frames: topic, envelope JSON "
              "{t: type, v: version, m: fields, a: [[field, dtype, shape], ...]}, then each array's bytes")


class LogError(ValueError):
    """A missing, corrupt or truncated log: says how many messages could be read."""


def _schema(cls: type[Message]) -> bytes:
    schema = cls.model_json_schema()
    if cls.array_fields():
        schema["description"] = (schema.get("description") or "") + "\n" + FRAMES_DOC
    return json.dumps(schema).encode()


@dataclass
class LogWriter:
    path: Path
    fh: IO[bytes] = field(init=False)
    writer: Writer = field(init=False)
    channels: dict[str, int] = field(default_factory=dict)
    schemas: dict[str, int] = field(default_factory=dict)
    view_schemas: dict[tuple[str, str, bytes], int] = field(default_factory=dict)
    view_counts: dict[str, int] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.fh = open(self.path, "wb")
        self.writer = Writer(self.fh, chunk_size=4 * 1024 * 1024, compression=CompressionType.NONE)
        self.zstd = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        self.writer.start(profile="", library="easymocap")

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self.writer.add_metadata(name, data)

    def channel(self, topic: str, cls: type[Message]) -> int:
        if topic not in self.channels:
            name = cls.__name__
            if name not in self.schemas:
                self.schemas[name] = self.writer.register_schema(f"easymocap.{name}", "jsonschema", _schema(cls))
            encoding = FRAMES_ZSTD_ENCODING if cls.array_fields() else "json"
            self.channels[topic] = self.writer.register_channel(topic, encoding, self.schemas[name],
                                                                {"version": str(cls.version)})
            self.counts[topic] = 0
        return self.channels[topic]

    def write(self, topic: str, msg: Message) -> None:
        cls = type(msg)
        cid = self.channel(topic, cls)
        data = self.zstd.compress(pack(encode(topic, msg))) if cls.array_fields() else msg.model_dump_json().encode()
        self.writer.add_message(cid, log_time=msg.header.stamp_ns, data=data,
                                publish_time=msg.header.stamp_ns, sequence=msg.header.seq)
        self.counts[topic] += 1

    def write_view(self, source: str, view: View, msg: Message) -> None:
        """A Foxglove view of `msg` (recorded from `source`), at the same stamp and sequence."""
        if view.topic not in self.channels:
            key = (view.schema.name, view.schema.encoding, view.schema.data)
            if key not in self.view_schemas:
                self.view_schemas[key] = self.writer.register_schema(*key)
            self.channels[view.topic] = self.writer.register_channel(view.topic, view.encoding,
                                                                     self.view_schemas[key], {VIEW_OF: source})
            self.view_counts[view.topic] = 0
        self.writer.add_message(self.channels[view.topic], log_time=msg.header.stamp_ns, data=view.data,
                                publish_time=msg.header.stamp_ns, sequence=msg.header.seq)
        self.view_counts[view.topic] += 1

    def flush(self) -> None:
        self.writer.flush()
        os.fsync(self.fh.fileno())

    def close(self) -> None:
        self.writer.finish()
        self.fh.close()


@dataclass
class LogMessage:
    topic: str
    type_name: str
    log_time: int
    message: Message


@dataclass
class LogView:
    """A message of a Foxglove view channel, left encoded (Foxglove's readers decode it)."""

    topic: str
    schema_name: str
    log_time: int
    data: bytes


def _decode(schema_name: str, encoding: str, data: bytes, topic: str) -> Message:
    type_name = schema_name.removeprefix("easymocap.")
    cls = MESSAGE_TYPES.get(type_name)
    if cls is None:
        raise LogError(f"channel {topic}: unknown schema {schema_name}")
    if encoding == FRAMES_ZSTD_ENCODING:
        try:
            data = _UNZSTD.decompress(data)
        except zstandard.ZstdError as exc:
            raise CodecError(f"channel {topic}: bad zstd frame ({exc})") from None
    if encoding in (FRAMES_ENCODING, FRAMES_ZSTD_ENCODING):
        env = decode(unpack(data), cls)
        if env.message is None:
            raise CodecError("end-of-stream marker in a log")
        return env.message
    return cls.model_validate_json(data)


def read_records(path: Path, topics: list[str] | None = None) -> Iterator[LogMessage | LogView]:
    """Everything in file order, our messages decoded, Foxglove views as they are; a defect ends the
    iteration with LogError naming how many were read."""
    if not path.is_file():
        raise LogError(f"{path}: no such log file")
    count = 0
    with open(path, "rb") as fh:
        try:
            reader = NonSeekingReader(fh)  # front to back: a file cut short (SIGKILL) reads up to its last chunk
            for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
                name = schema.name if schema else ""
                if VIEW_OF in channel.metadata:
                    count += 1
                    yield LogView(channel.topic, name, message.log_time, message.data)
                    continue
                msg = _decode(name, channel.message_encoding, message.data, channel.topic)
                count += 1
                yield LogMessage(channel.topic, type(msg).__name__, message.log_time, msg)
        except (McapError, CodecError, ValueError, EOFError, OSError, KeyError, IndexError) as exc:
            if isinstance(exc, LogError):
                raise
            what = str(exc) or type(exc).__name__
            raise LogError(f"{path}: corrupt or truncated log after {count} readable messages ({what})") from None


def read_log(path: Path, topics: list[str] | None = None) -> Iterator[LogMessage]:
    """Our messages in file order (Foxglove views skipped); a defect ends it with LogError, as read_records."""
    for m in read_records(path, topics):
        if isinstance(m, LogMessage):
            yield m


def read_all(path: Path, topics: list[str] | None = None) -> tuple[list[LogMessage], str | None]:
    """Everything readable, and the defect (if any) that stopped the reading."""
    out: list[LogMessage] = []
    try:
        for m in read_log(path, topics):
            out.append(m)
    except LogError as exc:
        return out, str(exc)
    return out, None
