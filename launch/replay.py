"""Replay MCAP logs: `python -m launch.replay info FILE.mcap` and `... play FILE.mcap [LAUNCH.yaml args]`.

    python -m launch.replay info runs/demo/session.mcap
    python -m launch.replay play runs/demo/session.mcap --topics /markers,/camera/truth \\
        full_body.yaml out:=runs/retune render:=false        # re-run the skeleton on recorded markers

`play` swaps every node of the launch file that publishes a replayed topic
for a player (and drops nodes left without their inputs), so later stages
run again on the recorded messages, with whatever new parameters you give.

A split log (record_split:=256MB: session_0.mcap, session_1.mcap, ...) reads
as one: name its first file, its folder, its session name (session.mcap) or,
for info, a glob or the files themselves; a later split alone is that split.
A split missing from the set is an error (exit status 2).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

from launch.spec import LaunchDescription, LaunchError, NodeSpec, ResolvedNode, parse
from nodes.record.mcap_io import LogError, LogMessage, LogSource, log_files, read_records


def info(source: LogSource) -> int:
    try:
        files = log_files(source)
    except LogError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    counts: dict[str, int] = defaultdict(int)
    types: dict[str, str] = {}
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    views: set[str] = set()
    problem = None
    try:
        for m in read_records(files):
            counts[m.topic] += 1
            if isinstance(m, LogMessage):
                types[m.topic] = m.type_name
            else:
                types[m.topic] = m.schema_name
                views.add(m.topic)
            first.setdefault(m.topic, m.log_time)
            last[m.topic] = m.log_time
    except LogError as exc:
        problem = str(exc)
    if not counts:
        print(f"error: {problem or f'{files[0]}: the log holds no messages'}", file=sys.stderr)
        return 2
    start, end = min(first.values()), max(last.values())
    size = f"{sum(f.stat().st_size for f in files) / 1e6:.1f} MB"
    if len(files) == 1:
        print(f"file:      {files[0]} ({size})")
    else:
        print(f"files:     {files[0]} .. {files[-1].name} ({len(files)} splits, {size})")
    print(f"duration:  {(end - start) / 1e9:.3f} s")
    print(f"start:     {start / 1e9:.3f} s   end: {end / 1e9:.3f} s  (source time)")
    print(f"messages:  {sum(counts.values())}")
    for title, topics in (("topic", sorted(set(counts) - views)), ("Foxglove view", sorted(views))):
        if not topics:
            continue
        width = max(18, *map(len, topics))
        print(f"{title:<{width}} {'count':>7} {'rate /s':>8}  type")
        for t in topics:
            span = (last[t] - first[t]) / 1e9
            rate = (counts[t] - 1) / span if span > 0 else 0.0
            print(f"{t:<{width}} {counts[t]:>7} {rate:>8.2f}  {types[t]}")
    if problem:
        print(f"warning: {problem}", file=sys.stderr)
        return 2
    return 0


def replace_publishers(desc: LaunchDescription, log: Path, topics: list[str], rate: float, loop: bool,
                       start_offset: float) -> LaunchDescription:
    """The launch with a player instead of the nodes that publish the replayed topics."""
    from graph.run import node_class
    from launch.plan import graph_topic
    from nodes.record.player import recorded_topics

    recorded = recorded_topics(log)
    topics = topics or [t for t in recorded if t != "/stats"]
    ports = {}  # node -> (topics it needs, topics it publishes), as the graph names them (remap, namespace)
    for rn in desc.nodes:
        cls = node_class(rn.spec.module)
        ins, outs = cls.ports(cls.Params.model_validate(rn.spec.params))
        ports[rn.spec.name] = ({graph_topic(rn.spec, p.topic) for p in ins.values() if not p.optional},
                               {graph_topic(rn.spec, p.topic) for p in outs.values()})
    kept = [rn for rn in desc.nodes if not ports[rn.spec.name][1] & set(topics)]
    changed = True
    while changed:  # drop nodes whose required inputs nobody publishes any more
        available = set(topics).union(*(ports[rn.spec.name][1] for rn in kept))
        before = len(kept)
        kept = [rn for rn in kept if ports[rn.spec.name][0] <= available]
        changed = len(kept) != before
    player = NodeSpec(name="player", module="nodes.record.player", required=True,
                      params={"path": str(log), "topics": topics, "rate": rate, "loop": loop,
                              "start_offset": start_offset})
    desc.nodes = [ResolvedNode(player, f"{log}:0", {}, str(log)), *kept]
    return desc


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    usage = "python -m launch.replay {info,play} FILE.mcap ...  (--help after the command for its options)"
    if not argv or argv[0] not in ("info", "play"):
        print(f"usage: {usage}\n\n{__doc__}", file=sys.stderr if argv and argv[0] not in ("-h", "--help") else sys.stdout)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    command = argv[0]
    ap = argparse.ArgumentParser(prog=f"python -m launch.replay {command}", epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    if command == "info":
        ap.add_argument("log", nargs="+", help="an MCAP log written by the recorder, or a split log's files")
        logs = ap.parse_args(argv[1:]).log
        return info(logs[0] if len(logs) == 1 else logs)
    ap.add_argument("log", type=Path, help="an MCAP log written by the recorder (a split log: its first file)")
    ap.add_argument("rest", nargs="*", metavar="LAUNCH.yaml | name:=value")
    ap.add_argument("--topics", action="append", default=[],
                    help="comma-separated topics to replay, may repeat (default: all but /stats)")
    ap.add_argument("--rate", type=float, default=0.0, help="1 = recorded pace, 0 = as fast as possible")
    ap.add_argument("--loop", action="store_true")
    ap.add_argument("--start-offset", type=float, default=0.0, help="seconds into the log")
    ap.add_argument("--print", dest="print_", action="store_true", help="print the graph and exit")
    ap.add_argument("--quiet", action="store_true", help="do not echo node output")
    ns = ap.parse_intermixed_args(argv[1:])
    from launch.__main__ import _split_args, run_description

    files, values = _split_args(ns.rest)
    try:
        if len(files) > 1:
            raise LaunchError("give at most one launch file")
        if files:
            desc = parse(files[0], values)
        else:
            desc = LaunchDescription(file=ns.log)
        topics = [t for item in ns.topics for t in item.split(",") if t]
        desc = replace_publishers(desc, ns.log, topics, ns.rate, ns.loop, ns.start_offset)
    except (LaunchError, LogError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return run_description(desc, print_only=ns.print_, quiet=ns.quiet, stamp=time.strftime("%Y%m%d-%H%M%S"))


if __name__ == "__main__":
    sys.exit(main())
