"""3-D member directions on the fake rig (issue 16): each camera's 2-D chain (the nodes' own cores:
segment's LUT, components' finder, the skeleton solver and its `/body/pose` message) on what that camera of
the rig films, the 3-D core on the pairs (each camera's pose and its components' boxes, as the pose3d node
gets them), every member's direction compared with the rig's 3-D truth.

`prior`: the same takes solved with each view's 2-D solution withheld (what the per-camera 2-D skeleton is
worth to the 3-D identification).

Clips: DeepMimic motion capture, plain (`preset: plain`) and realistic (`preset: hard` in each view: a room
photo behind, marker-coloured things, shop fabrics, room light, webcam noise and JPEG; the filters calibrated
per camera as the README says, on a frame of the actor standing in that room), including an actor turning
a full circle (`mocap:spin` turns twice) and members pointing at a camera (`punch`: forward at camera 0;
`punch@70`: at camera 1). "pointing" pools the member-frames whose true direction is within 25 deg of the
line to a camera. Targets (issue 16): plain mean <= 2, p95 <= 5 deg; hard mean <= 4, p95 <= 10; coverage
>= 97 %, 0 swaps.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench import print_table as _table
from body.accuracy import AccuracyTracker
from body.model import BodyModel, load_body
from cameras import Camera
from cameras.fake import make_rig
from messages import BodyPose, Header, MarkerSet
from nodes.capture.sources import SyntheticSource
from nodes.capture.synthetic import PRESETS
from nodes.components.node import ComponentsParams, make_finder
from nodes.pose3d.core import Pose3dSolver
from nodes.segment.calibrate import CalibrationError, calibrate
from nodes.segment.core import ColourTable, LabelLut, load_table
from nodes.skeleton.core import SkeletonSolver
from nodes.skeleton.node import pose_message

FPS = 30.0
POINTING_DEG = 25.0
PLAIN = ("mocap:dance_a", "mocap:punch", "mocap:punch@70", "mocap:kick", "mocap:walk", "mocap:spin",
         "mocap:jump@35")
HARD = ("mocap:dance_a", "mocap:punch@70", "mocap:spin")
CAMERA_COMPONENTS = ComponentsParams(spare=6)  # launch/camera.yaml's: each view's candidates, as the rig's graph keeps them

World = dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]]


@dataclass
class Take:
    """A clip filmed by every camera of a rig and solved in 2-D per view: what the 3-D core is given."""

    poses: list[list[BodyPose]]  # per frame set, one pose per camera
    markers: list[list[MarkerSet]]  # per frame set, each camera's candidate blobs (what its pose was solved from)
    truth: list[World]
    note: str  # why a view could not be solved (its filters could not be calibrated), else ""
    chain_s: float  # the 2-D chains' time, all views


def view_table(body: BodyModel, camera: Camera, preset: str, seed: int) -> tuple[ColourTable | None, str]:
    """The `seed` table, or for `hard` the README's calibration: a frame of the actor standing still in the
    same room (same seed: same room, light and fabrics), every fabric in view."""
    if preset != "hard":
        return load_table("seed"), ""
    still = SyntheticSource(body, "still", FPS, camera.width, camera.height, PRESETS[preset], seed).read()
    assert still is not None
    try:
        return calibrate(still.image, body), ""
    except CalibrationError as exc:
        return None, f"{camera.name}: {exc}"


def film(body: BodyModel, cameras: Sequence[Camera], motion: str, preset: str = "plain", seed: int = 0,
         frames: int = 0) -> Take:
    """Each camera's 2-D chain on the clip, as the graph runs it (one process, in turn)."""
    per_view: list[list[BodyPose]] = []
    blobs: list[list[MarkerSet]] = []
    truth: list[World] = []
    notes = []
    t0 = time.perf_counter()
    for v, cam in enumerate(cameras):
        table, note = view_table(body, cam, preset, seed)
        src = SyntheticSource(body, motion, FPS, cam.width, cam.height, PRESETS[preset], seed, view=cam)
        poses: list[BodyPose] = []
        sets: list[MarkerSet] = []
        lut = LabelLut(table) if table is not None else None
        find = make_finder(body, table.colours, CAMERA_COMPONENTS) if table is not None else None
        solver = SkeletonSolver(body, whole_torso=False, foreshortened=False)  # launch/camera.yaml's
        i = 0
        while (frames == 0 or i < frames) and (f := src.read()) is not None:
            header = Header(seq=i, stamp_ns=round(i * 1e9 / FPS), frame_id=cam.name)
            boxes = find(lut(f.image)) if lut is not None and find is not None else []
            markers = MarkerSet(header=header, width=cam.width, height=cam.height, fps=FPS, boxes=boxes)
            poses.append(pose_message(body, markers, solver.solve(boxes, header.stamp_ns)))
            sets.append(markers)
            if v == 0:
                assert f.world is not None
                truth.append(f.world)
            i += 1
        per_view.append(poses)
        blobs.append(sets)
        notes += [note] if note else []
    return Take([list(s) for s in zip(*per_view, strict=True)], [list(s) for s in zip(*blobs, strict=True)], truth,
                "; ".join(notes), time.perf_counter() - t0)


