"""Following colours that drift with the light during a run (the segment node's `follow: true`).

A webcam's auto-exposure and white balance, and the room's light, move a fabric's hue, saturation and value
through a run; a filter calibrated at the start then loses the fabric's pixels at one edge of its box.

* `DriftFollower` (pure, deterministic): every `every` frames it looks at the pixels each filter labels in
  sizeable blobs that moved since its last look and that the room model does not call still (fabric moves
  with the body, a sofa does not), and at the unlabelled pixels around them; every `decide` looks, where
  those pixels pile just beyond an edge of the filter's box it moves that edge out by a bounded step, and
  where they have left the band inside an edge it had moved out, back towards the calibrated table. A box
  never shrinks inside its calibrated box, never moves an edge more than `Bounds` from it (so it is never
  wider than the calibrated width plus twice the bound), and never moves a hue edge into another colour's
  hue range.
* `FollowedLut`: the production 2^24-entry table (`LabelLut`) kept exact for the moving table. Because every
  followed box lies between its calibrated box and that box grown by the bounds, only the colours in some
  filter's "frontier" (the grown box less the calibrated one) can ever change label; those are found once
  (one pass over the colour cube, ~1.5 s, like building the LUT) with their seed HSV. A change of table
  recomputes, with the method-2 rule, only the frontier colours whose membership of a changed filter flips,
  and writes them into the table: a few ms, not the ~2 s of a rebuild.

Replay stays deterministic: looks, decisions and the swap happen at frame indices, never on thread timing.
"""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np

from nodes.segment.core import CACHE_DIR, STILL_STEP, ColourTable, Filter, LabelLut, LutGather, seed_hsv

CHANNELS = ("h", "s", "v")


@dataclass(frozen=True)
class Bounds:
    """Per channel (hue degrees, S, V): how far an edge may move from the calibrated table in all, by how much
    per decision, and how far beyond an edge pixels are looked for."""

    total: tuple[int, int, int] = (10, 40, 50)
    step: tuple[int, int, int] = (3, 10, 12)
    margin: tuple[int, int, int] = (8, 32, 40)


def _bounds_key(b: Bounds) -> str:
    return "-".join(str(x) for x in (*b.total,))


def _hue_width(lo: int, hi: int) -> int:
    return hi - lo if lo <= hi else hi - lo + 360


def _full_hue(f: Filter, b: Bounds) -> bool:
    """A hue range that, grown by the bound, covers the circle: its hue is not followed."""
    return _hue_width(*f.h) + 2 * b.total[0] >= 359


