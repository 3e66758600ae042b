"""Big array buffers through shared memory instead of the socket (ipc only).

A VGA frame sent through a unix socket is copied by the sender's ZeroMQ I/O
thread into the kernel, in socket-buffer-sized pieces, once per subscriber,
and each piece wakes the receiver's I/O thread: on this 2-core machine that
costs about 1.5 ms per hop in a running graph. Instead the publisher copies
each big buffer once into a ring of slots in a file under /dev/shm and sends
a small descriptor in its place; each subscriber copies it out when it
reads the message.

Two rules keep readers safe without any lock on the data path:

* A slot carries a generation number written before and after its data (a
  seqlock), so a `latest` reader that was lapped by the writer sees it and
  drops the sample instead of using torn data. (This relies on stores
  becoming visible in program order, and loads done in program order, as on
  x86-64.) A `latest` reader that borrows (`Reader.lend`) reads the slot in
  place, with no copy, and looks at the generation again once its handler is
  done (`Lease.intact`): a sample lapped meanwhile is dropped, its outputs
  never published (graph/node.py). The writer goes round SLOTS slots, so a
  handler has SLOTS frame periods (0.5 s at 30 fps) before that can happen.
* A lossless reader must never be lapped, so it keeps a cursor (the last
  generation it has copied out) in the ring's control file, and the writer
  reuses a slot only once every registered cursor has passed it and as many
  readers have registered as the reliable socket has subscribers. That is
  credit-based flow control: the bound no longer depends on how many
  descriptors the sockets' queues and kernel buffers happen to hold, so
  descriptors stay small (one socket write each) and the ring stays short.
  A writer out of credit sleeps on a FIFO beside the ring that lossless
  readers write a byte to after each move of their cursor: it wakes when a
  slot frees, not by polling (a sleep loop cost the fake camera 0.5 ms of
  CPU a frame while the renderer held the graph back).

Files are named `<prefix>.<writer pid>.<ring>.<n>` (n = 0: the control file
of reader cursors; w: the credit FIFO; 1, 2, ...: data, a new file when a
sample outgrows the slots); the prefix comes from the launcher
(EMC_SHM_PREFIX), which removes what a killed node leaves behind, and at
start what any dead writer left (a launcher killed with SIGKILL).
"""

from __future__ import annotations

import fcntl
import mmap
import os
import select
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np

SHM_DIR = Path("/dev/shm")
MIN_BYTES = 64 * 1024  # smaller buffers ride in the message: copying them twice costs more than it saves
SLOTS = 16  # samples a lossless reader may fall behind before the writer waits for it
READERS = 64  # cursor entries in a control file
MAGIC = b"EMCSHM4"
_HEADER = struct.Struct("<Q")  # a slot's generation: 0 while being written
_CURSOR = struct.Struct("<QQ")  # a reader's pid (0 = free entry) and the last generation it copied out
# a descriptor: MAGIC, generation, slot offset, control and data file name lengths, buffer count; the two
# names; then (frame index, offset, size) per buffer. Packed, not JSON: written and read in 6 us, both
# sides together, where JSON took 15 (this machine, under load)
_DESC = struct.Struct("<QQHHB")
_PLACE = struct.Struct("<BQQ")
_DEAD_CHECK_S = 0.05  # how often a waiting writer looks for readers that died without leaving


def available() -> bool:
    return SHM_DIR.is_dir() and os.access(SHM_DIR, os.W_OK)


def used_on(endpoint: str) -> bool:
    """Whether big buffers on this endpoint go through shared memory (both ends ask the same question)."""
    return endpoint.startswith("ipc://") and available()


def _credit_path(control: str) -> Path:
    """The credit FIFO beside a control file `<stem>.0`."""
    return SHM_DIR / f"{control.rsplit('.', 1)[0]}.w"


def prefix() -> str:
    return os.environ.get("EMC_SHM_PREFIX", "emc")


def _create(path: Path, size: int) -> mmap.mmap:
    fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o600)
    try:
        os.ftruncate(fd, size)
        return mmap.mmap(fd, size)
    finally:
        os.close(fd)


