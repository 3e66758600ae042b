"""Anchor: one hop of ours against dora-rs 1.1, side by side (issue 21). `python -m bench dora`.

dora-rs is what a ROS-style Python user would pick for speed (shared-memory payloads, a Rust daemon), so it is
the anchor our hop is read against: the same payload (a 640x480x3 frame, or 1 KB), the same pacing (an
absolute schedule at 200 Hz and 30 Hz, a sleep to each tick), lossless and latest, latency from the sender's
clock just before it builds the sample to the receiver's handler (the sample received and decoded: ours an
`Image` or a `BodyPose` of ~1 KB, dora an Arrow array whose first bytes carry the stamp and the sequence
number), CPU per message of each process over the measured messages (dora's daemon too: the `dora run`
process, read from /proc). Rounds alternate which system goes first; each row gives the median round of each
and the ratio ours / dora (below 1: ours is quicker).

Both ends of ours are `graph.transport` as the graph's nodes use it: Publisher -> Subscriber over ipc with
the shared-memory ring, the subscriber borrowing (segment and components do): a lossless reader reads the
slot in place under its cursor, a latest reader reads it in place and asks its lease after the handler.
dora's VGA sender fills its shared-memory sample itself (`send_output_raw`, its zero-copy path); the 1 KB
one sends a `pyarrow` array (`send_output`). Lossless is dora's `queue_policy: backpressure`, latest its
`queue_size: 1` (drop the oldest).

dora-rs is installed by this bench into a virtual environment of its own (`runs/dora-venv`, from the package
registry: dora-rs and dora-rs-cli, whose wheel ships the `dora` binary with its daemon), never into the
project's. Where it cannot be installed or run, the table says why and ours is still measured.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench import print_table

ROOT = Path(__file__).resolve().parent.parent
DORA_VERSION = "1.1.0"
VENV = ROOT / "runs" / "dora-venv"
RATES = (200, 30)
COUNTS = {200: (50, 400), 30: (20, 150)}  # (warm-up, measured) messages per run
ROUNDS = int(os.environ.get("DORA_ROUNDS", "3"))
VGA = 640 * 480 * 3
PAYLOADS = {"VGA": VGA, "1 KB": 1024}
MODES = ("lossless", "latest")


def _cpu() -> float:
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def _pace(rate: float, count: int):
    """Yield 0..count-1, each at its tick of an absolute schedule (a late tick is not made up for)."""
    period, t0 = 1.0 / rate, time.perf_counter() + 0.02
    for i in range(count):
        delay = t0 + i * period - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        yield i


# -- ours ------------------------------------------------------------------------------------------------
def _ours_receiver(endpoint: str, delivery: str, payload: str, warm: int, conn: Any) -> None:
    import zmq

    from graph.transport import Subscriber
    from messages import BodyPose, Image

    expected = Image if payload == "VGA" else BodyPose
    sub = Subscriber("b", "/b", [endpoint], delivery, zmq.Context.instance(), expected, borrow=True)
    conn.send("ready")
    lat: list[float] = []
    lapped, cpu0 = 0, 0.0
    while not sub.ended:
        if not sub.socket.poll(1000):
            continue
        for env in sub.receive():
            if env.message is None:
                continue
            t = time.time_ns()  # the handler starts here: the sample received and decoded
            header = env.message.header
            lease = getattr(env, "lease", None)
            if lease is not None and not lease.intact():
                lapped += 1  # overwritten under us: what the handler did with it would be dropped
                continue
            if header.seq >= warm:
                if not lat:
                    cpu0 = _cpu()
                lat.append((t - header.stamp_ns) / 1e3)
    cpu = (_cpu() - cpu0) / max(len(lat) - 1, 1) * 1e6  # from the first measured message on
    conn.send({"lat": lat, "cpu_recv": cpu, "lapped": lapped, "dropped": sub.dropped})
    sub.close()


def _ours_sender(endpoints: dict[str, str], delivery: str, payload: str, rate: int, conn: Any) -> None:
    import zmq

    from graph.transport import Publisher
    from messages import BodyPose, Header, Image, MemberPose

    warm, n = COUNTS[rate]
    pub = Publisher("/b", endpoints, zmq.Context.instance())
    if not pub.wait_for_subscribers({delivery: 1}, 20):
        conn.send({"error": "the receiver never subscribed"})
        return
    frame = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    members = [MemberPose(name=f"member_{i}", abs_deg=12.5 * i, rel_deg=-3.25 * i, conf=0.875) for i in range(10)]
    cpu0 = 0.0
    for i in _pace(rate, warm + n):
        if i == warm:
            cpu0 = _cpu()
        header = Header(seq=i, stamp_ns=time.time_ns())
        if payload == "VGA":
            pub.publish(Image(header=header, data=frame))
        else:
            pub.publish(BodyPose(header=header, root=(320.5, 240.25), members=members))  # ~1 KB of JSON
    cpu = (_cpu() - cpu0) / n * 1e6
    pub.end_of_stream()
    conn.send({"cpu_send": cpu})
    deadline = time.monotonic() + 10
    pub.wait_for_unsubscribed(lambda: time.monotonic() > deadline)  # it has read the end of stream
    pub.close()


def run_ours(payload: str, rate: int, mode: str) -> dict[str, Any]:
    delivery = "reliable" if mode == "lossless" else "latest"
    tmp = tempfile.mkdtemp(prefix="emcd-")
    eps = {"reliable": f"ipc://{tmp}/r", "latest": f"ipc://{tmp}/l"}
    ctx = mp.get_context("fork")
    rparent, rchild = ctx.Pipe()
    sparent, schild = ctx.Pipe()
    recv = ctx.Process(target=_ours_receiver, args=(eps[delivery], delivery, payload, COUNTS[rate][0], rchild))
    recv.start()
    rparent.recv()
    send = ctx.Process(target=_ours_sender, args=(eps, delivery, payload, rate, schild))
    send.start()
    out: dict[str, Any] = {}
    for conn in (sparent, rparent):
        if not conn.poll(120):
            out["error"] = "no result within 120 s"
            break
        out.update(conn.recv())
    for p in (send, recv):
        p.join(10)
        if p.is_alive():
            p.kill()
    return out


# -- dora --------------------------------------------------------------------------------------------------
_DORA_SENDER = r'''
import json, os, resource, time
import numpy as np
import pyarrow as pa
from dora import Node

def cpu():
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime

def daemon_cpu():  # the `dora run` process (coordinator and daemon) is our parent
    f = open(f"/proc/{os.getppid()}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")

size, rate, warm, n = (int(os.environ[k]) for k in ("SIZE", "RATE", "WARM", "COUNT"))
node = Node()
frame = np.random.default_rng(0).integers(0, 255, size, dtype=np.uint8)
period, t0 = 1.0 / rate, time.perf_counter() + 0.02
cpu0 = d0 = 0.0
for i in range(warm + n):
    delay = t0 + i * period - time.perf_counter()
    if delay > 0:
        time.sleep(delay)
    if i == warm:
        cpu0, d0 = cpu(), daemon_cpu()
    stamp = np.array([time.time_ns(), i], "<i8").view(np.uint8)
    if os.environ["RAW"] == "1":  # dora's zero-copy path: the sample in shared memory, filled here
        with node.send_output_raw("out", size) as buf:
            a = np.frombuffer(buf, np.uint8)
            a[:] = frame
            a[:16] = stamp
            del a
    else:
        frame[:16] = stamp
        node.send_output("out", pa.array(frame))
json.dump({"cpu_send": (cpu() - cpu0) / n * 1e6, "cpu_daemon": (daemon_cpu() - d0) / n * 1e6},
          open(os.environ["RESULT"] + ".send", "w"))
'''

_DORA_RECEIVER = r'''
import json, os, resource, time
from dora import Node

def cpu():
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime

warm = int(os.environ["WARM"])
node = Node()
lat, cpu0, got = [], 0.0, 0
for event in node:
    if event["type"] == "STOP":
        break
    if event["type"] != "INPUT":
        continue
    t = time.time_ns()  # the handler starts here
    a = event["value"].to_numpy(zero_copy_only=True)
    stamp, seq = (int(x) for x in a[:16].view("<i8"))
    got += 1
    if seq >= warm:
        if not lat:
            cpu0 = cpu()
        lat.append((t - stamp) / 1e3)
json.dump({"lat": lat, "cpu_recv": (cpu() - cpu0) / max(len(lat) - 1, 1) * 1e6},
          open(os.environ["RESULT"] + ".recv", "w"))
'''


def ensure_dora() -> tuple[Path | None, str]:
    """The `dora` binary of runs/dora-venv (installing dora-rs there the first time), or why not."""
    dora = VENV / "bin" / "dora"
    py = VENV / "bin" / "python"

    def installed() -> bool:
        if not dora.exists() or not py.exists():
            return False
        r = subprocess.run([str(py), "-c", "import dora, importlib.metadata as m; print(m.version('dora-rs'))"],
                           capture_output=True, text=True, timeout=60)
        return r.returncode == 0 and r.stdout.strip() == DORA_VERSION

    try:
        if installed():
            return dora, ""
        if not py.exists():
            subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True, capture_output=True, timeout=300)
        r = subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                            f"dora-rs=={DORA_VERSION}", f"dora-rs-cli=={DORA_VERSION}"],
                           capture_output=True, text=True, timeout=900)
        if r.returncode != 0:
            lines = [x for x in (r.stderr or r.stdout).splitlines() if x.strip() and "WARNING" not in x]
            return None, f"pip install dora-rs=={DORA_VERSION} failed: {lines[-1] if lines else r.returncode}"
        if not installed():
            return None, f"dora-rs {DORA_VERSION} installed into {VENV} but does not import"
        return dora, ""
    except (OSError, subprocess.SubprocessError) as exc:
        return None, f"could not install dora-rs {DORA_VERSION} into {VENV}: {exc}"


def run_dora(dora: Path, payload: str, rate: int, mode: str) -> dict[str, Any]:
    warm, n = COUNTS[rate]
    tmp = Path(tempfile.mkdtemp(prefix="emcd-dora-"))
    (tmp / "sender.py").write_text(_DORA_SENDER)
    (tmp / "receiver.py").write_text(_DORA_RECEIVER)
    result = tmp / "result"
    env = {"SIZE": PAYLOADS[payload], "RATE": rate, "WARM": warm, "COUNT": n, "RESULT": str(result),
           "RAW": int(payload == "VGA")}
    queue = ("queue_size: 10\n        queue_policy: backpressure" if mode == "lossless"
             else "queue_size: 1\n        queue_policy: drop_oldest")
    env_yaml = "\n".join(f"      {k}: \"{v}\"" for k, v in env.items())
    (tmp / "dataflow.yml").write_text(f"""nodes:
  - id: sender
    path: sender.py
    outputs: [out]
    env:
{env_yaml}
  - id: receiver
    path: receiver.py
    inputs:
      frame:
        source: sender/out
        {queue}
    env:
{env_yaml}
""")
    path = f"{dora.parent}{os.pathsep}{os.environ.get('PATH', '')}"  # its nodes run on the venv's python
    try:
        r = subprocess.run([str(dora), "run", "--log-level", "error", "dataflow.yml"], cwd=tmp, capture_output=True,
                           text=True, timeout=180, env={**os.environ, "PATH": path, "VIRTUAL_ENV": str(VENV)})
    except subprocess.TimeoutExpired:
        return {"error": "dora run did not finish within 180 s"}
    out: dict[str, Any] = {}
    for side in ("send", "recv"):
        f = Path(f"{result}.{side}")
        if not f.exists():
            tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or [f"exit {r.returncode}"]
            return {"error": f"dora run: no {side} result ({tail[0][:200]})"}
        out.update(json.loads(f.read_text()))
    return out


# -- the table ---------------------------------------------------------------------------------------------
def _stats(run: dict[str, Any]) -> dict[str, float] | None:
    if "error" in run or not run.get("lat"):
        return None
    p50, p99 = np.percentile(run["lat"], [50, 99])
    return {"p50": float(p50), "p99": float(p99), "got": len(run["lat"]), "send": run["cpu_send"],
            "recv": run["cpu_recv"], "daemon": run.get("cpu_daemon", 0.0), "lapped": run.get("lapped", 0)}


def _median(rounds: list[dict[str, float]], key: str) -> float:
    return float(np.median([r[key] for r in rounds]))


def main(argv: list[str] | None = None) -> int:
    dora, why = ensure_dora()
    cases = [(p, r, m) for p in PAYLOADS for r in RATES for m in MODES]
    results: dict[tuple[str, int, str], dict[str, list[dict[str, float]]]] = {c: {"ours": [], "dora": []} for c in cases}
    errors: list[str] = []
    for rnd in range(ROUNDS):
        for case in cases:
            order = ["ours", "dora"] if (rnd + cases.index(case)) % 2 == 0 else ["dora", "ours"]
            for system in order:
                if system == "dora" and dora is None:
                    continue
                run = run_ours(*case) if system == "ours" else run_dora(dora, *case)  # type: ignore[arg-type]
                st = _stats(run)
                if st is None:
                    errors.append(f"{system} {case}: {run.get('error', 'nothing received')}")
                else:
                    results[case][system].append(st)
    rows = []
    for (payload, rate, mode), by in results.items():
        ours, theirs = by["ours"], by["dora"]
        row: list[object] = [payload, f"{rate} Hz", mode]
        if ours:
            o50, o99 = _median(ours, "p50"), _median(ours, "p99")
            ocpu = _median(ours, "send") + _median(ours, "recv")
            row += [f"{o50:.0f} / {o99:.0f}", f"{_median(ours, 'send'):.0f} / {_median(ours, 'recv'):.0f}"]
        else:
            row += ["-", "-"]
        if theirs:
            d50, d99 = _median(theirs, "p50"), _median(theirs, "p99")
            dcpu = _median(theirs, "send") + _median(theirs, "recv") + _median(theirs, "daemon")
            row += [f"{d50:.0f} / {d99:.0f}", f"{_median(theirs, 'send'):.0f} / {_median(theirs, 'recv'):.0f} / "
                    f"{_median(theirs, 'daemon'):.0f}"]
            row += [f"{o50 / d50:.2f} / {o99 / d99:.2f}", f"{ocpu / dcpu:.2f}"] if ours else ["-", "-"]
        else:
            row += ["-", "-", "-", "-"]
        rows.append(row)
    print_table(f"anchor: one hop, ours against dora-rs {DORA_VERSION}, median of {ROUNDS} alternating rounds "
                f"(latency us from the sender's clock to the receiver's handler; CPU us a message; "
                f"{COUNTS[200][1]} messages at 200 Hz, {COUNTS[30][1]} at 30 Hz, after a warm-up)",
                ["payload", "rate", "delivery", "ours p50 / p99", "ours CPU send / recv", "dora p50 / p99",
                 "dora CPU send / recv / daemon", "ratio p50 / p99", "CPU ratio"], rows)
    lapped = sum(r["lapped"] for by in results.values() for r in by["ours"])
    print(f"ours: latest readers read in place, {lapped} sample(s) lapped during the handler (dropped, counted); "
          "ratios are ours / dora (below 1: ours is quicker or cheaper); CPU ratio: ours send + receive against "
          "dora's send + receive + daemon")
    if dora is None:
        print(f"dora-rs: not measured: {why}")
    for e in errors:
        print(f"not measured: {e}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
