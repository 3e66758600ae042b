"""Introspect a running graph (like `ros2 topic` / `ros2 node`): `python -m launch.tools COMMAND`.

    python -m launch.tools topics                 # topics with type, publishers and rate
    python -m launch.tools echo /body/pose --once --field members.0.abs_deg
    python -m launch.tools hz /camera/image       # rate in source time and as received
    python -m launch.tools bw /camera/image       # bytes per second
    python -m launch.tools stats [--once]         # every node's rate, latency, CPU, drops
    python -m launch.tools graph [--format dot]   # Mermaid (default) or DOT text

The graph is found in runs/logs/latest/graph.json (written by each launch),
or give --graph PATH. Tools join on the lossy `latest` sockets, so watching
never slows the graph down. On a graph across hosts they run on the
launcher's machine and reach another host's outputs on their `latest/tcp`
sockets (launch/plan.py), as CURVE clients with the launcher's keys (named in
graph.json): secure as the graph is, plaintext only where it is.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import zmq

from graph.security import KeyFileError, Security
from graph.transport import Subscriber
from messages import Message

DEFAULT_GRAPH = Path("runs/logs/latest/graph.json")


class ToolError(Exception):
    pass


def load_graph(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ToolError(f"{path}: no running graph found (start one with python -m launch, or pass --graph)")
    return json.loads(path.read_text())


def endpoints(graph: dict[str, Any], topic: str) -> list[str]:
    """The `latest` socket of each publisher of `topic`: ipc on this machine, tcp on another."""
    eps = [o["endpoints"]["latest/tcp" if n.get("machine") else "latest"] for n in graph["nodes"].values()
           for o in n["outputs"].values() if o["topic"] == topic]
    if not eps:
        raise ToolError(f"unknown topic {topic} (topics: {', '.join(sorted(graph['topics']))})")
    return eps


def _subscribe(graph: dict[str, Any], topic: str) -> Subscriber:
    try:
        security = Security.from_config(graph.get("security"))
    except KeyFileError as exc:
        raise ToolError(f"{exc} (the tools use the launcher's keys, named in graph.json)") from None
    return Subscriber("tool", topic, endpoints(graph, topic), "latest", zmq.Context.instance(), security=security)


def _samples(sub: Subscriber, duration: float, limit: int = 0):
    poller = zmq.Poller()
    for s in sub.sockets:
        poller.register(s, zmq.POLLIN)
    deadline = time.monotonic() + duration
    n = 0
    while time.monotonic() < deadline and not sub.ended:
        for sock, _ in poller.poll(100):
            for env in sub.receive(sock):
                if env.message is not None:
                    yield env
                    n += 1
                    if limit and n >= limit:
                        return


def _jsonable(msg: Message) -> Any:
    data = msg.model_dump(mode="json")
    for name in msg.array_fields():
        a = getattr(msg, name)
        data[name] = f"<{a.dtype} array {list(a.shape)}>"
    return data


def _field(data: Any, path: str) -> Any:
    for part in path.split(".") if path else []:
        try:
            data = data[int(part)] if isinstance(data, list) else data[part]
        except (KeyError, IndexError, ValueError, TypeError):
            raise ToolError(f"no field {path!r} in this message") from None
    return data


def cmd_echo(graph: dict[str, Any], ns: argparse.Namespace) -> int:
    sub = _subscribe(graph, ns.topic)
    for env in _samples(sub, ns.timeout, 1 if ns.once else 0):
        print(json.dumps(_field(_jsonable(env.message), ns.field)), flush=True)
        if ns.once:
            return 0
    if ns.once:
        raise ToolError(f"no message on {ns.topic} within {ns.timeout:g} s")
    return 0


def _measure(graph: dict[str, Any], topic: str, window: float) -> dict[str, float]:
    sub = _subscribe(graph, topic)
    seqs, stamps, arrivals, sizes = [], [], [], []
    for env in _samples(sub, window):
        seqs.append(env.message.header.seq)
        stamps.append(env.message.header.stamp_ns)
        arrivals.append(time.monotonic())
        sizes.append(len(env.message.model_dump_json()) + sum(getattr(env.message, f).nbytes
                                                              for f in env.message.array_fields()))
    if len(seqs) < 2:
        raise ToolError(f"fewer than 2 messages on {topic} in {window:g} s")
    span_src = (stamps[-1] - stamps[0]) / 1e9
    span = arrivals[-1] - arrivals[0]
    return {"source_hz": (seqs[-1] - seqs[0]) / span_src if span_src > 0 else 0.0,
            "received_hz": (len(seqs) - 1) / span if span > 0 else 0.0,
            "bytes_per_msg": float(np.mean(sizes)), "wall_s": span}


def cmd_hz(graph: dict[str, Any], ns: argparse.Namespace) -> int:
    m = _measure(graph, ns.topic, ns.window)
    print(f"{ns.topic}: {m['source_hz']:.2f} Hz published (source time), {m['received_hz']:.2f} Hz received here")
    return 0


def cmd_bw(graph: dict[str, Any], ns: argparse.Namespace) -> int:
    m = _measure(graph, ns.topic, ns.window)
    print(f"{ns.topic}: {m['bytes_per_msg'] * m['source_hz'] / 1e6:.2f} MB/s "
          f"({m['bytes_per_msg'] / 1e3:.1f} kB per message at {m['source_hz']:.1f} Hz)")
    return 0


def _stats_once(graph: dict[str, Any], window: float) -> dict[str, Any]:
    sub = _subscribe(graph, "/stats")
    latest: dict[str, Any] = {}
    for env in _samples(sub, window):
        latest[env.message.node] = env.message
    return latest


def _health(graph_path: Path) -> dict[str, Any]:
    """The launcher's watchdog state (watchdog.json beside graph.json), {} before its first write."""
    try:
        return json.loads((graph_path.parent / "watchdog.json").read_text())
    except (OSError, ValueError):
        return {}


