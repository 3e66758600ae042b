"""motion.csv (DESIGN.md): one row per frame, `frame, time_s, root_x, root_y`, then
`abs_<m>, rel_<m>, conf_<m>` for each member; abs/rel empty when never seen.
Written incrementally and flushed to disk every `flush_every` rows.
"""

from __future__ import annotations

import csv
import os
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


class MotionCsvWriter:
    def __init__(self, path: Path, body: BodyModel, flush_every: int = 30) -> None:
        self.body = body
        self.fh: IO[str] = open(path, "w", newline="")
        self.writer = csv.writer(self.fh)
        self.writer.writerow(header(body))
        self.flush_every = flush_every
        self.rows = 0

    def write(self, frame: int, time_s: float, root: tuple[float, float],
              abs_deg: dict[str, float | None], rel_deg: dict[str, float | None], conf: dict[str, float]) -> None:
        row = [str(frame), f"{time_s:.6f}", f"{root[0]:.3f}", f"{root[1]:.3f}"]
        for m in self.body.members:
            row += [_num(abs_deg.get(m)), _num(rel_deg.get(m)), f"{conf.get(m, 0.0):.3f}"]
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


def read_motion_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))
