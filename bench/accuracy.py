"""Accuracy on the corpus (`make bench-accuracy`): every clip decoded from its video, as a user's would be,
through segment -> components -> skeleton, once with the built-in `seed` filters and once with filters
calibrated the way the README says (`python -m nodes.segment.calibrate calibration.png --out cal.yaml`, the
actor standing in the same room with every fabric in view), for
this tree's solver (`now`: both ways, as an offline run writes its motion files; `live`: the forward pass alone,
as `/body/pose` and a live run have it) and, side by side in the same run, the session-4 solver (commit
BASELINE: biggest blobs, torso taken as the biggest green one) read from git history.
"""

from __future__ import annotations

import functools
import importlib.util
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from bench.budget import Budget, bucket, member_pixels
from bench.corpus import DEFAULT_OUT, ClipSpec, build, clip_path, plain_fabrics, plain_source, read_truth
from body.accuracy import VISIBLE_SHARE, AccuracyTracker
from body.model import BodyModel, load_body
from messages import MarkerBox
from nodes.capture.sources import VideoSource
from nodes.capture.synthetic import FABRIC_BGR
from nodes.components.core import extract_markers
from nodes.components.node import make_finder
from nodes.segment.calibrate import CalibrationError, find_fabrics
from nodes.segment.core import LabelLut, RoomModel, TableError, load_table
from nodes.skeleton.bothways import both_ways
from nodes.skeleton.core import SkeletonSolver

BASELINE = "90664d5"  # the solver before the corpus (session 4)
REPO = Path(__file__).resolve().parent.parent
Solve = Callable[[list[MarkerBox], int], tuple[dict[str, float | None], dict[str, float]]]