def cmd_stats(graph: dict[str, Any], ns: argparse.Namespace) -> int:
    while True:
        latest = _stats_once(graph, 1.2)
        health = _health(ns.graph).get("nodes", {})
        print(f"{'node':<12} {'handled':>8} {'rate/s':>8} {'lat p50':>8} {'lat p99':>8} {'cpu ms':>7} {'dropped':>8}"
              f" {'lost':>5}  state")
        for name in sorted(set(latest) | set(health)):
            h = health.get(name, {})
            state = h.get("state", "?") + (f" {h['stalled_s']:.1f} s" if "stalled_s" in h else "")
            state += f", {h['restarts']} restart(s)" if h.get("restarts") else ""
            s = latest.get(name)
            if s is None:  # a stalled or stopped node publishes no stats: the watchdog still names it
                print(f"{name:<12} {'-':>8} {'-':>8} {'-':>8} {'-':>8} {'-':>7} {'-':>8} {'-':>5}  {state}")
                continue
            print(f"{name:<12} {s.handled:>8} {s.rate_hz:>8.1f} {s.latency_ms_p50 or 0:>8.2f} {s.latency_ms_p99 or 0:>8.2f}"
                  f" {s.cpu_ms_per_msg or 0:>7.2f} {sum(i.dropped for i in s.inputs.values()):>8}"
                  f" {sum(i.lost for i in s.inputs.values()):>5}  {state}", flush=True)
        for name in sorted(health):
            if "line" in health[name]:
                print(health[name]["line"], flush=True)
        if ns.once or not latest:
            return 0 if latest else 1


def cmd_topics(graph: dict[str, Any], ns: argparse.Namespace) -> int:
    latest = _stats_once(graph, 1.2) if not ns.no_rate else {}
    print(f"{'topic':<18} {'type':<12} {'rate/s':>8}  publishers -> subscribers")
    for topic, info in sorted(graph["topics"].items()):
        rates = [latest[p].rate_hz for p in info["publishers"] if p in latest]
        rate = f"{max(rates):8.1f}" if rates else f"{'-':>8}"
        subs = ", ".join(f"{n}[{d}]" for n, d in info["subscribers"]) or "-"
        print(f"{topic:<18} {info['type']:<12} {rate}  {', '.join(info['publishers'])} -> {subs}")
    return 0


def cmd_graph(graph: dict[str, Any], ns: argparse.Namespace) -> int:
    edges = [(p, s, t, d) for t, info in sorted(graph["topics"].items()) if t != "/stats"
             for p in info["publishers"] for s, d in info["subscribers"]]
    if ns.format == "dot":
        print("digraph easymocap {\n  rankdir=LR;")
        for p, s, t, d in edges:
            print(f'  "{p}" -> "{s}" [label="{t} ({d})"];')
        print("}")
    else:
        print("graph LR")
        for p, s, t, d in edges:
            print(f"  {p} -->|{t} {d}| {s}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m launch.tools", description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--graph", type=Path, default=DEFAULT_GRAPH, help="graph.json of the run to watch")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("topics", help="topics with type, rate, publishers and subscribers")
    p.add_argument("--no-rate", action="store_true", help="do not wait for /stats to measure rates")
    p = sub.add_parser("echo", help="print messages of a topic as JSON")
    p.add_argument("topic")
    p.add_argument("--once", action="store_true")
    p.add_argument("--field", default="", help="dotted path, e.g. members.0.abs_deg")
    p.add_argument("--timeout", type=float, default=10.0)
    for name in ("hz", "bw"):
        p = sub.add_parser(name, help=f"{'rate' if name == 'hz' else 'bandwidth'} of a topic")
        p.add_argument("topic")
        p.add_argument("--window", type=float, default=2.0, help="seconds to measure")
    p = sub.add_parser("stats", help="every node's live stats")
    p.add_argument("--once", action="store_true")
    p = sub.add_parser("graph", help="the graph as text")
    p.add_argument("--format", choices=["mermaid", "dot"], default="mermaid")
    ns = ap.parse_args(argv)
    try:
        graph = load_graph(ns.graph)
        return {"topics": cmd_topics, "echo": cmd_echo, "hz": cmd_hz, "bw": cmd_bw, "stats": cmd_stats,
                "graph": cmd_graph}[ns.command](graph, ns)
    except ToolError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
