"""Benchmark of the Foxglove views and the live bridge: `python -m bench.foxglove` (tables on stdout).

* What each view costs to build, per message, for a plain and a `hard` fake-camera frame, beside the other
  ways a camera view could be written (the measurement behind JPEG by default).
* The render + record graph (`full_body.yaml record:=true`) with and without the views, in alternating
  rounds (this shared machine drifts 20-30 % within seconds): frames/s and the log's size.
* Live (`realtime:=true`, 30 fps, render on), capture -> /body/pose latency p50 and p99 (the skeleton node's, as
  summary.json has it) without the bridge, with it and no client, and with a client of the Foxglove protocol
  subscribed to every channel (a process of its own at nice 19, as a viewer beside a live capture should run),
  in rounds whose order rotates; the per-round difference to the run without the bridge, its median; what the
  bridge's CPU costs a frame and how many camera images reached the client.
"""

from __future__ import annotations

import functools
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2

from bench import print_table as _table

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = ROOT / "launch" / "full_body.yaml"
RECORD_PARAMS = "params: {path: $(var out)/session.mcap"  # the record node's params in full_body.yaml begin so



def _best_ms(fn: Callable[[], object], repeat: int = 30, runs: int = 5) -> float:
    fn()
    best = float("inf")
    for _ in range(runs):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - t0) / repeat * 1e3)
    return best


def _view_rows(preset: str) -> list[list[object]]:
    import zstandard

    from body.model import load_body
    from messages import Header, Image, LabelImage, MarkerSet, encode
    from messages.codec import pack
    from messages.foxglove import image_view, labels_view, markers_view, scene_view, skeleton_view
    from nodes.capture.sources import SyntheticSource
    from nodes.capture.synthetic import PRESETS
    from nodes.components.node import make_finder
    from nodes.segment.core import LabelLut, load_table
    from nodes.skeleton.core import SkeletonSolver
    from nodes.skeleton.node import pose_message

    body, table = load_body("full_body"), load_table("seed")
    zstd = zstandard.ZstdCompressor(level=1)
    frame = SyntheticSource(body, "wave", 30, 640, 480, PRESETS[preset], 0).read().image
    labels = LabelLut(table)(frame)
    header = Header(seq=0, stamp_ns=0)
    img = Image(header=header, data=frame)
    lab = LabelImage(header=header, colours=table.colours, data=labels)
    boxes = make_finder(body, table.colours)(labels)
    marks = MarkerSet(header=header, width=640, height=480, boxes=boxes)
    pose = pose_message(body, marks, SkeletonSolver(body).solve(boxes, 0))
    cases = [
        ("ours: camera, zstd frames (lossless)", lambda: zstd.compress(pack(encode("/camera/image", img)))),
        ("camera view, JPEG q90 (default)", lambda: image_view("/v", img)),
        ("camera view, RawImage (raw)", lambda: image_view("/v", img, "raw")),
        ("camera as PNG (level 1, lossless)", lambda: cv2.imencode(".png", frame, [cv2.IMWRITE_PNG_COMPRESSION, 1])[1]),
        ("ours: labels, zstd frames", lambda: zstd.compress(pack(encode("/segment/labels", lab)))),
        ("labels view, palette PNG", lambda: labels_view("/v", lab)),
        ("markers view (ImageAnnotations)", lambda: markers_view("/v", marks)),
        ("skeleton view (ImageAnnotations)", lambda: skeleton_view("/v", pose)),
        ("3-D view (SceneUpdate)", lambda: scene_view("/v", pose)),
    ]
    rows: list[list[object]] = []
    for name, fn in cases:
        out = fn()
        size = len(getattr(out, "data", out))
        rows.append([preset, name, f"{_best_ms(fn, 10 if 'PNG (' in name else 30):.3f}", f"{size / 1e3:.1f}"])
    return rows


