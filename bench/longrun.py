"""Long sessions: resident memory of every node at 1 000, 10 000 and 100 000 frames of one run.

    python -m bench.longrun [--frames 100000] [--at 1000,10000,100000]

The fake camera plays lossless with render off (the fastest graph: about 60
frames a second on two cores, so 100 000 frames take about half an hour). At
each mark (the capture's frame count, from /stats) the resident size of every
node process is read from /proc (VmRSS; RssAnon, the heap, is where a leak
shows). A node is flat when its RSS at the last mark is within 5 % of its RSS at
10 000 frames (or the second mark). Recording is off: session.mcap grows with the
run by design (and `record_split:` is the answer to that).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zmq

ROOT = Path(__file__).resolve().parent.parent
FLAT = 0.05


def _nodes(launcher: int) -> dict[str, int]:
    from bench.chaos import _children

    return _children(launcher)


def _memory_mb(pid: int) -> tuple[float, float]:
    """(VmRSS, RssAnon) of a process, MB."""
    values = {}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "RssAnon"):
                values[key] = int(rest.split()[0]) / 1024
    except OSError:
        return 0.0, 0.0
    return values.get("VmRSS", 0.0), values.get("RssAnon", 0.0)


def measure(frames: int, marks: list[int], out: Path) -> tuple[dict[int, dict[str, tuple[float, float]]], float]:
    """{mark: {node: (rss, anon)}}, and the run's wall time."""
    from launch.tools import _subscribe, load_graph

    logs = out / "logs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "launch", "full_body.yaml", f"out:={out}", f"frames:={frames}", "render:=false",
         "--quiet", "--log-dir", str(logs)], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    rows: dict[int, dict[str, tuple[float, float]]] = {}
    started = time.monotonic()
    try:
        while not (logs / "graph.json").is_file() and proc.poll() is None:
            time.sleep(0.2)
        sub = _subscribe(load_graph(logs / "graph.json"), "/stats")
        poller = zmq.Poller()
        for s in sub.sockets:
            poller.register(s, zmq.POLLIN)
        pending = sorted(marks)
        while pending and proc.poll() is None:
            for sock, _ in poller.poll(200):
                for env in sub.receive(sock):
                    msg = env.message
                    if msg is None or msg.node != "capture" or not pending or msg.handled < pending[0]:
                        continue
                    mark = pending.pop(0)
                    rows[mark] = {name: _memory_mb(pid) for name, pid in sorted(_nodes(proc.pid).items())}
                    print(f"  {msg.handled} frames after {time.monotonic() - started:.0f} s", flush=True)
        sub.close()
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=60)
    return rows, time.monotonic() - started


def table(rows: dict[int, dict[str, tuple[float, float]]]) -> tuple[str, list[str]]:
    """The memory rows, and the nodes that are not flat from the second mark on."""
    marks = sorted(rows)
    nodes = sorted({n for r in rows.values() for n in r})
    lines = [f"{'node':<12}" + "".join(f" {f'RSS@{m}':>12}" for m in marks) + "".join(
        f" {f'anon@{m}':>12}" for m in marks) + f" {'growth':>8}"]
    grew = []
    for n in nodes:
        rss = [rows[m].get(n, (0.0, 0.0))[0] for m in marks]
        anon = [rows[m].get(n, (0.0, 0.0))[1] for m in marks]
        base = rss[1] if len(rss) > 2 else rss[0]
        growth = (rss[-1] - base) / base if base else 0.0
        if growth > FLAT:
            grew.append(n)
        lines.append(f"{n:<12}" + "".join(f" {v:>9.1f} MB" for v in rss) + "".join(f" {v:>9.1f} MB" for v in anon)
                     + f" {100 * growth:>7.1f}%")
    return "\n".join(lines), grew


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.longrun", description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--at", default="1000,10000,100000", help="marks (frames), comma-separated")
    ns = ap.parse_args(argv)
    try:
        marks = sorted({min(int(x), ns.frames) for x in ns.at.split(",") if x.strip()})
    except ValueError:
        print(f"error: --at {ns.at!r}: give frame counts, e.g. 1000,10000,100000", file=sys.stderr)
        return 2
    if ns.frames <= 0 or not marks or marks[0] <= 0:
        print("error: --frames and --at take positive frame counts", file=sys.stderr)
        return 2
    print(f"long run: {ns.frames} frames, fake camera lossless, render off; memory at {marks}", flush=True)
    with tempfile.TemporaryDirectory(prefix="emc-longrun-") as tmp:
        rows, wall = measure(ns.frames, marks, Path(tmp))
    if sorted(rows) != marks:
        print(f"error: the run ended before the marks {sorted(set(marks) - set(rows))}", file=sys.stderr)
        return 1
    text, grew = table(rows)
    print(text)
    base = marks[1 if len(marks) > 2 else 0]
    verdict = f"NOT flat (> {100 * FLAT:.0f} %): {', '.join(grew)}" if grew else \
        f"every node flat within {100 * FLAT:.0f} % from {base} frames on"
    print(f"{ns.frames} frames in {wall:.0f} s; {verdict}")
    return 1 if grew else 0


if __name__ == "__main__":
    sys.exit(main())