def in_box(f: Filter, h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The pixels `f` takes (`Filter.matches`, the rule method 2 applies, on arrays)."""
    lo, hi = f.h
    hue = (h >= lo) & (h <= hi) if lo <= hi else (h >= lo) | (h <= hi)
    return hue & (s >= f.s[0]) & (s <= f.s[1]) & (v >= f.v[0]) & (v <= f.v[1])


def envelope(f: Filter, b: Bounds) -> Filter:
    """The widest box following may give `f` (its calibrated form)."""
    th, ts, tv = b.total
    h = f.h if _full_hue(f, b) else ((f.h[0] - th) % 360, (f.h[1] + th) % 360)
    return Filter(colour=f.colour, draw=f.draw, h=h, s=(max(0, f.s[0] - ts), min(255, f.s[1] + ts)),
                  v=(max(0, f.v[0] - tv), min(255, f.v[1] + tv)))


def labels_of(table: ColourTable, h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The method-2 label (highest draw value wins) of colours given by their seed HSV."""
    out = np.zeros(h.shape, np.uint8)
    for index, f in sorted(enumerate(table.filters, start=1), key=lambda p: p[1].draw):
        out[in_box(f, h, s, v)] = index
    return out


class FollowedLut:
    """`LabelLut` of `base` whose table can be replaced by any table the follower may give (each box between
    its calibrated box and `envelope`), kept equal to method 2 of the current table."""

    def __init__(self, base: ColourTable, bounds: Bounds, cache: bool = True) -> None:
        self.base = base
        self.bounds = bounds
        self.table = base
        self.lut = LabelLut(base, cache=cache).lut.copy()  # the cached file's array is never written
        self._gather = LutGather()
        path = CACHE_DIR / f"frontier-{base.digest()}-{_bounds_key(bounds)}.npz"
        if cache and path.is_file():
            try:
                with np.load(path) as z:
                    self.frontier = [(z[f"c{i}"], z[f"h{i}"], z[f"s{i}"], z[f"v{i}"]) for i in range(len(base.filters))]
                return
            except (OSError, ValueError, KeyError):
                pass
        self.frontier = self._find(base, bounds)
        if cache:
            try:
                CACHE_DIR.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
                np.savez(tmp, **{f"{k}{i}": a for i, fr in enumerate(self.frontier) for k, a in zip("chsv", fr, strict=True)})
                os.replace(tmp, path)
            except OSError:
                pass

    @staticmethod
    def _find(base: ColourTable, bounds: Bounds) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """Per filter: the codes of the colours in its envelope but not its calibrated box, with their seed
        H, S, V."""
        envs = [envelope(f, bounds) for f in base.filters]
        found: list[list[np.ndarray]] = [[] for _ in base.filters]
        chunk = 1 << 20
        codes = np.arange(chunk, dtype=np.uint32)
        for start in range(0, 1 << 24, chunk):
            c = codes + start
            bgr = np.stack([c & 255, (c >> 8) & 255, (c >> 16) & 255], axis=-1).astype(np.uint8)
            h, s, v = (x[0] for x in seed_hsv(bgr[None]))
            for i, (f, e) in enumerate(zip(base.filters, envs, strict=True)):
                sel = in_box(e, h, s, v) & ~in_box(f, h, s, v)
                found[i].append(np.stack([c[sel].view(np.int32), h[sel].astype(np.int32),
                                          s[sel].astype(np.int32), v[sel].astype(np.int32)]))
        out = []
        for parts in found:
            a = np.concatenate(parts, axis=1)
            out.append((a[0].astype(np.int32), a[1].astype(np.int16), a[2].astype(np.uint8), a[3].astype(np.uint8)))
        return out

    @property
    def frontier_size(self) -> int:
        return sum(len(f[0]) for f in self.frontier)

    def check(self, table: ColourTable) -> None:
        """`table` is one the frontier covers: same filters, each box between calibrated and envelope."""
        if [(f.colour, f.draw) for f in table.filters] != [(f.colour, f.draw) for f in self.base.filters]:
            raise ValueError("a followed table must keep the calibrated table's colours and draw values")
        for f, f0 in zip(table.filters, self.base.filters, strict=True):
            if not _box_within(f0, f, envelope(f0, self.bounds)):
                raise ValueError(f"followed {f.colour} box {f.h} {f.s} {f.v} leaves its bounds")

    def changes(self, table: ColourTable) -> tuple[np.ndarray, np.ndarray]:
        """(codes, labels) to write for `table` (pure: safe beside `__call__` in another thread)."""
        self.check(table)
        picked = []
        for i, (old, new) in enumerate(zip(self.table.filters, table.filters, strict=True)):
            if old == new:
                continue
            codes, h, s, v = self.frontier[i]
            flip = in_box(old, h, s, v) != in_box(new, h, s, v)
            picked.append((codes[flip], h[flip], s[flip], v[flip]))
        if not picked:
            return np.zeros(0, np.int32), np.zeros(0, np.uint8)
        codes, h, s, v = (np.concatenate(x) for x in zip(*picked, strict=True))
        return codes, labels_of(table, h, s, v)

    def apply(self, table: ColourTable, change: tuple[np.ndarray, np.ndarray] | None = None) -> int:
        """Make `table` current (with `changes(table)` if already computed); the entries written."""
        codes, labels = change if change is not None else self.changes(table)
        self.lut[codes] = labels
        self.table = table
        return len(codes)

    def __call__(self, bgr: np.ndarray) -> np.ndarray:
        return self._gather(self.lut, bgr)


def _box_within(inner: Filter, f: Filter, outer: Filter) -> bool:
    def hue_in(a: tuple[int, int], b: tuple[int, int]) -> bool:  # range a inside range b (circular)
        return (a[0] - b[0]) % 360 + _hue_width(*a) <= _hue_width(*b)

    hue_ok = inner.h == f.h == outer.h or (hue_in(inner.h, f.h) and hue_in(f.h, outer.h))
    return (hue_ok and outer.s[0] <= f.s[0] <= inner.s[0] and inner.s[1] <= f.s[1] <= outer.s[1]
            and outer.v[0] <= f.v[0] <= inner.v[0] and inner.v[1] <= f.v[1] <= outer.v[1])


@dataclass
class _Seen:
    h: list[np.ndarray] = field(default_factory=list)
    s: list[np.ndarray] = field(default_factory=list)
    v: list[np.ndarray] = field(default_factory=list)


class DriftFollower:
    """Moves each filter's box after its fabric's colour, from the frames themselves (see the module's text).

    `observe(index, bgr, labels, still)` for every frame, in order (`labels` from the current table, `still`
    the room model's half-resolution mask or an empty array); it returns the new table on the frames where
    the boxes moved, else None."""

    def __init__(self, table: ColourTable, bounds: Bounds | None = None, every: int = 5, decide: int = 2,
                 min_area: int = 120, min_pixels: int = 150, pile: float = 0.04, tolerance: int = 20,
                 moving: float = 0.2, sample: int = 3000) -> None:
        self.base = table
        self.table = table
        self.bounds = bounds or Bounds()
        self.every, self.decide = every, decide
        self.min_area, self.min_pixels, self.pile = min_area, min_pixels, pile
        self.tolerance = (tolerance,) * 3
        self.moving = moving  # the share of a blob that must have changed since the last look
        self.sample = sample
        self.looks = 0
        self.moves = 0  # decisions that moved at least one box
        self._seen = [_Seen() for _ in table.filters]
        self._last: np.ndarray | None = None  # the last looked-at frame, half resolution
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))  # 2 px at half resolution

    # -- looking ----------------------------------------------------------------------
    def observe(self, index: int, bgr: np.ndarray, labels: np.ndarray, still: np.ndarray) -> ColourTable | None:
        if index % self.every:
            return None
        # looked at on every other pixel and row (the room model's half resolution): a quarter of the work
        h2, w2 = bgr.shape[0] // STILL_STEP, bgr.shape[1] // STILL_STEP
        small = cv2.resize(bgr, (w2, h2), interpolation=cv2.INTER_AREA)
        last, self._last = self._last, small
        if last is None or last.shape != small.shape:
            return None
        moved = cv2.cvtColor(cv2.compare(cv2.absdiff(small, last), self.tolerance, cv2.CMP_GT),
                             cv2.COLOR_BGR2GRAY) > 0
        still_s = still > 0 if still.shape == (h2, w2) else np.zeros((h2, w2), bool)
        lab = np.ascontiguousarray(labels[:h2 * STILL_STEP:STILL_STEP, :w2 * STILL_STEP:STILL_STEP])
        pix = bgr[:h2 * STILL_STEP:STILL_STEP, :w2 * STILL_STEP:STILL_STEP]  # raw pixels: averaging blends colours
        for i in range(len(self.table.filters)):
            self._look(i, pix, lab, moved, still_s)
        self.looks += 1
        if self.looks % self.decide:
            return None
        table = self._decide()
        self._seen = [_Seen() for _ in self.table.filters]
        if table == self.table:
            return None
        self.table = table
        self.moves += 1
        return table

    def _look(self, i: int, bgr: np.ndarray, labels: np.ndarray, moved: np.ndarray, still: np.ndarray) -> None:
        mask = (labels == i + 1).view(np.uint8)
        n, cc, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if n <= 1:
            return
        area = stats[:, cv2.CC_STAT_AREA]
        big = area >= self.min_area // (STILL_STEP * STILL_STEP)
        big[0] = False
        if not big.any():
            return
        # per blob: the share of it that moved since the last look and the share the room calls still
        moved_n = np.bincount(cc[moved], minlength=n)
        still_n = np.bincount(cc[still], minlength=n)
        ok = big & (moved_n >= self.moving * area) & (still_n <= 0.3 * area)
        if not ok.any():
            return
        keep = ok[cc]
        # the blobs, and around them the unlabelled pixels that changed since the last look and are not the
        # room's (a fabric's edge sweeping on as it moves, not the still mug it brushes past)
        region = (cv2.dilate(keep.view(np.uint8), self._kernel) > 0) & (labels == 0) & moved & ~still
        region |= keep
        ys, xs = np.nonzero(region)
        if ys.size > self.sample:  # a fixed stride: deterministic
            pick = (np.arange(self.sample) * (ys.size / self.sample)).astype(np.int64)
            ys, xs = ys[pick], xs[pick]
        h, s, v = (x[0] for x in seed_hsv(bgr[ys, xs][None]))
        seen = self._seen[i]
        seen.h.append(h)
        seen.s.append(s)
        seen.v.append(v)

    # -- moving the boxes -------------------------------------------------------------------
    def _decide(self) -> ColourTable:
        filters = list(self.table.filters)
        for i, f in enumerate(filters):
            seen = self._seen[i]
            if not seen.h:
                continue
            h = np.concatenate(seen.h).astype(np.int32)
            s = np.concatenate(seen.s).astype(np.int32)
            v = np.concatenate(seen.v).astype(np.int32)
            filters[i] = self._move(i, f, filters, h, s, v)
        return ColourTable(name=self.table.name, filters=filters)

    def _move(self, i: int, f: Filter, filters: list[Filter], h: np.ndarray, s: np.ndarray, v: np.ndarray
              ) -> Filter:
        b, f0 = self.bounds, self.base.filters[i]
        full_hue = _full_hue(f0, b)
        lo_h, mh = f.h[0], b.margin[0]
        # hue as an offset from this box's lower edge, in [-margin, 360 - margin); the calibrated edges too
        vals = {"h": (h - lo_h + mh) % 360 - mh, "s": s, "v": v}
        box = {"h": (0, _hue_width(*f.h)), "s": f.s, "v": f.v}
        k = (f0.h[0] - lo_h) % 360
        base = {"h": (k, k + _hue_width(*f0.h)), "s": f0.s, "v": f0.v}
        inside = {c: (vals[c] >= box[c][0]) & (vals[c] <= box[c][1]) for c in CHANNELS}
        if full_hue:
            inside["h"] = np.ones(h.shape, bool)
        n_in = int(np.count_nonzero(inside["h"] & inside["s"] & inside["v"]))
        if n_in < self.min_pixels:
            return f
        pile = self.pile * n_in
        edges = {c: list(box[c]) for c in CHANNELS}
        for ci, c in enumerate(CHANNELS):
            if c == "h" and full_hue:
                continue
            others = np.ones(h.shape, bool)
            for o in CHANNELS:
                if o != c:
                    others &= inside[o]
            x = vals[c][others]
            step, margin, total = b.step[ci], b.margin[ci], b.total[ci]
            for side in (0, 1):
                e, calibrated = edges[c][side], base[c][side]
                sign = -1 if side == 0 else 1  # outward
                dist = sign * (x - e)  # > 0 beyond the edge, <= 0 inside
                beyond = dist[(dist > 0) & (dist <= margin)]
                near = int(np.count_nonzero((dist <= 0) & (dist > -step)))
                close = int(np.count_nonzero(beyond <= step))
                if beyond.size >= pile and near >= 0.5 * pile and close >= 0.3 * near:
                    # the edge cuts a dense part of the fabric (the pixels go on past it): out by one step (too
                    # far, and the band inside it empties: it comes back)
                    new = e + sign * step
                elif near < 0.25 * pile and sign * (e - calibrated) > 0:
                    # the fabric has left the band inside an edge it moved out: back towards the calibrated one
                    new = e - sign * min(step, sign * (e - calibrated))
                else:
                    continue
                # within the bounds, never inside the calibrated box, and (hue) never into another colour's
                new = min(max(new, calibrated - total), calibrated) if side == 0 else \
                    max(min(new, calibrated + total), calibrated)
                if c != "h":
                    new = min(max(new, 0), 255)
                elif new != e:
                    new = self._hue_clear(i, filters, lo_h, e, new)
                edges[c][side] = new
        lo, hi = edges["h"]
        h_box = f.h if full_hue else ((lo_h + lo) % 360, (lo_h + hi) % 360)
        return Filter(colour=f.colour, draw=f.draw, h=h_box, s=(int(edges["s"][0]), int(edges["s"][1])),
                      v=(int(edges["v"][0]), int(edges["v"][1])))

    def _hue_clear(self, i: int, filters: list[Filter], lo_h: int, old: int, new: int) -> int:
        """Walk a hue edge from `old` towards `new` (offsets from `lo_h`) one degree at a time, stopping before
        a degree that lies in another colour's hue range and did not at `old`."""
        step = 1 if new > old else -1
        pos = old
        others = [g for k, g in enumerate(filters) if k != i]
        def taken(off: int) -> set[str]:
            deg = (lo_h + off) % 360
            return {g.colour for g in others if (deg - g.h[0]) % 360 <= _hue_width(*g.h)}
        already = taken(old)
        while pos != new:
            if taken(pos + step) - already:
                break
            pos += step
        return pos


