"""Graphs across hosts (`make bench ARGS=hosts`, as root): what a hop between machines costs, and the pipeline.

Two Linux network namespaces joined by veth pairs and a bridge (tests/netns.py: 169.254.17.0/24, no route
out) stand for two machines on one kernel, so the figures are the stack's cost (tcp, CURVE's encryption),
not a real wire's. One hop: a VGA frame and a ~1 KB pose, paced at ~400/s, lossless (`reliable`), over
ipc within a host, plain tcp across the namespaces and tcp + CURVE across them (what graphs across hosts
use); then lossless VGA as fast as it goes. The pipeline: full_body.yaml without render, lossless
frames/s and live latency (capture -> /body/pose, the skeleton's p50/p99) on one host and with capture
and segment on the other namespace's agent.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench import print_table

ROOT = Path(__file__).resolve().parent.parent


def _security(keys: str, me: str, addresses: dict[str, str]) -> Any:
    from graph.security import Security

    return Security(Path(keys), me, addresses) if keys else None


def pub(endpoint: str, payload: str, n: int, paced: bool, keys: str, me: str, servers: str) -> None:
    """One side of a hop: publish n samples to one subscriber, then end of stream."""
    import zmq

    from graph.security import Guard
    from graph.transport import Publisher
    from messages import BodyPose, Header, Image, MemberPose

    ctx = zmq.Context.instance()
    sec = _security(keys, me, json.loads(servers))
    guard = Guard(ctx, sec) if sec else None
    key = "reliable/tcp" if endpoint.startswith("tcp") else "reliable"
    p = Publisher("/b", {key: endpoint}, ctx, security=sec, guard=guard)
    print("bound", flush=True)
    assert p.wait_for_subscribers({"reliable": 1}, 30)
    frame = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    members = [MemberPose(name=f"m{i}", abs_deg=1.0, rel_deg=1.0, conf=1.0) for i in range(8)]
    t0 = time.perf_counter()
    for i in range(n):
        header = Header(seq=i, stamp_ns=time.time_ns())
        if payload == "VGA frame":
            p.publish(Image(header=header, data=frame))
        else:
            p.publish(BodyPose(header=header, root=(1.0, 2.0), members=members))
        if paced:
            time.sleep(0.0025)
    wall = time.perf_counter() - t0
    p.end_of_stream()
    p.wait_for_unsubscribed(lambda: time.perf_counter() - t0 > wall + 10)
    print(json.dumps({"rate": n / wall}), flush=True)
    p.close()
    if guard:
        guard.close()


def sub(endpoint: str, keys: str, me: str, servers: str) -> None:
    import zmq

    from graph.transport import Subscriber

    ctx = zmq.Context.instance()
    s = Subscriber("b", "/b", [endpoint], "reliable", ctx, security=_security(keys, me, json.loads(servers)))
    lat: list[float] = []
    while not s.ended:
        if s.socket.poll(1000):
            for env in s.receive():
                if env.message is not None:
                    lat.append((time.time_ns() - env.message.header.stamp_ns) / 1e6)
    s.close()
    print(json.dumps({"lat": lat}), flush=True)


def _hop(net: Any, how: str, payload: str, n: int, paced: bool, keys: dict[str, str]) -> list[object]:
    tmp = tempfile.mkdtemp(prefix="emch-")
    servers = json.dumps({a: m for m, a in net.machines.items()})
    if how == "ipc, one host":
        endpoint, pub_on, sub_on, sec = f"ipc://{tmp}/hop", "laptop", "laptop", False
    else:
        endpoint, pub_on, sub_on, sec = f"tcp://{net.machines['stage']}:7700", "stage", "laptop", "CURVE" in how
    py = [sys.executable, "-m", "bench.hosts"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    args_pub = ["pub", endpoint, payload, str(n), "1" if paced else "0", keys["stage"] if sec else "", "stage", servers]
    args_sub = ["sub", endpoint, keys["laptop"] if sec else "", "laptop", servers]
    p = subprocess.Popen(net.cmd(pub_on, *py, *args_pub), env=env, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "bound"
    s = subprocess.run(net.cmd(sub_on, *py, *args_sub), env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    lat = json.loads(s.stdout.strip().splitlines()[-1])["lat"]
    rate = json.loads(p.stdout.readline())["rate"]
    p.wait(timeout=30)
    p50, p99 = np.percentile(lat, [50, 99]) if lat else (float("nan"),) * 2
    return [how, payload, len(lat), f"{p50:.3f}", f"{p99:.3f}", "-" if paced else f"{rate:.0f}"]


def _pipeline(net: Any, hosts_file: Path | None, out: Path, realtime: bool) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    args = ["render:=false", f"realtime:={str(realtime).lower()}", "frames:=300", f"out:={out}", "--quiet"]
    if hosts_file is None:
        cmd = net.cmd("laptop", sys.executable, "-m", "launch", "full_body.yaml", *args)
    else:
        cmd = net.cmd("laptop", sys.executable, "-m", "launch", str(hosts_file), *args)
    r = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return json.loads((out / "summary.json").read_text())


def main() -> None:
    from tests import netns

    if not netns.available():
        print("hosts: skipped (makes network namespaces: run as root)")
        return
    with tempfile.TemporaryDirectory(prefix="emch-") as tmp, netns.network("laptop", "stage") as net:
        keys = {}
        for me in ("laptop", "stage"):
            keys[me] = f"{tmp}/keys_{me}"
            subprocess.run([sys.executable, "-m", "launch.keys", me, "--dir", keys[me]], cwd=ROOT, check=True,
                           capture_output=True)
        for me, other in (("laptop", "stage"), ("stage", "laptop")):
            Path(keys[me], f"{other}.key").write_bytes(Path(keys[other], f"{other}.key").read_bytes())
        rows = []
        for payload in ("VGA frame", "1 KB pose"):
            for how in ("ipc, one host", "plain tcp, 2 namespaces", "tcp + CURVE, 2 namespaces"):
                rows.append(_hop(net, how, payload, 400, True, keys))
        for how in ("ipc, one host", "plain tcp, 2 namespaces", "tcp + CURVE, 2 namespaces"):
            rows.append(_hop(net, how, "VGA frame", 2000, False, keys))
        print_table("hosts: one lossless hop (paced ~400/s, then as fast as it goes; latency publish -> received)",
                    ["link", "payload", "received", "p50 ms", "p99 ms", "frames/s"], rows)

        hosts_file = Path(tmp, "hosts.yaml")
        hosts_file.write_text(
            f"summary: $(var out)/summary.json\nmachines:\n  laptop: {net.machines['laptop']}\n"
            f"  stage: {net.machines['stage']}\nkeys: {keys['laptop']}\nlaunch:\n"
            "  - arg: {name: out, default: x}\n  - arg: {name: frames, default: 300}\n"
            "  - arg: {name: realtime, default: false}\n  - arg: {name: render, default: false}\n"
            "  - include: {file: " + str(ROOT / "launch" / "full_body.yaml") + ", args: {out: $(var out), frames: "
            "$(var frames), realtime: $(var realtime), render: $(var render), capture_on: stage}}\n")
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        agent = subprocess.Popen(net.cmd("stage", sys.executable, "-m", "launch.agent", "--listen",
                                         f"{net.machines['stage']}:7600", "--keys", keys["stage"]),
                                 env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            assert "listening" in agent.stdout.readline()
            rows = []
            for label, f in (("one host", None), ("two hosts (capture, segment on the agent)", hosts_file)):
                lossless = _pipeline(net, f, Path(tmp, f"lossless{bool(f)}"), False)
                live = _pipeline(net, f, Path(tmp, f"live{bool(f)}"), True)
                sk = lossless["nodes"]["skeleton"]
                lv = live["nodes"]["skeleton"]
                rows.append([label, f"{sk['fps']:.0f}", f"{lv['latency_ms_p50']:.1f}", f"{lv['latency_ms_p99']:.1f}",
                             f"{live['nodes']['capture']['frames_out'] // 2}"])
        finally:
            agent.terminate()
            agent.wait(timeout=10)
        print_table("hosts: full_body.yaml without render, 300 frames (lossless frames/s; live 30 fps latency "
                    "capture -> /body/pose)", ["graph", "lossless frames/s", "live p50 ms", "live p99 ms",
                                                "live frames"], rows)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "pub":
        pub(sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5] == "1", sys.argv[6], sys.argv[7], sys.argv[8])
    elif len(sys.argv) > 1 and sys.argv[1] == "sub":
        sub(sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5])
    else:
        main()