class Ring:
    """The writing side: one per publisher."""

    def __init__(self) -> None:
        self.path: Path | None = None
        self.map: mmap.mmap | None = None
        self.slot_bytes = 0
        self.written = 0
        self._retired: list[tuple[Path, mmap.mmap]] = []
        self._files = 0
        self._stem = f"{prefix()}.{os.getpid()}.{id(self):x}"
        self.control_path = SHM_DIR / f"{self._stem}.0"
        self._control = _create(self.control_path, READERS * _CURSOR.size)
        self._cursors = np.frombuffer(self._control, np.uint64).reshape(READERS, 2)
        self.credit_path = _credit_path(self.control_path.name)
        os.mkfifo(self.credit_path, 0o600)
        self._credit = os.open(self.credit_path, os.O_RDONLY | os.O_NONBLOCK)
        self._credit_hold = os.open(self.credit_path, os.O_WRONLY | os.O_NONBLOCK)  # no reader open: no EOF
        self._next_dead_check = 0.0
        self._registered = 0
        self._joined_at = 0  # see can_write
        self._passed = 0  # the oldest generation every registered reader had copied out at the last look
        self._names: tuple[str, int, int, bytes] | None = None  # the descriptor's names, packed once per file

    def _grow(self, need: int) -> None:
        if self.map is not None and self.path is not None:
            del self._bytes
            self._retired.append((self.path, self.map))  # readers may still copy from it
        self._files += 1
        self.slot_bytes = max(need, 2 * self.slot_bytes) + _HEADER.size
        self.path = SHM_DIR / f"{self._stem}.{self._files}"
        self.map = _create(self.path, self.slot_bytes * SLOTS)
        self._bytes = np.frombuffer(self.map, np.uint8)

    @staticmethod
    def big_buffers(frames: list[Any]) -> list[int]:
        """Which frames go through the ring: the array buffers worth the copy."""
        return [i for i, f in enumerate(frames) if i >= 2 and memoryview(f).nbytes >= MIN_BYTES]

    def can_write(self, readers: int) -> bool:
        """Whether the next sample's slot is free: `readers` lossless readers have registered and every
        registered cursor has passed the sample that slot holds now.

        A reader that joins mid-stream (a respawned node) registers on the first descriptor it gets, so
        the writer cannot wait for its registration before writing that sample: until it registers, the
        samples written before it was counted (`_joined_at`) are ones it will never be sent, and may go."""
        oldest = self.written + 1 - SLOTS  # the generation the next write overwrites
        if oldest <= 0 or (oldest <= self._passed and self._registered >= readers):
            return True  # a slot never used; or cursors only move forward: what they had all passed, they still have
        cursors = self._cursors.copy()
        active = cursors[:, 0] != 0
        self._registered = int(active.sum())
        self._passed = int(cursors[active, 1].min()) if self._registered else 1 << 62
        if self._registered >= readers:
            self._joined_at = 0
        if oldest <= self._passed and (self._registered >= readers or oldest < self._joined_at):
            return True
        now = time.monotonic()
        if now >= self._next_dead_check:
            self._next_dead_check = now + _DEAD_CHECK_S
            for i in np.flatnonzero(active):
                if not _alive(int(cursors[i, 0])):
                    self._cursors[i, 0] = 0  # a reader killed before it could leave
        return False

    def reader_joined(self) -> None:
        """A lossless reader subscribed now: the next sample is the first it can be sent (see can_write)."""
        if not self._joined_at and self.written:
            self._joined_at = self.written + 1

    def wait_for_credit(self, readers: int, timeout_s: float) -> bool:
        """`can_write`, sleeping up to `timeout_s` for a reader to move its cursor if not yet."""
        if self.can_write(readers):
            return True
        try:
            while os.read(self._credit, 4096):  # what readers said before the next look is in that look
                pass
        except BlockingIOError:
            pass
        if self.can_write(readers):
            return True
        select.select([self._credit], [], [], timeout_s)
        return self.can_write(readers)

    def put(self, frames: list[Any], big: list[int] | None = None) -> list[Any]:
        """The frames to send: the big buffers (`big_buffers`, unless the caller has them) moved into the
        next slot (call once `can_write`), a descriptor frame appended."""
        big = self.big_buffers(frames) if big is None else big
        if not big:
            return frames
        sizes = [memoryview(frames[i]).nbytes for i in big]
        if self.map is None or sum(sizes) + _HEADER.size > self.slot_bytes:
            self._grow(sum(sizes))
        assert self.map is not None and self.path is not None
        self.written += 1
        base = (self.written % SLOTS) * self.slot_bytes
        self.map[base:base + _HEADER.size] = _HEADER.pack(0)
        pos = base + _HEADER.size
        out = list(frames)
        places = []
        for i, size in zip(big, sizes, strict=True):
            self._bytes[pos:pos + size] = np.frombuffer(frames[i], np.uint8)
            places.append((i, pos, size))
            out[i] = b""
            pos += size
        self.map[base:base + _HEADER.size] = _HEADER.pack(self.written)
        if self._names is None or self._names[0] != self.path.name:
            c, f = self.control_path.name.encode(), self.path.name.encode()
            self._names = (self.path.name, len(c), len(f), c + f)
        _, nc, nf, names = self._names
        desc = b"".join([MAGIC, _DESC.pack(self.written, base, nc, nf, len(places)), names,
                         *(_PLACE.pack(*p) for p in places)])
        return [*out, desc]

    def close(self) -> None:
        del self._cursors
        if self.map is not None:
            del self._bytes
        for path, m in [*self._retired, *([(self.path, self.map)] if self.path and self.map else []),
                        (self.control_path, self._control)]:
            m.close()
            path.unlink(missing_ok=True)
        os.close(self._credit)
        os.close(self._credit_hold)
        self.credit_path.unlink(missing_ok=True)
        self._retired.clear()
        self.path, self.map = None, None


