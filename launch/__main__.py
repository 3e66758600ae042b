"""`python -m launch FILE.yaml [name:=value ...]`: describe, validate, then run a graph.

Examples:
    python -m launch full_body.yaml                      # fake camera, all outputs in runs/<stamp>
    python -m launch full_body.yaml source:=clip.mp4 out:=out/clip
    python -m launch --show-args full_body.yaml          # what can be set with name:=value
    python -m launch --print full_body.yaml frames:=10   # the resolved graph, nothing started

Exit status: 0 when the source ended and every node drained; 1 when a
required node died; 2 for a bad launch file, argument or input (one line
naming the file, line and key); 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from graph import shm
from graph.security import KeyFileError, Security
from launch.agent import port_problems
from launch.plan import Plan, plan
from launch.remote import AgentLink, connect_agents, port_line
from launch.spec import LaunchDescription, LaunchError, parse
from launch.supervisor import Supervisor


def _split_args(items: list[str]) -> tuple[list[str], dict[str, str]]:
    files, values = [], {}
    for item in items:
        if ":=" in item:
            k, v = item.split(":=", 1)
            values[k] = v
        else:
            files.append(item)
    return files, values


def node_summary(s: dict[str, Any]) -> dict[str, Any]:
    """One node's final NodeStats (as JSON) in the form of summary.json."""
    extra = {k: v for k, v in s.get("extra", {}).items() if k not in ("accuracy_json", "accuracy_files_json")}
    return {
        "frames_in": sum(i["received"] for i in s["inputs"].values()),
        "frames_out": sum(v for k, v in s["published"].items() if k != "stats"),
        "dropped": sum(i["dropped"] for i in s["inputs"].values()),
        "rejected": sum(i["rejected"] for i in s["inputs"].values()),
        "fps": s["rate_hz"],
        "latency_ms_p50": s["latency_ms_p50"],
        "latency_ms_p99": s["latency_ms_p99"],
        "cpu_ms_per_frame": s["cpu_ms_per_msg"],
        "rss_mb": s["rss_mb"],
        "pss_mb": s.get("pss_mb", 0.0),
        **extra,
    }


def summary_table(nodes: dict[str, dict[str, Any]]) -> str:
    def ms(v: float | None) -> str:
        return f"{v:8.2f}" if v is not None else f"{'-':>8}"

    rows = [f"{'node':<12} {'in':>6} {'out':>6} {'drop':>5} {'rej':>4} {'rate/s':>8} {'lat p50':>8} "
            f"{'lat p99':>8} {'cpu ms':>8} {'pss MB':>7}"]
    for name, n in nodes.items():
        rows.append(
            f"{name:<12} {n['frames_in']:>6} {n['frames_out']:>6} {n['dropped']:>5} {n['rejected']:>4} "
            f"{n['fps']:>8.1f} {ms(n['latency_ms_p50'])} {ms(n['latency_ms_p99'])} {ms(n['cpu_ms_per_frame'])} "
            f"{n['pss_mb']:>7.0f}"
        )
    return "\n".join(rows)


def accuracy_line(acc: dict[str, Any], whose: str = "") -> str:
    """The error against the source's truth (of /body/pose, or `whose`), under the table."""
    from body.accuracy import describe

    return f"{whose}error against the source's truth " + describe(acc)


def watchdog_line(wd: dict[str, Any]) -> str:
    """Under the table, when anything stalled, restarted or was lost: what, in one line."""
    parts = [f"{name} stalled {n['stalls']}x ({n['stalled_s']:.1f} s)" for name, n in wd["nodes"].items() if n["stalls"]]
    parts += [f"{name} restarted {len(why)}x" for name, why in wd["restarts"].items()]
    lost = wd["lost"]
    if lost["frames"]:
        parts.append(f"{lost['frames']} frame(s) lost: " + "; ".join(f"{n} {r}" for r, n in lost["by_reason"].items()))
    return "watchdog: " + ", ".join(parts) if parts else ""


def build_summary(stats: dict[str, dict[str, Any]], wall_s: float, code: int) -> dict[str, Any]:
    out: dict[str, Any] = {"exit_code": code, "wall_s": round(wall_s, 3),
                           "nodes": {name: node_summary(s) for name, s in stats.items()}}
    accuracy = [s["extra"]["accuracy_json"] for s in stats.values() if "accuracy_json" in s.get("extra", {})]
    if accuracy:
        out["accuracy"] = json.loads(accuracy[0])
    files = [s["extra"]["accuracy_files_json"] for s in stats.values() if "accuracy_files_json" in s.get("extra", {})]
    if files:
        out["accuracy_motion_files"] = json.loads(files[0])
    return out