def _unit(j: Sequence[float], e: Sequence[float]) -> np.ndarray:
    d = np.subtract(e, j)
    return d / np.linalg.norm(d)


def solve_take(body: BodyModel, cameras: Sequence[Camera], take: Take,
               on_set: Callable[[int, dict], None] | None = None) -> tuple[AccuracyTracker, AccuracyTracker, float]:
    """The 3-D core on every frame set: (all member-frames, those pointing at a camera, seconds)."""
    solver = Pose3dSolver(body, cameras)
    acc, pointing = AccuracyTracker(body), AccuracyTracker(body)
    spent = 0.0
    for k, (poses, world) in enumerate(zip(take.poses, take.truth, strict=True)):
        t0 = time.perf_counter()
        sol = solver.solve(poses, [m.boxes for m in take.markers[k]])
        spent += time.perf_counter() - t0
        truth = {m: _unit(*world[m]) for m in world}
        solved = {m: sol.direction.get(m) for m in truth}
        acc.update3d(truth, solved, sol.conf)
        at_lens = {}
        for m, t in truth.items():
            mid = (np.asarray(world[m][0]) + np.asarray(world[m][1])) / 2
            rays = [_unit(mid, c.centre) for c in cameras]
            if max(abs(float(r @ t)) for r in rays) >= np.cos(np.radians(POINTING_DEG)):
                at_lens[m] = t
        pointing.update3d(at_lens, solved, sol.conf)
        if on_set is not None:
            on_set(k, {"solution": sol, "truth": truth})
    return acc, pointing, spent


def without_prior(take: Take) -> Take:
    """The take with every view's 2-D solution withheld (each pose's members dropped): the 3-D core then tells
    the blobs apart from the views' geometry alone, as the graph without the per-camera skeleton nodes does."""
    poses = [[BodyPose(header=p.header, root=p.root, members=[]) for p in s] for s in take.poses]
    return Take(poses, take.markers, take.truth, take.note, take.chain_s)


def bench_prior(plain: Sequence[str] = PLAIN, hard: Sequence[str] = HARD) -> None:
    """What each view's 2-D solution is worth as the identification's prior: the same filmed takes solved with
    it and without it, pooled per preset."""
    body = load_body("full_body")
    cameras = make_rig(2)
    pooled: dict[tuple[str, str], AccuracyTracker] = {}
    spent: dict[str, float] = {}
    sets = 0
    for preset, clips in (("plain", plain), ("hard", hard)):
        for motion in clips:
            take = film(body, cameras, motion, preset)
            sets += len(take.poses)
            for prior, t in (("with the 2-D prior", take), ("without it", without_prior(take))):
                acc, _, s = solve_take(body, cameras, t)
                pooled.setdefault((preset, prior), AccuracyTracker(body)).merge(acc)
                spent[prior] = spent.get(prior, 0.0) + s
    _table("3-D member directions with and without each view's 2-D solution as the prior (pooled; deg)",
           ["preset", "identification", "frame sets", "mean", "p95", "max", "coverage %", "swaps", "core ms a set"],
           [[preset, prior, *_row(preset, prior, acc)[2:8], f"{1e3 * spent[prior] / sets:.2f}"]
            for (preset, prior), acc in pooled.items()])