class Lease:
    """A borrowed `latest` sample's slot: `intact()` while the writer has not begun to overwrite it."""

    __slots__ = ("_head", "_map", "gen")

    def __init__(self, m: mmap.mmap, head: int, gen: int) -> None:
        self._map, self._head, self.gen = m, head, gen

    def intact(self) -> bool:
        """Whether every read of the slot so far saw the sample whole: the generation is still ours (the
        writer zeroes it before its first store into the slot)."""
        return _HEADER.unpack_from(self._map, self._head)[0] == self.gen


class Reader:
    """The reading side: maps rings by name, copies buffers out, says when a slot was overwritten, and
    (when `lossless`) keeps its cursor in each writer's control file."""

    def __init__(self, lossless: bool = False) -> None:
        self.lossless = lossless
        self._pid = os.getpid()
        self.maps: dict[str, mmap.mmap] = {}
        self.views: dict[str, memoryview] = {}  # one per map, sliced by lend
        self._names: dict[bytes, tuple[str, str]] = {}  # a descriptor's packed names, decoded once
        self.cursors: dict[str, tuple[mmap.mmap, int, int]] = {}  # control file -> (its map, our entry, credit fd)

    @staticmethod
    def carries(frames: list[Any]) -> bool:
        return len(frames) > 2 and bytes(memoryview(frames[-1])[:len(MAGIC)]) == MAGIC

    def _descriptor(self, frames: list[Any]) -> tuple[str, str, int, int, list[tuple[int, int, int]]]:
        """(control file, data file, generation, slot offset, [(frame index, offset, size)])."""
        raw = bytes(memoryview(frames[-1]))  # some 60 bytes
        try:
            gen, head, nc, nf, count = _DESC.unpack_from(raw, len(MAGIC))
            at = len(MAGIC) + _DESC.size
            key = raw[at:at + nc + nf]
            names = self._names.get(key)
            if names is None:
                names = key[:nc].decode(), key[nc:].decode()
                if len(self._names) > 1024:  # writers come and go (respawns, grown rings): bounded all the same
                    self._names.clear()
                self._names[key] = names
            at += nc + nf
            places = [_PLACE.unpack_from(raw, at + k * _PLACE.size) for k in range(count)]
        except (ValueError, struct.error) as exc:
            raise ValueError(f"bad shared-memory descriptor: {exc}") from None
        if at + count * _PLACE.size != len(raw) or not all(2 <= i < len(frames) - 1 for i, _, _ in places):
            raise ValueError("bad shared-memory descriptor: its length or frame indices do not add up")
        return names[0], names[1], gen, head, places

    def take(self, frames: list[Any], borrow: bool = False) -> list[Any] | None:
        """The frames with their buffers back; None if the writer reused the slot meanwhile (stale).

        `borrow` (lossless readers only): the buffers are read-only views of the slot, not copies, valid
        until the next take from the same writer, because our cursor holds the slot until then."""
        control, name, gen, head, places = self._descriptor(frames)
        if self.lossless and control not in self.cursors:
            if not self._register(control, gen - 1):
                return None
        m = self.maps.get(name) or self._map(name)
        if m is None:
            return None
        out = list(frames[:-1])
        if _HEADER.unpack_from(m, head)[0] != gen:
            return None
        lend = borrow and self.lossless
        view = memoryview(m) if lend else m
        for i, pos, size in places:
            out[i] = view[pos:pos + size]  # lent: a view; else bytes, a copy to keep
        if _HEADER.unpack_from(m, head)[0] != gen:
            return None  # overwritten while we copied
        if self.lossless:
            cmap, entry, credit = self.cursors[control]
            _CURSOR.pack_into(cmap, entry * _CURSOR.size, self._pid, gen - 1 if lend else gen)
            if credit >= 0:
                try:
                    os.write(credit, b"\x01")  # wakes a writer waiting for this slot
                except OSError:
                    pass  # full (the writer is not waiting, so it will look anyway), or the writer is gone
        return out

    def lend(self, frames: list[Any]) -> tuple[list[Any], Lease] | None:
        """`latest` readers: the frames with read-only views of the slot in place of their buffers, no copy,
        and the lease to ask, once done with them, whether the writer has come round to the slot meanwhile
        (then what was read may be torn: drop it). None if it already has (stale)."""
        if self.lossless:
            raise ValueError("a lossless reader borrows through its cursor: take(frames, borrow=True)")
        _, name, gen, head, places = self._descriptor(frames)
        m = self.maps.get(name) or self._map(name)
        if m is None:
            return None
        lease = Lease(m, head, gen)
        if not lease.intact():
            return None
        out = list(frames[:-1])
        view = self.views[name]
        for i, pos, size in places:
            out[i] = view[pos:pos + size]
        return out, lease

    def _map(self, name: str) -> mmap.mmap | None:
        fd = self._fd(name, os.O_RDONLY)
        if fd < 0:
            return None  # the writer is gone and took its ring along
        try:
            m = self.maps[name] = mmap.mmap(fd, 0, prot=mmap.PROT_READ)
        finally:
            os.close(fd)
        self.views[name] = memoryview(m)
        return m

    def _register(self, control: str, last_read: int) -> bool:
        """Claim a free entry in a writer's control file (one reader at a time, under its lock)."""
        fd = self._fd(control, os.O_RDWR)
        if fd < 0:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            cmap = mmap.mmap(fd, 0)
            for entry in range(len(cmap) // _CURSOR.size):
                pid, _ = _CURSOR.unpack_from(cmap, entry * _CURSOR.size)
                if pid == 0 or not _alive(pid):
                    _CURSOR.pack_into(cmap, entry * _CURSOR.size, 0, last_read)  # the cursor before the pid:
                    _CURSOR.pack_into(cmap, entry * _CURSOR.size, self._pid, last_read)  # never seen unset
                    try:
                        credit = os.open(_credit_path(control), os.O_WRONLY | os.O_NONBLOCK)
                    except OSError:
                        credit = -1  # the writer has gone meanwhile
                    self.cursors[control] = (cmap, entry, credit)
                    return True
            cmap.close()
            raise ValueError(f"shared-memory ring {control!r} has {READERS} lossless readers already")
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    @staticmethod
    def _fd(name: str, flags: int) -> int:
        if "/" in name or name.startswith("."):
            raise ValueError(f"bad shared-memory name {name!r}")
        try:
            return os.open(SHM_DIR / name, flags)
        except OSError:
            return -1

    def close(self) -> None:
        for cmap, entry, credit in self.cursors.values():
            _CURSOR.pack_into(cmap, entry * _CURSOR.size, 0, 0)
            cmap.close()
            if credit >= 0:
                os.close(credit)
        self.cursors.clear()
        for v in self.views.values():
            try:
                v.release()
            except BufferError:
                pass  # a lent view is still referenced
        self.views.clear()
        for m in self.maps.values():
            try:
                m.close()
            except BufferError:
                pass  # a lent view is still referenced: the map goes when the view does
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
