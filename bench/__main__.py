"""Benchmarks (not tests): `python -m bench [transport|vision|render|pipeline|accuracy|dora ...]`, default all.

Every table is measured side by side in one run on this machine; ratios are
computed from those same numbers. `make bench` runs them all.
"""

from __future__ import annotations

import importlib
import inspect
import json
import multiprocessing as mp
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from bench import print_table as _table

ROOT = Path(__file__).resolve().parent.parent
SEED = ROOT.parent / "shared" / "seed"



def _cpu() -> float:
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


# -- transport ------------------------------------------------------------------------
def _subscriber(endpoint: str, delivery: str, n: int, conn, borrow: bool = False) -> None:
    import zmq

    from graph.transport import Subscriber

    sub = Subscriber("b", "/b", [endpoint], delivery, zmq.Context.instance(), borrow=borrow)
    conn.send("ready")
    lat, got, cpu0 = [], 0, None
    while not sub.ended:
        if sub.socket.poll(1000):
            for env in sub.receive():
                if env.message is None:
                    continue
                if cpu0 is None:
                    cpu0 = _cpu()
                lat.append((time.time_ns() - env.message.header.stamp_ns) / 1e6)
                got += 1
    conn.send((lat, got, (_cpu() - (cpu0 or _cpu())) / max(got, 1) * 1e3))


def _hop(transport: str, delivery: str, payload: str, n: int, paced: bool, borrow: bool = False) -> list[object]:
    import zmq

    from graph.transport import Publisher
    from messages import BodyPose, Header, Image, MemberPose

    tmp = tempfile.mkdtemp(prefix="emcb-")
    if transport == "ipc":
        eps = {"reliable": f"ipc://{tmp}/r", "latest": f"ipc://{tmp}/l"}
    else:
        import socket

        ports = []
        for _ in range(2):
            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))
                ports.append(s.getsockname()[1])
        eps = {"reliable": f"tcp://127.0.0.1:{ports[0]}", "latest": f"tcp://127.0.0.1:{ports[1]}"}
    pub = Publisher("/b", eps, zmq.Context.instance())
    parent, child = mp.Pipe()
    proc = mp.get_context("fork").Process(target=_subscriber, args=(eps[delivery], delivery, n, child, borrow))
    proc.start()
    parent.recv()
    pub.wait_for_subscribers({delivery: 1}, 10)
    frame = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    members = [MemberPose(name=f"m{i}", abs_deg=1.0, rel_deg=1.0, conf=1.0) for i in range(8)]
    cpu0, t0 = _cpu(), time.perf_counter()
    for i in range(n):
        header = Header(seq=i, stamp_ns=time.time_ns())
        if payload == "VGA frame":
            pub.publish(Image(header=header, data=frame))
        else:
            pub.publish(BodyPose(header=header, root=(1.0, 2.0), members=members))  # ~1 KB of JSON
        if paced:
            time.sleep(0.002)
    wall = time.perf_counter() - t0
    cpu_pub = (_cpu() - cpu0) / n * 1e3
    pub.end_of_stream()
    lat, got, cpu_sub = parent.recv()
    proc.join()
    pub.close()
    p50, p99 = np.percentile(lat, [50, 99]) if lat else (float("nan"),) * 2
    rate = n / wall if not paced else float("nan")
    mode = delivery + (", borrowed" if borrow else "")
    return [transport, mode, payload, got, f"{p50:.3f}", f"{p99:.3f}", f"{cpu_pub:.3f}", f"{cpu_sub:.3f}",
            "-" if paced else f"{rate:.0f}"]