class Follow:
    """Segmentation with followed colours, as the segment node runs it: `segment(index, bgr, still)` -> labels.

    Every `every` frames the follower looks at that frame (a copy) and, when the boxes move, the entries that
    change are computed and written into a standby copy of the table, off the hot path when `threaded`. The
    standby table becomes the one in use exactly `delay` frames after the frame looked at (the node waits for
    the work there if it is not done), so the labels depend on the frames alone, never on thread timing:
    threaded or not, the same frames give the same labels."""

    def __init__(self, table: ColourTable, bounds: Bounds | None = None, every: int = 5, decide: int = 2,
                 delay: int = 3, threaded: bool = True, cache: bool = True) -> None:
        if not 1 <= delay < every:
            raise ValueError(f"delay {delay} must be at least 1 and below every ({every})")
        self.bounds = bounds or Bounds()
        self.follower = DriftFollower(table, self.bounds, every=every, decide=decide)
        self.flut = FollowedLut(table, self.bounds, cache=cache)
        self.luts = [self.flut.lut, self.flut.lut.copy()]  # in use, standby
        self.delay = delay
        self._pending: tuple[np.ndarray, np.ndarray] | None = None  # changes the standby copy still lacks
        self._job: tuple[int, Future | None, object] | None = None  # (frame to swap at, future, inline result)
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="follow") if threaded else None
        self._gather = LutGather()
        self.swaps = 0
        self.written = 0  # table entries written (each swap, into both copies)

    @property
    def table(self) -> ColourTable:
        """The table the labels are made with now."""
        return self.flut.table

    def _work(self, index: int, bgr: np.ndarray, labels: np.ndarray, still: np.ndarray
              ) -> tuple[ColourTable, tuple[np.ndarray, np.ndarray]] | None:
        standby = self.luts[1]
        if self._pending is not None:  # the last swap's changes, into the copy that was in use until then
            standby[self._pending[0]] = self._pending[1]
            self._pending = None
        table = self.follower.observe(index, bgr, labels, still)
        if table is None:
            return None
        change = self.flut.changes(table)
        standby[change[0]] = change[1]
        return table, change

    def segment(self, index: int, bgr: np.ndarray, still: np.ndarray) -> np.ndarray:
        if self._job is not None and index >= self._job[0]:
            _, fut, res = self._job
            self._job = None
            out = fut.result() if fut is not None else res
            if out is not None:
                table, change = out  # type: ignore[misc]
                self.luts.reverse()
                self.flut.table = table
                self._pending = change
                self.swaps += 1
                self.written += 2 * len(change[0])
        labels = self._gather(self.luts[0], bgr)
        if index % self.follower.every == 0 and self._job is None:
            args = (index, bgr.copy(), labels.copy(), still.copy())
            if self._pool is not None:
                self._job = (index + self.delay, self._pool.submit(self._work, *args), None)
            else:
                self._job = (index + self.delay, None, self._work(*args))
        return labels

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
