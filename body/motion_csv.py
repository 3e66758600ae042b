"""motion.csv (DESIGN.md): one row per frame, `frame, time_s, root_x, root_y`, then
`abs_<m>, rel_<m>, conf_<m>` for each member; abs/rel empty when never seen.
motion3d.csv: one row per frame set, `frame, time_s, root_x, root_y, root_z` (metres),
then `dx_<m>, dy_<m>, dz_<m>, conf_<m>` (the unit direction, world frame; empty when
never seen). Both written incrementally and flushed to disk every `flush_every` rows.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from body.model import BodyModel


def header(body: BodyModel) -> list[str]:
    cols = ["frame", "time_s", "root_x", "root_y"]
    for m in body.members:
        cols += [f"abs_{m}", f"rel_{m}", f"conf_{m}"]
    return cols


def _num(v: float | None) -> str:
    return "" if v is None else f"{v:.4f}"


def header3d(body: BodyModel) -> list[str]:
    cols = ["frame", "time_s", "root_x", "root_y", "root_z"]
    for m in body.members:
        cols += [f"dx_{m}", f"dy_{m}", f"dz_{m}", f"conf_{m}"]
    return cols


class _Rows:
    """A CSV file written row by row, durable every `flush_every` rows (a killed run leaves whole rows)."""

    def __init__(self, path: Path, columns: list[str], flush_every: int) -> None:
        self.fh: IO[str] = open(path, "w", newline="")
        self.writer = csv.writer(self.fh)
        self.writer.writerow(columns)
        self.flush_every = flush_every
        self.rows = 0

    def _row(self, row: list[str]) -> None:
        self.writer.writerow(row)
        self.rows += 1
        if self.rows % self.flush_every == 0:
            self.flush()

    def flush(self) -> None:
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self) -> None:
        self.flush()
        self.fh.close()


class MotionCsvWriter(_Rows):
    def __init__(self, path: Path, body: BodyModel, flush_every: int = 30) -> None:
        self.body = body
        super().__init__(path, header(body), flush_every)

    def write(self, frame: int, time_s: float, root: tuple[float, float],
              abs_deg: dict[str, float | None], rel_deg: dict[str, float | None], conf: dict[str, float]) -> None:
        row = [str(frame), f"{time_s:.6f}", f"{root[0]:.3f}", f"{root[1]:.3f}"]
        for m in self.body.members:
            row += [_num(abs_deg.get(m)), _num(rel_deg.get(m)), f"{conf.get(m, 0.0):.3f}"]
        self._row(row)


class Motion3dCsvWriter(_Rows):
    def __init__(self, path: Path, body: BodyModel, flush_every: int = 30) -> None:
        self.body = body
        super().__init__(path, header3d(body), flush_every)

    def write(self, frame: int, time_s: float, root: Sequence[float] | None,
              direction: dict[str, Sequence[float] | None], conf: dict[str, float]) -> None:
        row = [str(frame), f"{time_s:.6f}", *([f"{v:.4f}" for v in root] if root is not None else ["", "", ""])]
        for m in self.body.members:
            d = direction.get(m)
            row += [f"{v:.5f}" for v in d] if d is not None else ["", "", ""]
            row.append(f"{conf.get(m, 0.0):.3f}")
        self._row(row)


def read_motion_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@dataclass(frozen=True)
class MotionRow:
    """A motion.csv row as numbers: angles None where the cell is empty (or the member has no column)."""

    frame: int
    time_s: float
    root: tuple[float, float]
    abs_deg: dict[str, float | None]
    rel_deg: dict[str, float | None]
    conf: dict[str, float]


def motion_rows(rows: Sequence[dict[str, str]], body: BodyModel) -> list[MotionRow]:
    """`read_motion_csv`'s rows as numbers, for `body`'s members; ValueError or KeyError on a malformed row."""
    def num(cell: str | None) -> float | None:
        return float(cell) if cell else None

    return [MotionRow(int(r["frame"]), float(r["time_s"]), (float(r["root_x"]), float(r["root_y"])),
                      {m: num(r.get(f"abs_{m}")) for m in body.members},
                      {m: num(r.get(f"rel_{m}")) for m in body.members},
                      {m: num(r.get(f"conf_{m}")) or 0.0 for m in body.members})
            for r in rows]


def read_motion_rows(path: Path, body: BodyModel) -> list[MotionRow]:
    return motion_rows(read_motion_csv(path), body)
