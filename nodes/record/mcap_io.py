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

A session may be split (`nodes/record/split.py`) into `STEM_0.mcap`, `STEM_1.mcap`, ..., each a whole
MCAP file; every reader here takes a `LogSource` (`log_files`) and reads a split set as one log.
"""

from __future__ import annotations

import glob
import json
import os
import re
from collections.abc import Iterator, Sequence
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


MESSAGE_RECORD_BYTES = 31  # an MCAP Message record's opcode, length, channel, sequence and two times
SPLIT_NAME = re.compile(r"^(?P<stem>.+)_(?P<index>\d+)\.mcap$")
LogSource = str | Path | Sequence[str | Path]  # see log_files


class LogError(ValueError):
    """A missing, corrupt or truncated log: says how many messages could be read."""


def split_path(path: Path, index: int) -> Path:
    """`session.mcap` -> `session_3.mcap`: the rosbag2 naming of a split session's files."""
    return path.with_name(f"{path.stem}_{index}{path.suffix}")


def log_files(source: LogSource) -> list[Path]:
    """The files of one recorded session in replay order, from any of the accepted forms:
    a log file (`session.mcap`, or a later split `session_2.mcap`: that file alone); a split set's first
    file `session_0.mcap`, or its session name `session.mcap` when only the splits exist: the whole set;
    a folder holding one log or one split set; a glob (`'runs/x/session_*.mcap'`) or a list of files.
    A set must be whole (from `_0` for the first-file, name and folder forms) with no split missing."""
    if not isinstance(source, (str, Path)):
        files = [Path(s) for s in source]
        for f in files:
            if not f.is_file():
                raise LogError(f"{f}: no such log file")
        return _one_session(files, whole=False, what=", ".join(map(str, source)))
    path = Path(os.path.expanduser(str(source)))
    if path.is_dir():
        found = sorted(path.glob("*.mcap"))
        if not found:
            raise LogError(f"{path}: no .mcap log in this folder")
        return _one_session(found, whole=True, what=str(path))
    if path.is_file():
        m = SPLIT_NAME.match(path.name)
        if m is None or m["index"] != "0":
            return [path]
        return _one_session(sorted(path.parent.glob(f"{glob.escape(m['stem'])}_*.mcap")), whole=True, what=str(path))
    if split_path(path, 0).is_file():
        return log_files(split_path(path, 0))
    if glob.has_magic(str(path)):
        found = [Path(f) for f in glob.glob(str(path))]
        if not found:
            raise LogError(f"{path}: no log matches")
        return _one_session(found, whole=False, what=str(path))
    raise LogError(f"{path}: no such log file")


def _one_session(files: list[Path], whole: bool, what: str) -> list[Path]:
    """`files` as one session's splits in order: LogError for several logs or a missing split."""
    if len(files) == 1:
        return files
    matches = [SPLIT_NAME.match(f.name) for f in files]
    stems = {(f.parent, m["stem"]) if m else f for f, m in zip(files, matches, strict=True)}
    if len(stems) > 1:
        names = ", ".join(f.name for f in sorted(files)[:4]) + (", ..." if len(files) > 4 else "")
        raise LogError(f"{what}: holds several logs ({names}); name one file, or a split set's first file")
    indexed = sorted((int(m["index"]), f) for f, m in zip(files, matches, strict=True) if m)
    first = 0 if whole else indexed[0][0]
    for expected, (index, f) in enumerate(indexed, start=first):
        if index != expected:
            gone = f.with_name(f"{matches[0]['stem']}_{expected}.mcap")
            raise LogError(f"{what}: split {gone} is missing (a split set replays whole: "
                           f"{indexed[0][1].name} to {indexed[-1][1].name} without a gap)")
    return [f for _, f in indexed]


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
    size: int = 0  # bytes written, about the file's (chunks are not compressed): where a split is due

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
        self._add(cid, msg, data)
        self.counts[topic] += 1

    def _add(self, channel: int, msg: Message, data: bytes) -> None:
        self.writer.add_message(channel, log_time=msg.header.stamp_ns, data=data,
                                publish_time=msg.header.stamp_ns, sequence=msg.header.seq)
        self.size += MESSAGE_RECORD_BYTES + len(data)

    def write_view(self, source: str, view: View, msg: Message) -> None:
        """A Foxglove view of `msg` (recorded from `source`), at the same stamp and sequence."""
        if view.topic not in self.channels:
            key = (view.schema.name, view.schema.encoding, view.schema.data)
            if key not in self.view_schemas:
                self.view_schemas[key] = self.writer.register_schema(*key)
            self.channels[view.topic] = self.writer.register_channel(view.topic, view.encoding,
                                                                     self.view_schemas[key], {VIEW_OF: source})
            self.view_counts[view.topic] = 0
        self._add(self.channels[view.topic], msg, view.data)
        self.view_counts[view.topic] += 1

    def flush(self) -> None:
        self.writer.flush()
        os.fsync(self.fh.fileno())

    def close(self) -> None:
        """Finish the file (summary and index) and sync it: once closed, a crash cannot spoil it."""
        self.writer.finish()
        self.fh.flush()
        os.fsync(self.fh.fileno())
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


def read_records(source: LogSource, topics: list[str] | None = None) -> Iterator[LogMessage | LogView]:
    """Everything in file order (a split set's files one after the other), our messages decoded, Foxglove
    views as they are; a defect ends the iteration with LogError naming how many were read."""
    for path in log_files(source):
        yield from _read_file(path, topics)


def _read_file(path: Path, topics: list[str] | None) -> Iterator[LogMessage | LogView]:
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


def read_log(source: LogSource, topics: list[str] | None = None) -> Iterator[LogMessage]:
    """Our messages in file order (Foxglove views skipped); a defect ends it with LogError, as read_records."""
    for m in read_records(source, topics):
        if isinstance(m, LogMessage):
            yield m


def read_all(source: LogSource, topics: list[str] | None = None) -> tuple[list[LogMessage], str | None]:
    """Everything readable, and the defect (if any) that stopped the reading."""
    out: list[LogMessage] = []
    try:
        for m in read_log(source, topics):
            out.append(m)
    except LogError as exc:
        return out, str(exc)
    return out, None
