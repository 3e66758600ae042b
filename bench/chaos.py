"""Chaos: a seeded story of SIGSTOP/SIGCONT and SIGKILL told to a lossless full-body run, then its checks.

    python -m bench.chaos [--seed 7] [--duration 180] [--frames 6000]   # the long version (a benchmark)

The fake camera plays lossless (render off, recording on, segment and components
`respawn:=true`); the story stops random nodes for a while and kills the ones that
respawn. Afterwards: no process is left; the recorder's log reads to its end (each
chunk it closed is whole) and holds every frame; and every frame the capture
published is in motion.csv or counted lost in summary.json with the reason (the
restart of the stage that held it), never both and never silently. The story is a
function of the seed alone: the same seed, the same actions in the same order (a
run that ends before the story does has told a prefix of it).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
KILLABLE = ("segment", "components")  # respawn:=true in full_body.yaml
STOPPABLE = ("segment", "components", "skeleton", "evaluate", "record")
MAX_KILLS = 20  # per node: full_body.yaml's max_respawns
PIPELINE = ("components", "skeleton")  # the readers downstream of a killable stage, on the way to motion.csv
HELD_BOUND = 64  # frames one restart may lose: what a stage holds (socket queues, shared-memory slots, a handler)


@dataclass(frozen=True)
class Action:
    at_s: float  # after the graph started
    kind: str  # "stop" (SIGSTOP, then SIGCONT after for_s) or "kill" (SIGKILL; it respawns)
    node: str
    for_s: float = 0.0


def story(seed: int, duration_s: float) -> list[Action]:
    """The actions of a run: a function of the seed and the length only."""
    rng = random.Random(seed)
    out: list[Action] = []
    kills = {n: 0 for n in KILLABLE}
    t = 2.0
    while t < duration_s:
        if rng.random() < 0.35:
            node = rng.choice(KILLABLE)
            if kills[node] < MAX_KILLS:
                kills[node] += 1
                out.append(Action(round(t, 2), "kill", node))
                t += rng.uniform(3.0, 5.0)  # a respawn takes a few seconds: the next act finds it running
                continue
        out.append(Action(round(t, 2), "stop", rng.choice(STOPPABLE), round(rng.uniform(0.3, 4.5), 2)))
        t += out[-1].for_s + rng.uniform(1.0, 3.0)
    return out


@dataclass
class Outcome:
    code: int
    done: list[Action]  # the story's actions carried out (a prefix of it)
    frames: int  # what the capture published
    rows: set[int]  # frames in motion.csv
    lost: dict[int, str]  # frame -> reason, from summary.json
    log_error: str | None  # the recorder's log: the defect that stopped reading, None = read to its end
    logged: set[int]  # /camera/image seqs in the log
    leftover: list[int]  # node processes still alive afterwards
    output: str
    summary: dict[str, Any] = field(default_factory=dict)

    def problems(self) -> list[str]:
        """Every check that failed, in words (empty: the run passed)."""
        bad = []
        every = set(range(self.frames))
        if self.code != 0:
            bad.append(f"the launch exited with status {self.code}")
        if self.leftover:
            bad.append(f"processes left: {self.leftover}")
        if self.log_error is not None:
            bad.append(f"the recorder's log does not read to its end: {self.log_error}")
        if self.logged != every:
            bad.append(f"the log misses {len(every - self.logged)} of {self.frames} frames")
        if self.rows & set(self.lost):
            bad.append(f"frames both written and counted lost: {sorted(self.rows & set(self.lost))[:10]}")
        silent = every - self.rows - set(self.lost)
        if silent:
            bad.append(f"{len(silent)} frames neither in motion.csv nor counted lost: {sorted(silent)[:10]}")
        if set(self.rows) - every or set(self.lost) - every:
            bad.append("frames beyond what the capture published")
        kills = sum(a.kind == "kill" for a in self.done)
        if len(self.lost) > kills * HELD_BOUND:
            bad.append(f"{len(self.lost)} frames lost by {kills} restarts: more than they held")
        if any("restarted" not in r for r in self.lost.values()):
            bad.append(f"lost without a restart as the reason: {sorted(set(self.lost.values()))}")
        return bad


def _children(pid: int) -> dict[str, int]:
    """The launcher's node processes by node name (its config file is CONFIG_DIR/NAME.json)."""
    out = {}
    try:
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return out
    for kid in kids:
        try:
            cmd = Path(f"/proc/{kid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"graph.run" in cmd and cmd[-2].endswith(b".json"):
            out[Path(cmd[-2].decode()).stem] = int(kid)
    return out


def _alive_nodes(mark: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if b"graph.run" in (d / "cmdline").read_bytes() and \
                        f"EMC_CHAOS_MARK={mark}".encode() in (d / "environ").read_bytes():
                    if (d / "stat").read_text().split(") ")[-1][:1] != "Z":
                        pids.append(int(d.name))
            except OSError:
                continue
    return pids


def run(seed: int, frames: int, duration_s: float, out: Path, timeout_s: float = 600.0) -> Outcome:
    """Launch, tell the story, wait for the end, gather what the checks need."""
    from nodes.record.mcap_io import read_all

    mark = f"{os.getpid()}-{seed}-{time.monotonic_ns()}"
    env = dict(os.environ, PYTHONPATH=str(ROOT), EMC_CHAOS_MARK=mark, EMC_TEST_MARK=os.environ.get("EMC_TEST_MARK", ""))
    proc = subprocess.Popen(
        [sys.executable, "-m", "launch", "full_body.yaml", f"out:={out}", f"frames:={frames}", "render:=false",
         "record:=true", "respawn:=true", "--log-dir", str(out / "logs")],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    import threading

    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True).start()
    done: list[Action] = []
    deadline = time.monotonic() + timeout_s
    try:
        while not any("graph started" in x for x in lines) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        t0 = time.monotonic()
        for action in story(seed, duration_s):
            while time.monotonic() < t0 + action.at_s and proc.poll() is None:
                time.sleep(0.02)
            pid = None
            while proc.poll() is None and time.monotonic() < deadline:
                pid = _children(proc.pid).get(action.node)  # one being respawned: wait for it
                if pid:
                    break
                time.sleep(0.05)
            if proc.poll() is not None or pid is None:
                break
            if action.kind == "kill":
                os.kill(pid, signal.SIGKILL)
            else:
                os.kill(pid, signal.SIGSTOP)
                time.sleep(action.for_s)
                os.kill(pid, signal.SIGCONT)
            done.append(action)
        try:
            proc.wait(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            lines.append(f"chaos: the launch still ran after {timeout_s:.0f} s\n")
    finally:
        if proc.poll() is None:  # the checks will say so; nothing stays behind
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    time.sleep(0.5)
    leftover = _alive_nodes(mark)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() else {}
    lost: dict[int, str] = {}
    for _ns, reader, first, last, reason in summary.get("watchdog", {}).get("lost", {}).get("ranges", []):
        if reader in PIPELINE:  # frames the path to motion.csv missed (the recorder's own misses are its log's)
            for seq in range(first, last + 1):  # seen again further down: the nearest reader's reason stands
                if "restarted" in reason or seq not in lost:
                    lost[seq] = reason
    rows: set[int] = set()
    if (out / "motion.csv").is_file():
        with open(out / "motion.csv") as fh:
            rows = {int(r["frame"]) for r in csv.DictReader(fh)}
    messages, error = read_all(out / "session.mcap", ["/camera/image"]) if (out / "session.mcap").is_file() \
        else ([], "no log")
    # the capture runs to its end (a required node, never acted on): it published `frames`, status 0 checks it
    return Outcome(proc.returncode, done, frames, rows, lost, error, {m.message.header.seq for m in messages},
                   leftover, "".join(lines), summary)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.chaos", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--duration", type=float, default=180.0, help="seconds of story")
    ap.add_argument("--frames", type=int, default=6000, help="the fake camera's frames (enough to outlast the story)")
    ns = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="emc-chaos-") as tmp:
        started = time.monotonic()
        o = run(ns.seed, ns.frames, ns.duration, Path(tmp), timeout_s=ns.duration * 3 + 300)
        kills = sum(a.kind == "kill" for a in o.done)
        print(f"chaos seed {ns.seed}: {len(o.done)} actions ({kills} kills, {len(o.done) - kills} stops) in "
              f"{time.monotonic() - started:.0f} s; {o.frames} frames: {len(o.rows)} in motion.csv, {len(o.lost)} "
              f"lost ({len(o.lost) / max(kills, 1):.1f} a restart), the log {len(o.logged)} frames")
        for problem in o.problems():
            print(f"FAIL: {problem}")
        if o.problems():
            print(o.output[-6000:])
        return 1 if o.problems() else 0


if __name__ == "__main__":
    sys.exit(main())
