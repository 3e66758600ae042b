"""Benchmark of the Foxglove views and the live bridge: `python -m bench.foxglove` (tables on stdout).

* What each view costs to build, per message, for a plain and a `hard` fake-camera frame, beside the other
  ways a camera view could be written (the measurement behind JPEG by default).
* The render + record graph (`full_body.yaml record:=true`) with and without the views, in alternating
  rounds (this shared machine drifts 20-30 % within seconds): frames/s and the log's size.
* Live (`realtime:=true`, 30 fps), capture -> /body/pose latency p50 (the skeleton node's, as summary.json
  has it) without the bridge and with it, a client of the Foxglove protocol subscribed to every channel.
"""

from __future__ import annotations

import json
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import cv2

from bench import print_table as _table

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = ROOT / "launch" / "full_body.yaml"
RECORD_PARAMS = "params: {path: $(var out)/session.mcap}"  # the record node's line in full_body.yaml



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
    without.write_text(text.replace(RECORD_PARAMS, RECORD_PARAMS[:-1] + ", foxglove: false}"))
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


def _watch(port: int, seconds: float, counts: dict[str, int]) -> threading.Thread:
    """A Foxglove client subscribed to every channel of the bridge, in a thread (as the app would be)."""
    from tests.foxglove_client import FoxgloveClient

    def run() -> None:
        client = FoxgloveClient(f"ws://127.0.0.1:{port}", None, connect_within_s=60)
        for m in client.messages(seconds):
            counts[m.topic] = counts.get(m.topic, 0) + 1
        client.close()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def bench_live(rounds: int = 3, frames: int = 300) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="emc-fox-live-"))
    runs: dict[str, list[dict]] = {"without bridge": [], "with bridge + client": []}
    received: list[int] = []
    for r in range(rounds):
        order = ["without bridge", "with bridge + client"]
        for name in order if r % 2 == 0 else order[::-1]:
            args = ["realtime:=true", f"frames:={frames}", "render:=true"]
            during = None
            counts: dict[str, int] = {}
            if name != "without bridge":
                port = _free_port()
                args.append(f"foxglove:={port}")
                during = lambda port=port, counts=counts: _watch(port, frames / 30 + 5, counts).join(frames / 30 + 70)  # noqa: E731
            s = _launch(LAUNCH, tmp / f"{name[:4]}{r}", args, during)
            runs[name].append(s["nodes"]["skeleton"])
            if counts:
                received.append(counts.get("/foxglove/camera/image", 0))
    rows = [[name, ", ".join(f"{n['latency_ms_p50']:.2f}" for n in v),
             f"{statistics.median(n['latency_ms_p50'] for n in v):.2f}",
             f"{statistics.median(n['latency_ms_p99'] for n in v):.2f}", sum(n["dropped"] for n in v)]
            for name, v in runs.items()]
    _table(f"live, realtime:=true, {frames} frames at 30 fps, render on: capture -> /body/pose latency, "
           f"{rounds} alternating rounds (target: the bridge costs nothing measurable)",
           ["run", "p50 ms per round", "p50 median", "p99 median", "frames skipped"], rows)
    print(f"the client received {', '.join(map(str, received))} camera images of {frames} per round "
          "(the bridge is `latest`: it skips frames when busy, the graph does not wait for it)")


def main() -> int:
    print(f"# EasyMocap Foxglove benchmarks ({time.strftime('%Y-%m-%d %H:%M')}); numbers on a shared 2-core "
          "machine are noisy: compare within a table")
    bench_views()
    bench_recording()
    bench_live()
    return 0


if __name__ == "__main__":
    sys.exit(main())