def bench_transport() -> None:
    rows = []
    for transport in ("ipc", "tcp"):
        for delivery in ("reliable", "latest"):
            for payload in ("VGA frame", "1 KB pose"):
                rows.append(_hop(transport, delivery, payload, 400, paced=True))
    for delivery in ("reliable", "latest"):  # read in place, as segment and components read (bench/dora.py: the anchor)
        rows.append(_hop("ipc", delivery, "VGA frame", 400, paced=True, borrow=True))
    _table("transport: one hop, paced at ~400/s (latency = publish to handled, CPU per message per side)",
           ["transport", "delivery", "payload", "received", "p50 ms", "p99 ms", "pub cpu ms", "sub cpu ms", "-"], rows)
    rows = [_hop(t, "reliable", "VGA frame", 3000, paced=False) for t in ("ipc", "tcp")]
    _table("transport: lossless throughput, as fast as possible (targets: p50 <= 0.7 ms paced, >= 2000 VGA/s)",
           ["transport", "delivery", "payload", "received", "p50 ms", "p99 ms", "pub cpu ms", "sub cpu ms", "frames/s"],
           rows)


# -- vision ---------------------------------------------------------------------------
def _ms(fn, repeat: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat * 1e3


def _best_ms(fn, repeat: int = 40, runs: int = 7) -> float:
    """Best of several runs: this shared 2-core machine varies by +-20% from run to run."""
    return min(_ms(fn, repeat) for _ in range(runs))


def bench_vision() -> None:
    from body.model import load_body
    from nodes.capture.sources import SyntheticSource
    from nodes.capture.synthetic import PRESETS
    from nodes.components.core import biggest, extract_markers, find_components, oriented_box
    from nodes.segment.core import LabelLut, draw_to_labels, load_table, method1, method2_filter, seed_hsv

    cv2.setNumThreads(1)
    table = load_table("seed")
    body = load_body("full_body")
    frame = SyntheticSource(body, "wave", 30, 640, 480, PRESETS["studio"], 0).read().image
    keep = {i: n + 1 for i, (c, n) in enumerate(((f.colour, body.marker_counts().get(f.colour, 0))
                                                   for f in table.filters), start=1)}
    lut = LabelLut(table)
    labels = lut(frame)

    def per_colour_cc(lab: np.ndarray) -> list:
        out = []
        for i in range(1, len(table.filters) + 1):
            out.append(cv2.connectedComponentsWithStats((lab == i).astype(np.uint8), connectivity=8))
        return out

    hsv = seed_hsv(frame)
    comps = find_components(labels, 40)
    kept = biggest(comps, keep)
    t_hsv = _best_ms(lambda: seed_hsv(frame), 10)
    t_filter2 = _best_ms(lambda: draw_to_labels(method2_filter(*hsv, table), table), 10)
    t1 = time.perf_counter()
    method1(frame, table)
    t_method1 = (time.perf_counter() - t1) * 1e3
    t_cc_seed = _best_ms(lambda: per_colour_cc(labels), 10)
    t_cc = _best_ms(lambda: find_components(labels, 40), 20)
    t_big = _best_ms(lambda: biggest(comps, keep), 50)
    t_box = _best_ms(lambda: [oriented_box(c, table.colours[c.label - 1], r) for r, c in kept], 30)
    t_lut = _best_ms(lambda: lut(frame), 20)
    seed_ms = [5, 4, 13, 9, 7]
    rows = [
        ["HSV conversion", seed_ms[0], f"{t_method1:.0f} (scan incl. filter)", f"{t_hsv:.2f}", "0 (in the LUT)"],
        ["filtering image", seed_ms[1], "-", f"{t_filter2:.2f}", f"{t_lut:.2f}"],
        ["all connected components", seed_ms[2], "-", f"{t_cc_seed:.2f} (per colour)", f"{t_cc:.2f}"],
        ["biggest components", seed_ms[3], "-", f"{t_big:.3f}", f"{t_big:.3f}"],
        ["oriented boxes", seed_ms[4], "-", f"{t_box:.2f}", f"{t_box:.2f}"],
    ]
    m2_total = t_hsv + t_filter2 + t_cc_seed + t_big + t_box
    all3 = {c: 3 for c in table.colours}
    prod_total = _best_ms(lambda: extract_markers(lut(frame), table.colours, all3, 40))
    rows.append(["total", sum(seed_ms), f"{t_method1:.0f}+", f"{m2_total:.2f}", f"{prod_total:.2f}"])
    _table("vision per VGA frame, ms, single thread (seed: 2010 Core 2 Duo)",
           ["stage", "seed 2010", "method 1 (Python scan)", "method 2 (OpenCV)", "production"], rows)
    print(f"production segment+components: {prod_total:.2f} ms (target <= 2.0); "
          f"{m2_total / prod_total:.1f}x faster than method 2 with per-colour components (target >= 5x)")
    others = {"seed's real frame": cv2.imread(str(SEED / "images" / "real_markers_frame.png")),
              "plain synthetic": SyntheticSource(body, "wave", 30, 640, 480, PRESETS["plain"], 0).read().image}
    _table("production segment+components on other VGA frames, ms (best of 7 runs)", ["frame", "segment", "total"],
           [[name, f"{_best_ms(lambda f=f: lut(f)):.2f}",
             f"{_best_ms(lambda f=f: extract_markers(lut(f), table.colours, all3, 40)):.2f}"]
            for name, f in others.items() if f is not None])


# -- render ---------------------------------------------------------------------------
def bench_render() -> None:
    from body.model import forward_kinematics, load_body
    from nodes.render.renderer import CharacterRenderer

    body = load_body("full_body")
    rows = []
    for character in ("gingy", "cylinders", "seed_gingy"):
        r = CharacterRenderer(body, character, 640, 480)
        poses = [forward_kinematics(body, {"upper_arm_left": -160 + i, "forearm_left": i}) for i in range(60)]
        segs = [{n: (s.joint, s.abs_deg) for n, s in p.items()} for p in poses]
        ms = _ms(lambda r=r, segs=segs: [r.render(s) for s in segs], 3) / len(segs)
        rows.append([character, r.triangles, f"{ms:.2f}", f"{1000 / ms:.0f}"])
        r.release()
    _table("render 640x480 on this machine's GL (target >= 100 frames/s for the default character)",
           ["character", "triangles", "ms/frame", "frames/s"], rows)


# -- pipeline -------------------------------------------------------------------------
def _launch(args: list[str], out: Path) -> dict:
    r = subprocess.run([sys.executable, "-m", "launch", "full_body.yaml", f"out:={out}", *args, "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(r.stdout[-2000:] + r.stderr[-2000:])
    return json.loads((out / "summary.json").read_text())


def _single_process(frames: int, width: int = 640, height: int = 480, body_name: str = "full_body",
                    spurious: int = 0, stages: dict[str, float] | None = None,
                    pace_s: float = 0.0) -> float:
    """Frames/s of capture -> segment -> components -> skeleton (solve, relative angles, motion.csv and
    motion.bvh: the skeleton node's work) run one after another in this process;
    `stages` (if given) gets ms per frame of each stage and the markers found per frame; with `pace_s`
    each frame waits that long first (as a live camera makes it), and `stages` also gets the p50/p99 of
    segment -> skeleton per frame: what one process with no messaging at all takes per live frame."""
    from body.model import load_body, relative_from_absolute
    from nodes.capture.sources import SyntheticSource
    from nodes.capture.synthetic import PRESETS
    from nodes.components.node import make_finder
    from nodes.segment.core import LabelLut, RoomModel, load_table
    from nodes.skeleton.core import SkeletonSolver
    from nodes.skeleton.export import MotionFiles

    cv2.setNumThreads(1)
    body, table = load_body(body_name), load_table("seed")
    lut, room, solver = LabelLut(table), RoomModel(), SkeletonSolver(body)
    find = make_finder(body, table.colours)  # the components node's own: both sides do the same work
    realism = PRESETS["plain"].model_copy(update={"spurious": spurious})
    src = SyntheticSource(body, "wave", 30, width, height, realism, 0)
    files = MotionFiles(Path(tempfile.mkdtemp(prefix="emc-single-")), body)
    spent = {"capture": 0.0, "segment + components": 0.0, "skeleton": 0.0, "markers": 0.0}
    chain: list[float] = []
    t0 = time.perf_counter()
    for i in range(frames):
        if pace_s:
            time.sleep(pace_s)
        t = time.perf_counter()
        f = src.read()
        t1 = time.perf_counter()
        boxes = find(lut(f.image), room.update(f.image))
        t2 = time.perf_counter()
        sol = solver.solve(boxes, int(i * 1e9 / 30))
        t3 = time.perf_counter()  # where the skeleton node publishes the pose: its latency ends here
        files.write(i, int(i * 1e9 / 30), 30.0, height, sol, relative_from_absolute(body, sol.abs_deg))
        t4 = time.perf_counter()
        spent["capture"] += t1 - t
        spent["segment + components"] += t2 - t1
        spent["skeleton"] += t4 - t2
        spent["markers"] += len(boxes) * 1e-3
        chain.append((t3 - t1) * 1e3)
    rate = frames / (time.perf_counter() - t0)
    files.close()
    shutil.rmtree(files.out)
    if stages is not None:
        stages.update({k: v / frames * 1e3 for k, v in spent.items()})
        stages["chain_p50"], stages["chain_p99"] = (float(x) for x in np.percentile(chain, [50, 99]))
    return rate


ROUNDS = 7  # of graph and single process in turns: this shared machine's speed drifts 20-30 % within seconds


def bench_pipeline() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="emc-bench-"))
    n = 600
    # the ratio is taken within each round, and the median round reported
    rounds = []
    for r in range(ROUNDS):
        warm: dict[str, float] = {}
        single = _single_process(n, stages=warm) if r % 2 else 0.0  # which goes first alternates too
        graph = _launch(["render:=false", "evaluate:=false", f"frames:={n}"], tmp / f"a{r}")  # the four alone
        single = single or _single_process(n, stages=warm)
        rounds.append((graph["nodes"]["skeleton"]["fps"], single, graph, warm))
    rounds.sort(key=lambda x: x[0] / x[1])
    rate, single, graph, warm = rounds[len(rounds) // 2]  # the median round
    full = _launch([f"frames:={n}", "record:=true"], tmp / "b")
    live = _launch(["realtime:=true", "frames:=300"], tmp / "c")
    rows = [
        ["offline, capture -> skeleton only (lossless)", f"{rate:.0f}", f"{graph['wall_s']:.1f}"],
        ["single process, same four cores", f"{single:.0f}", "-"],
        ["offline, render + record on", f"{full['nodes']['skeleton']['fps']:.0f}", f"{full['wall_s']:.1f}"],
    ]
    _table(f"pipeline throughput, {n} VGA frames of the fake camera, median of {ROUNDS} rounds by ratio "
           "(targets >= 250, >= 1.5x single, >= 90)", ["run", "frames/s", "wall s"], rows)
    render = full["nodes"]["render"]
    print(f"graph / single process = {rate / single:.2f}x (the {ROUNDS} rounds: "
          f"{', '.join(f'{g:.0f}/{s_:.0f} = {g / s_:.2f}x' for g, s_, _, _ in rounds)}); with render on, the render "
          f"node drew {render['fps'] * n / max(render['frames_in'], 1):.0f} frames/s (lossless: the graph runs "
          "at its pace)")
    cpu = {k: v["cpu_ms_per_frame"] or 0.0 for k, v in graph["nodes"].items()}
    alone = {k: warm[k] for k in ("capture", "segment + components", "skeleton")}
    print(f"CPU per frame, graph (all threads of each process): {sum(cpu.values()):.2f} ms "
          f"({', '.join(f'{k} {v:.2f}' for k, v in cpu.items())}); the same cores alone: "
          f"{sum(alone.values()):.2f} ms ({', '.join(f'{k} {v:.2f}' for k, v in alone.items())}). Two cores "
          f"give 1.5x only if the graph's overhead is at most a third of the work")
    lrows = [[name, n_["frames_in"], n_["dropped"], f"{n_.get('arrival_ms_p50', 0):.2f}",
              f"{n_['latency_ms_p50'] or 0:.2f}", f"{n_['latency_ms_p99'] or 0:.2f}",
              f"{n_['cpu_ms_per_frame'] or 0:.2f}", f"{n_['rss_mb']:.0f}", f"{n_['pss_mb']:.0f}"]
             for name, n_ in live["nodes"].items()]
    paced: dict[str, float] = {}
    _single_process(150, stages=paced, pace_s=1 / 30)
    lrows.append(["(one process, no messages: segment -> skeleton paced at 30 fps)", 150, 0, "0.00",
                  f"{paced['chain_p50']:.2f}", f"{paced['chain_p99']:.2f}", "-", "-", "-"])
    _table("live, realtime:=true at 30 fps: latency from capture to the handler's start (arrival) and to the "
           "node's output (targets: pose p50 <= 5, p99 <= 10; render p50 <= 20)",
           ["node", "in", "dropped", "arrival p50", "lat p50 ms", "lat p99 ms", "cpu ms/msg", "rss MB", "pss MB"],
           lrows)
    print(f"the last row is the floor of this machine: the same three cores, paced like a camera, in one process "
          f"take {paced['chain_p50']:.2f} ms (p50) per frame, back to back {warm['segment + components'] + warm['skeleton']:.2f}"
          " ms (caches go cold between frames)")
    print(f"superseded frames skipped: {sum(v['dropped'] for v in live['nodes'].values())}; stale frames processed: 0 "
          "by construction (a latest-delivery read drains to the newest sample first; tests/test_supervisor.py)")
    print(f"total resident: {sum(v['pss_mb'] for v in live['nodes'].values()):.0f} MB proportional (shared pages "
          f"counted once), {sum(v['rss_mb'] for v in live['nodes'].values()):.0f} MB summed peak RSS (target <= 1024)")
    srows = []
    for w, h in ((320, 240), (640, 480), (1280, 720)):
        st: dict[str, float] = {}
        rate = _single_process(120, w, h, stages=st)
        srows.append([f"{w}x{h}", f"{st['capture']:.2f}", f"{st['segment + components']:.2f}",
                      f"{st['skeleton']:.2f}", f"{rate:.0f}"])
    _table("cost with resolution (single process, ms per frame)",
           ["size", "capture", "segment + components", "skeleton", "frames/s"], srows)
    mrows = []
    for body_name, spurious in (("upper_body", 0), ("full_body", 0), ("full_body", 2), ("full_body", 4)):
        st = {}
        rate = _single_process(120, body_name=body_name, spurious=spurious, stages=st)
        mrows.append([body_name, spurious, f"{st['markers']:.1f}", f"{st['segment + components']:.2f}",
                      f"{st['skeleton']:.2f}", f"{rate:.0f}"])
    _table("cost with the number of markers (VGA, single process, ms per frame; spurious = extra blobs of "
           "marker colours in the scene)",
           ["body", "spurious", "markers/frame", "segment + components", "skeleton", "frames/s"], mrows)


# -- accuracy -------------------------------------------------------------------------
def bench_accuracy() -> None:
    """The corpus (real motion capture over real photographs, decoded video), then the fake camera's presets."""
    from bench.accuracy import bench_corpus

    clips = [c for c in os.environ.get("CLIPS", "").split(",") if c]
    bench_corpus(_table, clips or None)
    bench_accuracy_presets()


def bench_accuracy_presets() -> None:
    from body.bvh import BvhWriter
    from body.model import load_body
    from nodes.capture.motions import SCRIPTED, Motion
    from nodes.capture.synthetic import PRESETS
    from tests.test_skeleton import run_clip

    body = load_body("full_body")
    # a BVH file made of two motions (legs walking, arms waving), read back by the fake camera
    bvh = Path(tempfile.mkdtemp()) / "walk_and_wave.bvh"
    legs, arms, w = Motion("walk", body), Motion("wave", body), BvhWriter(bvh, body, 1 / 30, 480)
    for i in range(150):
        lp, ap = legs.pose(i / 30), arms.pose(i / 30)
        absd = {n: (ap if "arm" in n else lp).abs_deg[n] for n in body.members}
        rel = {n: (absd[n] - absd[body.members[n].father]) if body.members[n].father else absd[n]
               for n in body.members}
        w.write(lp.root, rel)
    w.close()
    rows, per_member = [], {}
    for preset in ("plain", "studio"):
        for motion in [*[k for k in SCRIPTED if k != "still"], str(bvh)]:
            r = run_clip(motion, PRESETS[preset], frames=150)
            name = "bvh:" + Path(motion).name if motion.endswith(".bvh") else motion
            rows.append([preset, name, r["mean_deg"], r["p95_deg"], r["max_deg"], r["identity_swaps"],
                         r["frames_member_missing"], r["occluded_max_deg"] or "-"])
            for member, m in r["members"].items():
                per_member.setdefault(member, {}).setdefault(preset, []).append(m)
    _table("accuracy vs fake-camera truth, 150 frames each, degrees (targets plain mean <= 1, p95 <= 3; "
           "studio <= 2.5, <= 6; 0 swaps; occluded <= 20)",
           ["preset", "motion", "mean", "p95", "max", "swaps", "missing", "occluded max"], rows)
    mrows = []
    for member, by in per_member.items():
        row: list[object] = [member]
        for preset in ("plain", "studio"):
            ms = by.get(preset, [])
            row += [f"{np.mean([m['mean'] for m in ms]):.2f}", f"{max(m['p95'] for m in ms):.2f}",
                    sum(m["missing"] for m in ms)]
        mrows.append(row)
    _table("per member over all clips: mean of the clip means, worst clip p95, frames missing",
           ["member", "plain mean", "plain p95", "missing", "studio mean", "studio p95", "missing"], mrows)


def _module(name: str) -> Callable[[], None]:
    """A benchmark that lives in a module of its own (bench/NAME.py, `main()`), run as a section."""
    def run() -> None:
        main = importlib.import_module(f"bench.{name}").main
        main([]) if inspect.signature(main).parameters else main()  # its defaults, not this command line
    return run


SECTIONS = {"transport": bench_transport, "vision": bench_vision, "render": bench_render,
            "pipeline": bench_pipeline, "accuracy": bench_accuracy,
            **{name: _module(name) for name in ("cameras", "pose3d", "foxglove", "dora")}}
# long ones, run by name only: `make bench ARGS="chaos longrun"`, `make bench ARGS=hosts`
EXTRA = {name: _module(name) for name in ("chaos", "longrun", "hosts")}  # hosts: as root (network namespaces)


ABOUT = {  # what each section measures, for --help
    "transport": "one hop of our Publisher/Subscriber: latency and throughput, ipc and tcp",
    "vision": "segment and components on fake-camera frames: ms per frame, per method",
    "render": "the moderngl character and overlay on Mesa: ms per frame",
    "pipeline": "the graph offline and live: frames/s, latency per node, CPU and memory",
    "accuracy": "the corpus (real motion capture over photographs), then the fake camera's presets",
    "cameras": "camera calibration on the fake rig's board images: RMS, position and rotation errors",
    "pose3d": "3-D member directions on the fake rig, plain and realistic takes",
    "foxglove": "the Foxglove views and the live bridge",
    "dora": "the anchor: one hop of ours against dora-rs 1.1, side by side",
    "chaos": "(by name only) SIGSTOP/SIGKILL told to a lossless run, then its checks",
    "longrun": "(by name only) resident memory at 1 000, 10 000 and 100 000 frames",
    "hosts": "(by name only, as root) graphs across hosts in network namespaces",
}


def usage() -> str:
    width = max(map(len, ABOUT))
    lines = [f"  {name:<{width}}  {text}" for name, text in ABOUT.items()]
    return ("usage: python -m bench [SECTION ...]   (make bench ARGS=\"SECTION ...\"; none: every section but "
            "the last three)\n\nsections:\n" + "\n".join(lines) + "\n\nTables go to stdout, measured side by "
            "side in one run; `make bench-accuracy` is `python -m bench accuracy`.")


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help", "help") for a in argv):
        print(usage())
        return 0
    names = argv or list(SECTIONS)
    every = {**SECTIONS, **EXTRA}
    unknown = [n for n in names if n not in every]
    if unknown:
        print(f"error: unknown benchmark {unknown[0]!r} (choose from {', '.join(every)})", file=sys.stderr)
        return 2
    print(f"# EasyMocap benchmarks ({time.strftime('%Y-%m-%d %H:%M')}, {mp.cpu_count()} cores)")
    for n in names:
        every[n]()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