def write_json_atomic(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


def _show_args(desc: LaunchDescription) -> str:
    lines = [f"arguments of {desc.file.name} (set with name:=value):"]
    for name, arg in desc.args.items():
        lines.append(f"  {name:<10} default {arg.default!r:<14} {arg.description}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m launch", description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("items", nargs="*", metavar="FILE.yaml | name:=value", help="launch file and arguments")
    parser.add_argument("--print", dest="print_", action="store_true", help="print the resolved graph and exit")
    parser.add_argument("--show-args", action="store_true", help="list the launch arguments and exit")
    parser.add_argument("--graph", choices=["mermaid"], help="print the graph as Mermaid text and exit")
    parser.add_argument("--quiet", action="store_true", help="do not echo node output (it is still logged)")
    parser.add_argument("--log-dir", type=Path, default=None, help="node logs (default runs/logs/<stamp>)")
    ns = parser.parse_intermixed_args(argv)  # options may come between the arguments
    files, values = _split_args(ns.items)
    if len(files) != 1:
        parser.print_usage(sys.stderr)
        print("error: give exactly one launch file", file=sys.stderr)
        return 2
    try:
        desc = parse(files[0], values if not ns.show_args else {})
    except LaunchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if ns.show_args:
        print(_show_args(desc))
        return 0
    return run_description(desc, print_only=ns.print_, mermaid=bool(ns.graph), quiet=ns.quiet, log_dir=ns.log_dir)


def run_description(desc: LaunchDescription, print_only: bool = False, mermaid: bool = False, quiet: bool = False,
                    log_dir: Path | None = None, stamp: str | None = None) -> int:
    """Plan (validating every link) and, unless only printing, run the graph."""
    run_dir = Path(tempfile.mkdtemp(prefix="emc-"))  # mode 0700: private ipc endpoints
    if shm.available():
        shm.remove_orphans()
    try:
        try:
            graph: Plan = plan(desc, run_dir)
        except LaunchError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        if print_only:
            print(f"launch file {desc.file}\nargs: " + ", ".join(f"{k}={v!r}" for k, v in desc.values.items()))
            print(graph.describe())
            return 0
        if mermaid:
            print(graph.mermaid())
            return 0
        try:
            desc.make_folders(graph.folders(""))  # another machine's: its agent makes them
        except LaunchError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        stamp = stamp or time.strftime("%Y%m%d-%H%M%S")
        return _run(desc, graph, run_dir, log_dir or Path("runs") / "logs" / stamp, quiet)
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)
        shm.remove_leftovers(run_dir.name)  # shared-memory rings of nodes that were killed


def _hosts(desc: LaunchDescription, graph: Plan) -> tuple[Security | None, dict[str, AgentLink]]:
    """This machine's keys and a checked link to every other machine's agent, which has checked its ports and
    folders there, and this machine's ports checked free (LaunchError: one line, and nothing started anywhere)."""
    if not graph.hosts:
        return None, {}
    import zmq

    if desc.insecure:
        print("warning: insecure: true: tcp between the machines is plaintext; anyone on the network can read "
              "the graph, inject messages and start nodes on --insecure agents", file=sys.stderr, flush=True)
    try:
        security = Security(desc.keys, desc.launcher, {m.address: n for n, m in desc.machines.items()}, desc.insecure)
    except KeyFileError as exc:
        raise LaunchError(f"{desc.file}: keys: {exc}") from None
    needs = {name: (graph.ports(name), graph.folders(name)) for name in desc.remote}
    links = connect_agents(desc.machines, desc.remote, zmq.Context.instance(), security, desc.launcher, needs)
    me = desc.machines[desc.launcher]
    taken = port_problems(me.address, graph.ports(""))
    if taken:
        for link in links.values():
            link.close()
        port, why = next(iter(taken.items()))
        raise LaunchError(port_line(desc.launcher, me, port, why))
    return security, links


def _run(desc: LaunchDescription, graph: Plan, run_dir: Path, log_dir: Path, quiet: bool) -> int:
    try:
        security, agents = _hosts(desc, graph)
    except LaunchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sup = Supervisor(graph, run_dir, log_dir, quiet=quiet, agents=agents, security=security)
    latest = log_dir.parent / "latest"
    try:
        write_json_atomic(log_dir / "graph.json", graph.to_json())
        if latest.is_symlink() or not latest.exists():
            tmp = latest.with_name(".latest.tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(log_dir.name)
            os.replace(tmp, latest)
    except OSError:
        pass
    sup.say(f"logs in {log_dir}")
    started = time.monotonic()
    try:
        code = sup.run()
    finally:
        sup.close()
    stats = {n: c.final_stats for n, c in sup.children.items() if c.final_stats}
    summary = build_summary(stats, time.monotonic() - started, code)
    summary["watchdog"] = sup.watchdog.summary(time.monotonic())
    if agents:
        summary["machines"] = {name: {"address": link.address, "clock_offset_ms": round(link.offset_ns / 1e6, 3),
                                      "rtt_ms": round(link.rtt_ns / 1e6, 3), **({"lost": link.lost} if link.lost else {})}
                               for name, link in agents.items()}
        summary["security"] = {"refused": sup.refused()}
    sup.watchdog.write(log_dir / "watchdog.json", time.monotonic())
    if stats:
        print(summary_table(summary["nodes"]), flush=True)
    line = watchdog_line(summary["watchdog"])
    if line:
        print(line, flush=True)
    if "accuracy" in summary:
        print(accuracy_line(summary["accuracy"]), flush=True)
    if "accuracy_motion_files" in summary:
        print(accuracy_line(summary["accuracy_motion_files"], "the motion files' "), flush=True)
    refused = {k: v for k, v in summary.get("security", {}).get("refused", {}).items() if v}
    if refused:
        print("security: refused " + ", ".join(f"{v} by {k}" for k, v in refused.items())
              + " (connections or requests without a listed key)", flush=True)
    if desc.summary:
        write_json_atomic(Path(desc.summary), summary)
        print(f"summary: {desc.summary}")
    return code


if __name__ == "__main__":
    sys.exit(main())