def _baseline_solver_class() -> type | str:
    """The session-4 SkeletonSolver, or why it cannot be had (no git history in this copy)."""
    try:
        text = subprocess.run(["git", "-C", str(REPO), "show", f"{BASELINE}:nodes/skeleton/core.py"],
                              capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        return f"no git history for {BASELINE} ({exc})"
    path = Path(tempfile.mkdtemp()) / "skeleton_core_s4.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("skeleton_core_s4", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["skeleton_core_s4"] = module
    spec.loader.exec_module(module)
    return module.SkeletonSolver


Solved = list[tuple[dict, dict]]  # per frame: (abs angles, conf)
BUDGET = "budget"  # a run's part that is not a solution: per frame, `now`'s assigned blobs and the frame's blobs
# a clip's label images and the room's still masks -> what each of the pipeline's outputs solved
Run = Callable[[list[np.ndarray], list[np.ndarray]], dict[str, Solved]]


@dataclass
class Pipeline:
    """components -> skeleton, fresh for each clip."""

    name: str
    make: Callable[[BodyModel, list[str]], Run]
    parts: tuple[str, ...] = ("",)  # the outputs `make`'s runs give ("": the pipeline's own name)


def _stamp(i: int) -> int:
    return int(i * 1e9 / 30)


def current(body: BodyModel, colours: list[str]) -> Run:
    """This tree's: `now` as an offline run writes its motion files (both ways), `live` the forward pass alone
    (what `/body/pose` carries, and all a live run has)."""
    find = make_finder(body, colours)  # the components node's own

    def run(labels: list[np.ndarray], stills: list[np.ndarray]) -> dict[str, Solved]:
        frames = [(find(lab, still), _stamp(i)) for i, (lab, still) in enumerate(zip(labels, stills, strict=True))]
        offline, live = SkeletonSolver(body, limb_scaled=True), SkeletonSolver(body)  # as full_body.yaml sets them
        merged = both_ways(frames, [offline.solve(boxes, stamp) for boxes, stamp in frames], offline)
        forward = [live.solve(boxes, stamp) for boxes, stamp in frames]
        return {"now": [(s.abs_deg, s.conf) for s in merged], "live": [(s.abs_deg, s.conf) for s in forward],
                BUDGET: [(s.assigned, boxes) for s, (boxes, _) in zip(merged, frames, strict=True)]}
    return run


def baseline(solver_class: type) -> Callable[[BodyModel, list[str]], Run]:
    def make(body: BodyModel, colours: list[str]) -> Run:
        keep = {c: n + 1 for c, n in body.marker_counts().items()}

        def run(labels: list[np.ndarray], _stills: list[np.ndarray]) -> dict[str, Solved]:
            solver = solver_class(body)
            sols = [solver.solve(extract_markers(lab, colours, keep, 40), _stamp(i)) for i, lab in enumerate(labels)]
            return {"": [(s.abs_deg, s.conf) for s in sols]}
        return run
    return make


def decode(video: Path) -> list[np.ndarray]:
    """Every frame, read as the capture node reads a video file."""
    src = VideoSource(video)
    frames = []
    while (f := src.read()) is not None:
        frames.append(f.image)
    return frames


def calibrate(folder: Path) -> tuple[Path | None, str]:
    """The README's calibration, on a frame of the actor standing in the clip's room with every fabric in
    view: (filters file, or None with the tool's one line)."""
    out = folder / "cal.yaml"
    r = subprocess.run([sys.executable, "-m", "nodes.segment.calibrate", str(folder / "calibration.png"),
                        "--out", str(out)], capture_output=True, text=True, cwd=REPO)
    if r.returncode != 0:
        return None, (r.stderr.strip().splitlines() or [f"exit {r.returncode}"])[-1]
    return out, ""


NAMED_RIGHT = 0.8  # of what calibration took for a colour, at least this share on that colour's fabrics
CALIBRATION_FRAMES = ("calibration.png", "frame0.png")


def named(spec: ClipSpec, folder: Path, body: BodyModel, image: str = "calibration.png"
          ) -> dict[str, tuple[int, float, float]] | str:
    """What calibration named on one of the clip's frames (`calibration.png`: the actor standing; `frame0.png`:
    the take's first frame, as a user calibrating from the clip does), per colour: (fabrics taken, the share of
    their pixels on that colour's true fabrics, the share of those fabrics taken); or why it found nothing."""
    try:
        analysed, colours = find_fabrics(cv2.imread(str(folder / spec.name / image)), body)
    except CalibrationError as exc:
        return str(exc)
    pose = plain_source(body, "still" if image == "calibration.png" else spec.motion, spec.seed, spec.preset)
    frame, masks, out = analysed[0], plain_fabrics(pose, 0), {}
    for c in colours:
        truth = masks[c].ravel()
        near = cv2.dilate(masks[c].astype(np.uint8), np.ones((7, 7), np.uint8)).ravel() > 0
        taken = np.zeros(truth.size, bool)
        for i in frame.found.get(c, []):
            taken[frame.pixels(i)] = True
        out[c] = (len(frame.found.get(c, [])), float((taken & near).sum() / max(taken.sum(), 1)),
                  float((taken & truth).sum() / max(truth.sum(), 1)))
    return out


def _named_row(got: dict[str, tuple[int, float, float]] | str) -> tuple[list[str], bool]:
    """One frame's cells of the calibration table (per colour, then the verdict), and whether it is right."""
    if isinstance(got, str):
        return [*["-"] * len(FABRIC_BGR), "none: " + got[:50]], False
    wrong = [c for c, (_n, share, _cover) in got.items() if share < NAMED_RIGHT]
    return [*(f"{got[c][0]}: {_f(100 * got[c][1], 0)} / {_f(100 * got[c][2], 0)}" if c in got else "-"
              for c in FABRIC_BGR), "yes" if not wrong else "no: " + ", ".join(wrong)], not wrong


def evaluate(spec: ClipSpec, folder: Path, pipelines: list[Pipeline], body: BodyModel,
             budgets: dict[str, Budget] | None = None) -> dict[str, tuple[AccuracyTracker, str]]:
    """A tracker (and a note) per 'filters/pipeline'; a calibration that failed leaves every visible member
    uncovered. `budgets`: each 'filters/now' run's error budget added to the one kept under its key."""
    frames = decode(clip_path(folder, spec))
    truth = read_truth(folder / spec.name / "truth.csv")[: len(frames)]
    room = RoomModel()  # the segment node's: what it learns does not depend on the filters
    stills = [room.update(f) for f in frames]
    cal, why = calibrate(folder / spec.name)
    tables = {"builtin": load_table("seed")}
    if cal is not None:
        try:
            tables["calibrated"] = load_table(str(cal))
        except TableError as exc:
            why = str(exc)
    out: dict[str, tuple[AccuracyTracker, str]] = {}
    plain = plain_source(body, spec.motion, spec.seed, spec.preset)
    own_fabrics = functools.cache(lambda i: member_pixels(  # the error budget's truth: the same for both filters
        body, plain_fabrics(plain, i), plain.renderer.segments(plain.motion.pose(i / plain.fps), i)))
    for fname in ("builtin", "calibrated"):
        table = tables.get(fname)
        lut = LabelLut(table) if table is not None else None
        labels = [lut(f) for f in frames] if lut is not None else []
        for p in pipelines:
            if table is None:
                acc = AccuracyTracker(body)
                for absd, vis in truth:  # no filters: nothing found, every visible member uncovered
                    acc.update(absd, {}, None, {}, vis)
                for part in p.parts:
                    out[f"{fname}/{part or p.name}"] = (acc, why)
                continue
            parts = p.make(body, table.colours)(labels, stills)
            if BUDGET in parts and budgets is not None:
                budgets.setdefault(fname, Budget()).merge(
                    _budget(body, table.colours, truth, parts["now"], parts[BUDGET], labels, own_fabrics))
            for part, solved in parts.items():
                if part == BUDGET:
                    continue
                acc = AccuracyTracker(body)
                for (angles, conf), (absd, vis) in zip(solved, truth, strict=True):
                    acc.update(absd, angles, None, conf, vis)
                out[f"{fname}/{part or p.name}"] = (acc, "")
    return out


def _budget(body: BodyModel, colours: list[str], truth: list, solved: Solved,
            found: list[tuple[dict[str, int], list[MarkerBox]]], labels: list[np.ndarray],
            own_fabrics: Callable[[int], dict[str, np.ndarray]]) -> Budget:
    """One run's error budget (bench/budget.py); `own_fabrics(i)`, frame i's member pixels, asked only where a
    member was not taken."""
    budget = Budget()
    label = {c: k + 1 for k, c in enumerate(colours)}  # LabelLut's labels: the table's filters in order
    for i, ((angles, conf), (assigned, boxes), (absd, vis)) in enumerate(zip(solved, found, truth, strict=True)):
        visible = [n for n, m in body.members.items() if m.colour in label and absd.get(n) is not None
                   and vis.get(n, 1.0) >= VISIBLE_SHARE]
        own = own_fabrics(i) if any(n not in assigned for n in visible) else {}
        for n in visible:
            colour = body.members[n].colour
            assert colour is not None
            budget.add(*bucket(n, label[colour], angles.get(n), absd[n], conf.get(n, 0.0), assigned, boxes, colour,
                               labels[i], own.get(n, np.zeros((0, 2), np.int64))))
    return budget


def _row(r: dict) -> list[object]:
    return [r["frames"], _f(r["mean_deg"]), _f(r["p95_deg"]), _f(r["gross_pct"]), _f(r["confident_gross_pct"]),
            _f(100 * r["coverage"], 1), r["identity_swaps"]]


def bench_corpus(table: Callable[[str, list[str], list[list[object]]], None], clips: list[str] | None = None,
                 folder: Path = DEFAULT_OUT) -> None:
    body = load_body("full_body")
    specs = build(folder, clips, log=lambda line: print("  corpus " + line, flush=True))
    s4 = _baseline_solver_class()
    pipelines = [Pipeline("now", current, ("now", "live"))]
    if isinstance(s4, str):
        print(f"  (the session-4 solver is left out: {s4})")
    else:
        pipelines.append(Pipeline("s4", baseline(s4)))
    rows, pooled, clip_count, crows, right = [], {}, {}, [], dict.fromkeys(CALIBRATION_FRAMES, 0)
    budgets: dict[str, Budget] = {}
    for k, spec in enumerate(specs, 1):
        trackers = evaluate(spec, folder, pipelines, body, budgets)
        for key, (acc, note) in trackers.items():
            r = acc.report()
            rows.append([spec.name, spec.fabrics, key, *_row(r), note[:60]])
            if key.startswith("builtin/") and spec.fabrics == "shop":
                continue  # shop fabrics are not meant for the built-in filters: reported, not targeted
            pooled.setdefault(key, AccuracyTracker(body)).merge(acc)
            clip_count[key] = clip_count.get(key, 0) + 1
        for image in CALIBRATION_FRAMES:
            cells, ok = _named_row(named(spec, folder, body, image))
            crows.append([spec.name, image, *cells])
            right[image] += ok
        now = trackers["calibrated/now"][0].report()
        print(f"  evaluated [{k}/{len(specs)}] {spec.name}: calibrated now mean {_f(now['mean_deg'])} deg, "
              f"coverage {_f(100 * now['coverage'], 1)} %", flush=True)
    table("corpus clips (mean/p95 deg; gross = errors > 45 deg; conf-gross = those given with conf >= 0.5; "
          "coverage = visible member-frames with conf >= 0.5)",
          ["clip", "fabrics", "filters/solver", "frames", "mean", "p95", "gross %", "conf-gross %", "coverage %",
           "swaps", "note"], rows)
    table("corpus totals, every member-frame pooled (built-in filters: the clips whose fabrics fit them; targets "
          "mean <= 2, p95 <= 6, gross <= 0.5 %, coverage >= 97 %, 0 swaps)",
          ["filters/solver", "clips", "frames", "mean", "p95", "gross %", "conf-gross %", "coverage %", "swaps"],
          [[key, clip_count[key], *_row(acc.report())] for key, acc in pooled.items()])
    table(f"what calibration named on each clip's calibration.png (the actor standing, every fabric in view) and "
          f"frame0.png (the take's first frame), per colour: fabrics taken: share of their pixels on that colour's "
          f"fabrics / share of those fabrics taken, %; right where every colour's share >= {100 * NAMED_RIGHT:.0f} % "
          f"(target: every clip). Right on " + ", ".join(f"{n} of {len(specs)} ({image})" for image, n in right.items()),
          ["clip", "frame", *FABRIC_BGR, "right"], crows)
    mrows = []
    for key, acc in pooled.items():
        for m, r in sorted(acc.report()["members"].items()):
            mrows.append([key, m, _f(r["mean"]), _f(r["p95"]), _f(r["gross_pct"]), _f(r["confident_gross_pct"]),
                          _f(100 * (r["coverage"] or 0), 1), r["swaps"]])
    table("error budget of the `now` solver, every clip's visible member-frames (built-in filters: shop fabrics "
          "included) by what happened to the member's fabric: taken (a blob assigned to it) sure or not; not taken "
          "because its fabric was hidden, not segmented (under 70 % of its pixels labelled its colour), or segmented "
          "and found as a blob the solver left, or segmented but no blob of its own (merged into another); error "
          "share = the bucket's part of all the error summed (the mean's numerator)",
          ["filters", "bucket", "member-frames", "share %", "mean deg", "error share %"],
          [[fname, *row] for fname, b in budgets.items() for row in b.rows()])
    table("per member over the corpus, pooled",
          ["filters/solver", "member", "mean", "p95", "gross %", "conf-gross %", "coverage %", "swaps"], mrows)


def _f(x: float | None, digits: int = 2) -> str:
    return "-" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.{digits}f}"
