"""The watchdog against real graphs: a hung node is named within 5 s, and stall_timeout acts as declared.

A node is hung here with SIGSTOP, as a user would find one (a driver stuck in a read, a swapped-out
process): nothing of it runs, its heartbeat thread included.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from tests.conftest import ROOT, graph_processes, node_pid, read_lines, start_launch, wait_for_line, write

pytestmark = pytest.mark.slow

NAMED_WITHIN_S = 5.0  # the promise, on the launcher's own clock: "no heartbeat for X s" with X <= 5
STOP_S = 8.0


def _stop_for(pid: int, seconds: float) -> None:
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        os.kill(pid, signal.SIGCONT)


def _started(lines: list[str]) -> None:
    assert wait_for_line(lines, "graph started", 90), "".join(lines)[-3000:]


@pytest.mark.parametrize("realtime", ["false", "true"])
def test_a_stopped_segment_is_named_within_5_s(tmp_path, realtime):
    out, logs, mark = tmp_path / "out", tmp_path / "logs", str(tmp_path)
    proc = start_launch("full_body.yaml", f"out:={out}", "render:=false", "frames:=100000",
                        f"realtime:={realtime}", "--log-dir", str(logs), mark=mark)
    lines = read_lines(proc)
    try:
        _started(lines)
        time.sleep(2.0)  # frames flowing
        seg = node_pid(mark, "segment")
        os.kill(seg, signal.SIGSTOP)
        try:
            line = wait_for_line(lines, "watchdog: segment stalled", 20)
            assert line, "".join(lines)[-3000:]
            silent = float(re.search(r"no heartbeat for ([\d.]+) s", line).group(1))
            assert silent <= NAMED_WITHIN_S, line
            assert "inputs frame" in line and "queued" in line, line
            if realtime == "false":  # lossless: the graph says it waits, and on whom
                assert "the graph waits on segment: capture blocked" in line, line
                r = subprocess.run([sys.executable, "-m", "launch.tools", "--graph", str(logs / "graph.json"),
                                    "stats", "--once"], cwd=ROOT, capture_output=True, text=True, timeout=30,
                                   env=dict(os.environ, PYTHONPATH=str(ROOT)))
                row = next((x for x in r.stdout.splitlines() if x.startswith("segment ")), "")
                assert "stalled" in row, r.stdout
                assert "watchdog: segment stalled" in r.stdout, r.stdout
            else:  # live: segment reads `latest`, nothing waits on it
                assert "nothing waits on it" in line, line
            time.sleep(max(0.0, STOP_S - 3.5))
        finally:
            os.kill(seg, signal.SIGCONT)
        assert wait_for_line(lines, "watchdog: segment resumed after", 20), "".join(lines)[-3000:]
        time.sleep(1.0)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    summary = json.loads((out / "summary.json").read_text())
    stalls = [s for s in summary["watchdog"]["stalls"] if s["node"] == "segment"]
    assert len(stalls) == 1 and stalls[0]["for_s"] >= 5.0 and not stalls[0]["ongoing"], summary["watchdog"]
    others = [s["node"] for s in summary["watchdog"]["stalls"] if s["node"] != "segment"]
    assert not others, summary["watchdog"]  # only the culprit is named, not the nodes it starved or held up
    if realtime == "true":  # the camera went on at its rate through the stall: a stalled reader held nobody up
        assert summary["nodes"]["capture"]["fps"] > 20, summary["nodes"]["capture"]
    assert not graph_processes(mark)


def _chain(tmp_path, relay: str):
    """A lossless 100 Hz stream through a relay that the test hangs."""
    return write(tmp_path / "chain.yaml", f"""
        summary: {tmp_path}/summary.json
        launch:
          - node: {{name: ticker, module: tests.nodes.ticker, params: {{count: 1200, rate_hz: 100, live: false}}}}
          - node: {{name: relay, module: tests.nodes.relay, {relay}}}
          - node: {{name: sink, module: tests.nodes.sink, params: {{result: {tmp_path}/result.json}}}}
    """)


def _hang_relay(lines: list[str], mark: str) -> None:
    """Once the chain flows, the relay stopped for good: only the watchdog can end this."""
    _started(lines)
    time.sleep(1.5)
    os.kill(node_pid(mark, "relay"), signal.SIGSTOP)


def test_stall_timeout_restarts_a_respawn_node_and_counts_what_it_held(tmp_path):
    f = _chain(tmp_path, "respawn: true, respawn_delay: 0.2, stall_timeout: 2")
    mark = str(tmp_path)
    proc = start_launch(str(f), mark=mark)
    lines = read_lines(proc)
    try:
        _hang_relay(lines, mark)
        assert wait_for_line(lines, "killed, to be restarted", 30), "".join(lines)[-3000:]
        assert wait_for_line(lines, "respawning relay (1/3)", 30), "".join(lines)[-3000:]
        proc.wait(timeout=90)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=60)
    out = "".join(lines)
    assert proc.returncode == 0, out[-3000:]
    seqs = json.loads((tmp_path / "result.json").read_text())["seqs"]
    wd = json.loads((tmp_path / "summary.json").read_text())["watchdog"]
    lost = wd["lost"]
    # every frame the ticker published reached the sink or is counted lost, with the restart as the reason
    assert len(seqs) + lost["frames"] == 1200, (len(seqs), lost)
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert 0 < lost["frames"] <= 64, lost  # what the relay held (queues and shared-memory slots), not the stall
    assert all(r.startswith("relay restarted (killed after it stalled") for r in lost["by_reason"]), lost
    assert wd["nodes"]["relay"]["restarts"] == 1 and wd["stalls"][0]["action"] == "killed and restarted", wd
    assert not graph_processes(mark)


def test_stall_timeout_of_a_required_node_stops_the_graph(tmp_path):
    f = _chain(tmp_path, "required: true, stall_timeout: 2")
    mark = str(tmp_path)
    proc = start_launch(str(f), mark=mark)
    lines = read_lines(proc)
    try:
        _hang_relay(lines, mark)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    out = "".join(lines)
    assert proc.returncode == 1, out[-3000:]
    assert re.search(r"error: required node 'relay' stalled [\d.]+ s \(stall_timeout 2 s\): stopping the graph", out), out
    assert "shutting down: required node 'relay' stalled" in out
    assert not graph_processes(mark)
