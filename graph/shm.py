"""Big array buffers through shared memory instead of the socket (ipc only).

A VGA frame sent through a unix socket is copied by the sender's ZeroMQ I/O
thread into the kernel, in socket-buffer-sized pieces, once per subscriber,
and each piece wakes the receiver's I/O thread: on this 2-core machine that
costs about 1.5 ms per hop in a running graph. Instead the publisher copies
each big buffer once into a ring of slots in a file under /dev/shm and sends
a small descriptor in its place; each subscriber copies it out when it
reads the message. A slot carries a generation number written before and
after its data (a seqlock), so a reader that was lapped by the writer sees
it and drops the sample instead of using torn data. The ring holds more
samples than a reliable socket can have in flight (its queues, and its kernel
buffers kept small), so a lossless reader is never lapped. (The generation
check relies on stores becoming visible in program order, as on x86-64; on a
weaker memory model a lapped slot could, rarely, go unnoticed by a `latest`
reader.)

Files are named `<prefix>.<writer pid>.<ring>.<n>`; the prefix comes from the
launcher (EMC_SHM_PREFIX), which removes what a killed node leaves behind, and
at start what any dead writer left (a launcher killed with SIGKILL).
"""

from __future__ import annotations

import json
import mmap
import os
import struct
from pathlib import Path
from typing import Any

SHM_DIR = Path("/dev/shm")
MIN_BYTES = 64 * 1024  # smaller buffers ride in the message: copying them twice costs more than it saves
SLOTS = 64  # > what can be in flight on a reliable socket: its queues (2 x 16 messages) and its
SOCKET_BUFFER = 8192  # kernel buffers, kept small, and ZeroMQ's 8 KB I/O batches: descriptors are padded
DESCRIPTOR_BYTES = 16384  # so that each of these holds one or two, and that bound holds (measured: 33)
MAGIC = b"EMCSHM1"
_HEADER = struct.Struct("<Q")  # a slot's generation: 0 while being written
_LENGTH = struct.Struct("<I")  # of a descriptor's JSON


def available() -> bool:
    return SHM_DIR.is_dir() and os.access(SHM_DIR, os.W_OK)


def used_on(endpoint: str) -> bool:
    """Whether big buffers on this endpoint go through shared memory (both ends ask the same question)."""
    return endpoint.startswith("ipc://") and available()


def prefix() -> str:
    return os.environ.get("EMC_SHM_PREFIX", "emc")


class Ring:
    """The writing side: one per publisher, grown (a new file) when a sample outgrows its slots."""

    def __init__(self) -> None:
        self.path: Path | None = None
        self.map: mmap.mmap | None = None
        self.slot_bytes = 0
        self.written = 0
        self._retired: list[tuple[Path, mmap.mmap]] = []
        self._files = 0

    def _grow(self, need: int) -> None:
        if self.map is not None and self.path is not None:
            self._retired.append((self.path, self.map))  # readers may still copy from it
        self._files += 1
        self.slot_bytes = max(need, 2 * self.slot_bytes) + _HEADER.size
        self.path = SHM_DIR / f"{prefix()}.{os.getpid()}.{id(self):x}.{self._files}"
        fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o600)
        try:
            os.ftruncate(fd, self.slot_bytes * SLOTS)
            self.map = mmap.mmap(fd, self.slot_bytes * SLOTS)
        finally:
            os.close(fd)

    def put(self, frames: list[Any]) -> list[Any]:
        """The frames to send: big buffers moved into the ring, a descriptor frame appended."""
        nbytes = {i: memoryview(f).nbytes for i, f in enumerate(frames) if i >= 2}  # the array buffers
        big = [i for i, n in nbytes.items() if n >= MIN_BYTES]
        if not big:
            return frames
        sizes = [nbytes[i] for i in big]
        if self.map is None or sum(sizes) + _HEADER.size > self.slot_bytes:
            self._grow(sum(sizes))
        assert self.map is not None and self.path is not None
        self.written += 1
        slot = self.written % SLOTS
        base = slot * self.slot_bytes
        self.map[base:base + _HEADER.size] = _HEADER.pack(0)
        pos = base + _HEADER.size
        out = list(frames)
        places = []
        for i, size in zip(big, sizes, strict=True):
            self.map[pos:pos + size] = memoryview(frames[i]).cast("B")
            places.append([i, pos, size])
            out[i] = b""
            pos += size
        self.map[base:base + _HEADER.size] = _HEADER.pack(self.written)
        desc = json.dumps({"f": self.path.name, "g": self.written, "h": base, "p": places}).encode()
        return [*out, (MAGIC + _LENGTH.pack(len(desc)) + desc).ljust(DESCRIPTOR_BYTES, b"\0")]

    def close(self) -> None:
        for path, m in [*self._retired, *([(self.path, self.map)] if self.path and self.map else [])]:
            m.close()
            path.unlink(missing_ok=True)
        self._retired.clear()
        self.path, self.map = None, None


class Reader:
    """The reading side: maps rings by name, copies buffers out, and says when a slot was overwritten."""

    def __init__(self) -> None:
        self.maps: dict[str, mmap.mmap] = {}

    @staticmethod
    def carries(frames: list[Any]) -> bool:
        return len(frames) > 2 and bytes(memoryview(frames[-1])[:len(MAGIC)]) == MAGIC

    def take(self, frames: list[Any]) -> list[Any] | None:
        """The frames with their buffers back; None if the writer reused the slot meanwhile (stale)."""
        try:
            raw = memoryview(frames[-1])
            (n,) = _LENGTH.unpack_from(raw, len(MAGIC))  # the JSON only, not the padding
            desc = json.loads(bytes(raw[len(MAGIC) + _LENGTH.size:len(MAGIC) + _LENGTH.size + n]))
            name, gen, head, places = desc["f"], int(desc["g"]), int(desc["h"]), desc["p"]
        except (ValueError, KeyError, TypeError, struct.error) as exc:
            raise ValueError(f"bad shared-memory descriptor: {exc}") from None
        m = self.maps.get(name)
        if m is None:
            if "/" in name or name.startswith("."):
                raise ValueError(f"bad shared-memory name {name!r}")
            try:
                fd = os.open(SHM_DIR / name, os.O_RDONLY)
            except OSError:
                return None  # the writer is gone and took its ring along
            try:
                m = self.maps[name] = mmap.mmap(fd, 0, prot=mmap.PROT_READ)
            finally:
                os.close(fd)
        out = list(frames[:-1])
        if _HEADER.unpack_from(m, head)[0] != gen:
            return None
        for i, pos, size in places:
            out[int(i)] = m[int(pos):int(pos) + int(size)]  # bytes: a copy, ours to keep
        if _HEADER.unpack_from(m, head)[0] != gen:
            return None  # overwritten while we copied
        return out

    def close(self) -> None:
        for m in self.maps.values():
            m.close()
        self.maps.clear()


def remove_leftovers(launch_prefix: str) -> int:
    """Delete the ring files of a finished launch (nodes killed before they could)."""
    paths = list(SHM_DIR.glob(f"{launch_prefix}.*"))
    for path in paths:
        path.unlink(missing_ok=True)
    return len(paths)


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie is gone
    except (OSError, IndexError):
        return False


def remove_orphans() -> int:
    """Delete ring files whose writer process is gone."""
    n = 0
    for path in SHM_DIR.glob("emc*.*.*.*"):
        try:
            pid = int(path.name.split(".")[-3])
        except ValueError:
            continue
        if not _alive(pid):
            path.unlink(missing_ok=True)
            n += 1
    return n