def _f(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _row(name: str, preset: str, acc: AccuracyTracker, note: str = "") -> list[object]:
    r = acc.report()
    return [name, preset, r["frames"], _f(r["mean_deg"]), _f(r["p95_deg"]), _f(r["max_deg"]),
            _f(100 * r["coverage"], 1) if r["frames"] else "-", r["identity_swaps"], note[:70]]


def bench_pose3d(plain: Sequence[str] = PLAIN, hard: Sequence[str] = HARD) -> None:
    body = load_body("full_body")
    cameras = make_rig(2)
    rows, pooled, at_lens = [], {}, {}
    sets, solve_s, chain_s = 0, 0.0, 0.0
    for preset, clips in (("plain", plain), ("hard", hard)):
        for motion in clips:
            take = film(body, cameras, motion, preset)
            acc, pointing, spent = solve_take(body, cameras, take)
            sets += len(take.poses)
            solve_s += spent
            chain_s += take.chain_s
            rows.append(_row(motion, preset, acc, take.note))
            pooled.setdefault(preset, AccuracyTracker(body)).merge(acc)
            at_lens.setdefault(preset, AccuracyTracker(body)).merge(pointing)
            print(f"  {preset} {motion}: {len(take.poses)} frame sets, mean {_f(acc.report()['mean_deg'])} deg",
                  flush=True)
    for preset in pooled:
        rows.append(_row("all, pooled", preset, pooled[preset]))
        rows.append(_row("pointing at a camera", preset, at_lens[preset]))
    _table("3-D member directions on the fake rig (2 VGA webcams 70 deg apart, 3 m; deg; coverage = member-frames "
           "with conf >= 0.5; targets plain mean <= 2, p95 <= 5; hard <= 4, <= 10; coverage >= 97 %, 0 swaps)",
           ["clip", "preset", "sets", "mean", "p95", "max", "coverage %", "swaps", "note"], rows)
    members = []
    for preset, acc in pooled.items():
        for m, r in sorted(acc.report()["members"].items()):
            members.append([preset, m, _f(r["mean"]), _f(r["p95"]), _f(r["max"]), _f(100 * (r["coverage"] or 0), 1),
                            r["swaps"]])
    _table("per member, pooled", ["preset", "member", "mean", "p95", "max", "coverage %", "swaps"], members)
    _table("speed offline, one process (this machine: noisy)", ["stage", "frame pairs/s", "ms per pair"],
           [["3-D core (pairs -> /body/pose3d)", f"{sets / solve_s:.0f}", f"{1e3 * solve_s / sets:.2f}"],
            ["both 2-D chains + 3-D core (fake camera drawing included)", f"{sets / (chain_s + solve_s):.0f}",
             f"{1e3 * (chain_s + solve_s) / sets:.2f}"]])


ROOT = Path(__file__).resolve().parent.parent
GRAPH_CLIP = "mocap:spin"  # the longest clip (133 frames): a full turn twice, every member in and out of view
ROUNDS = 3  # of the two-camera and the one-camera graph in turns: this shared machine's speed drifts


def _launch(launch_file: str, args: list[str], out: Path) -> dict:
    r = subprocess.run([sys.executable, "-m", "launch", launch_file, f"out:={out}", *args, "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(f"{launch_file} {' '.join(args)}: exit {r.returncode}\n{r.stdout[-2000:]}{r.stderr[-2000:]}")
    return json.loads((out / "summary.json").read_text())


def _per_s(node: dict, done: float) -> float:
    """`done` things (frame pairs, frames) per second of the node's own span (first to last message handled):
    its `fps` counts messages, and pose3d handles one per camera and pair."""
    span = (node["frames_in"] - 1) / node["fps"] if node["fps"] else 0.0
    return done / span if span > 0 else 0.0


def bench_graph(rounds: int = ROUNDS) -> None:
    """The whole two-camera graph (launch/two_cameras.yaml, render off) offline and live, beside the one-camera
    graph (full_body.yaml) in the same run, in alternating rounds; medians reported."""
    tmp = Path(tempfile.mkdtemp(prefix="emc-bench3d-"))
    quiet = ["render:=false", "evaluate:=false"]
    two_off: list[float] = []
    one_off: list[float] = []
    two_live: list[tuple[float, float]] = []
    one_live: list[tuple[float, float]] = []
    cpu3d: list[float] = []
    for r in range(rounds):
        runs = [("two", "off"), ("one", "off"), ("two", "live"), ("one", "live")]
        for which, mode in runs if r % 2 == 0 else runs[::-1]:  # which goes first alternates
            out = tmp / f"{which}-{mode}-{r}"
            live = ["realtime:=true"] if mode == "live" else []
            if which == "two":
                s = _launch("two_cameras.yaml", [*quiet, *live, f"motion:={GRAPH_CLIP}"], out)
                p = s["nodes"]["pose3d"]
                if mode == "off":
                    two_off.append(_per_s(p, p["pairs"]))
                    cpu3d.append(p["cpu_ms_per_frame"] * p["frames_in"] / max(p["pairs"], 1))
                else:
                    two_live.append((p["latency_ms_p50"], p["latency_ms_p99"]))
            else:
                s = _launch("full_body.yaml", [*quiet, *live, "frames:=300"], out)
                k = s["nodes"]["skeleton"]
                if mode == "off":
                    one_off.append(_per_s(k, k["frames_in"]))
                else:
                    one_live.append((k["latency_ms_p50"], k["latency_ms_p99"]))
    med = statistics.median

    def lat(xs: list[tuple[float, float]], q: int) -> str:
        return f"{med(x[q] for x in xs):.1f}"

    _table(f"the whole graph, render off, medians of {rounds} alternating rounds (this 2-core machine, shared: "
           "noisy); two cameras: targets offline >= 120 frame pairs/s, live pose p50 <= 15 ms",
           ["graph", "offline frames (pairs)/s", "live pose p50 ms", "live pose p99 ms", "rounds offline"],
           [[f"two cameras ({GRAPH_CLIP}, {len(two_off)} x 133 pairs): /body/pose3d", f"{med(two_off):.0f}",
             lat(two_live, 0), lat(two_live, 1), " ".join(f"{x:.0f}" for x in two_off)],
            ["one camera (full_body.yaml, 300 frames): /body/pose", f"{med(one_off):.0f}", lat(one_live, 0),
             lat(one_live, 1), " ".join(f"{x:.0f}" for x in one_off)]])
    print(f"pose3d node CPU per frame pair offline: {med(cpu3d):.2f} ms (median); live latency is capture to "
          "/body/pose3d (each camera's whole chain, pairing and the 3-D solve)")


def main(argv: list[str] | None = None) -> int:
    """`python -m bench.pose3d [accuracy] [prior] [graph]` (default accuracy and graph)."""
    if argv and argv[0] in ("-h", "--help"):
        print(f"usage: python -m bench.pose3d [accuracy] [prior] [graph]  (default accuracy and graph)\n\n{__doc__}")
        return 0
    parts = argv or ["accuracy", "graph"]
    unknown = [a for a in parts if a not in ("accuracy", "prior", "graph")]
    if unknown:
        print(f"error: unknown part {unknown[0]!r} (accuracy, prior, graph)", file=sys.stderr)
        return 2
    if "accuracy" in parts:
        bench_pose3d()
    if "prior" in parts:
        bench_prior()
    if "graph" in parts:
        bench_graph()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