def bench_views() -> None:
    cv2.setNumThreads(1)
    _table("Foxglove views: build cost per message (VGA, one thread, best of 5) and bytes written",
           ["frame", "what", "ms", "KB"], _view_rows("plain") + _view_rows("hard"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _launch(launch_file: Path, out: Path, args: list[str], during: Callable[[], None] | None = None) -> dict:
    proc = subprocess.Popen([sys.executable, "-m", "launch", str(launch_file), f"out:={out}", *args, "--quiet"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if during is not None:
        during()
    stdout, stderr = proc.communicate(timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(stdout[-2000:] + stderr[-2000:])
    return json.loads((out / "summary.json").read_text())


def bench_recording(rounds: int = 5, frames: int = 450) -> None:
    text = LAUNCH.read_text()
    if RECORD_PARAMS not in text:
        raise RuntimeError(f"{LAUNCH}: the record node's `{RECORD_PARAMS}` line changed; update bench/foxglove.py")
    tmp = Path(tempfile.mkdtemp(prefix="emc-fox-"))
    without = tmp / "full_body_no_views.yaml"  # the same graph, its recorder writing our channels only
    without.write_text(text.replace(RECORD_PARAMS, "params: {foxglove: false, path: $(var out)/session.mcap"))
    runs: dict[str, list[tuple[float, float]]] = {"with views": [], "without": []}
    for r in range(rounds):
        order = [("with views", LAUNCH), ("without", without)]
        for name, f in order if r % 2 == 0 else order[::-1]:  # which goes first alternates
            out = tmp / f"{name[:4]}{r}"
            s = _launch(f, out, [f"frames:={frames}", "record:=true"])
            runs[name].append((s["nodes"]["skeleton"]["fps"], (out / "session.mcap").stat().st_size / 1e6))
    ratios = [w[0] / o[0] for w, o in zip(runs["with views"], runs["without"], strict=True)]
    rows = [[name, f"{statistics.median(f for f, _ in v):.1f}", ", ".join(f"{f:.0f}" for f, _ in v),
             f"{statistics.median(m for _, m in v):.1f}"] for name, v in runs.items()]
    _table(f"render + record graph, {frames} VGA frames of the fake camera, {rounds} alternating rounds "
           "(target: views cost <= 10 %)", ["recorder", "frames/s median", "rounds", "session.mcap MB"], rows)
    print(f"with / without, per round: {', '.join(f'{x:.2f}' for x in ratios)}; median "
          f"{statistics.median(ratios):.2f} ({(1 - statistics.median(ratios)) * 100:+.1f} % cost)")


CLIENT = """
import json, sys
from tests.foxglove_client import FoxgloveClient
client = FoxgloveClient(sys.argv[1], None, connect_within_s=60)
counts = {}
for m in client.messages(float(sys.argv[2])):
    counts[m.topic] = counts.get(m.topic, 0) + 1
client.close()
print(json.dumps(counts))
"""


def _watch(port: int, seconds: float) -> subprocess.Popen:
    """A Foxglove client subscribed to every channel of the bridge, in a process of its own at nice 19 (a
    viewer beside a live capture: the app itself should be run so too), its counts on stdout at the end."""
    return subprocess.Popen([sys.executable, "-c", CLIENT, f"ws://127.0.0.1:{port}", str(seconds)], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True, preexec_fn=lambda: os.nice(19))


LIVE_RUNS = ("without bridge", "bridge, no client", "bridge + client")


def bench_live(rounds: int = 5, frames: int = 300) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="emc-fox-live-"))
    runs: dict[str, list[dict]] = {name: [] for name in LIVE_RUNS}
    for r in range(rounds):
        for name in LIVE_RUNS[r % 3:] + LIVE_RUNS[:r % 3]:  # which goes first rotates
            args = ["realtime:=true", f"frames:={frames}", "render:=true"]
            client: list[subprocess.Popen] = []
            port = _free_port()
            if name != "without bridge":
                args.append(f"foxglove:={port}")
            watch = functools.partial(lambda c, p: c.append(_watch(p, frames / 30 + 5)), client, port)
            s = _launch(LAUNCH, tmp / f"{name[:6]}{r}", args, watch if name == "bridge + client" else None)
            row = dict(s["nodes"]["skeleton"])
            bridge = s["nodes"].get("foxglove")
            row["bridge_cpu_ms"] = bridge["cpu_ms_per_frame"] * bridge["frames_in"] / frames if bridge else None
            if client:
                out, _ = client[0].communicate(timeout=120)
                row["images"] = json.loads(out or "{}").get("/foxglove/camera/image", 0)
            runs[name].append(row)
    base = runs["without bridge"]

    def med(v: list[dict], key: str) -> str:
        vals = [n[key] for n in v if n.get(key) is not None]
        return f"{statistics.median(vals):.2f}" if vals else "-"

    def over_base(v: list[dict]) -> str:
        diffs = [n["latency_ms_p50"] - b["latency_ms_p50"] for n, b in zip(v, base, strict=True)]
        return "-" if v is base else f"{statistics.median(diffs):+.2f}"

    rows = [[name, ", ".join(f"{n['latency_ms_p50']:.2f}" for n in v), med(v, "latency_ms_p50"),
             med(v, "latency_ms_p99"), over_base(v), sum(n["dropped"] for n in v), med(v, "bridge_cpu_ms"),
             med(v, "images")] for name, v in runs.items()]
    _table(f"live, realtime:=true, {frames} frames at 30 fps, render on: capture -> /body/pose latency (the skeleton's), "
           f"{rounds} rounds, the order rotating (target: the bridge costs nothing measurable)",
           ["run", "p50 ms per round", "p50 median", "p99 median", "p50 - without, median of rounds",
            "frames skipped", "bridge CPU ms/frame", f"camera images the client got (of {frames})"], rows)


def main() -> int:
    print(f"# EasyMocap Foxglove benchmarks ({time.strftime('%Y-%m-%d %H:%M')}); numbers on a shared 2-core "
          "machine are noisy: compare within a table")
    bench_views()
    bench_recording()
    bench_live()
    return 0


if __name__ == "__main__":
    sys.exit(main())
