"""Introspection tools against a live graph of real processes."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.conftest import ROOT, write

pytestmark = pytest.mark.slow


def tool(*args, timeout=30):
    return subprocess.run([sys.executable, "-m", "launch.tools", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ, PYTHONPATH=str(ROOT)))


def test_tools_watch_a_running_graph(tmp_path):
    f = write(tmp_path / "g.yaml", f"""
        launch:
          - node: {{name: ticker, module: tests.nodes.ticker, params: {{count: 100000, rate_hz: 50}}}}
          - node: {{name: sink, module: tests.nodes.sink, params: {{result: {tmp_path}/r.json, topic: /test/frames}}}}
    """)
    logs = tmp_path / "logs"
    started_ns = time.time_ns()
    proc = subprocess.Popen([sys.executable, "-m", "launch", str(f), "--log-dir", str(logs / "run")], cwd=ROOT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    graph = logs / "run" / "graph.json"
    try:
        deadline = time.monotonic() + 30
        while not graph.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(2.0)
        g = ["--graph", str(graph)]
        r = tool(*g, "topics")
        assert r.returncode == 0 and "/test/frames" in r.stdout and "ticker -> sink[reliable]" in r.stdout
        r = tool(*g, "echo", "/test/frames", "--once", "--field", "header")
        assert r.returncode == 0, r.stderr
        first = json.loads(r.stdout)  # a sample the running ticker sent: stamped after our start, before now
        assert started_ns < first["stamp_ns"] < time.time_ns(), first
        r = tool(*g, "echo", "/test/frames", "--once", "--field", "header.seq")
        assert r.returncode == 0 and int(r.stdout) > first["seq"], (r.stdout, first)  # the stream goes on
        r = tool(*g, "hz", "/test/frames", "--window", "1.5")
        rate = float(r.stdout.split(":")[1].split("Hz")[0])
        assert r.returncode == 0 and 40 <= rate <= 60
        r = tool(*g, "bw", "/test/frames", "--window", "1.0")
        assert r.returncode == 0 and "kB per message" in r.stdout
        r = tool(*g, "stats", "--once")
        assert r.returncode == 0 and "ticker" in r.stdout and "sink" in r.stdout
        r = tool(*g, "graph", "--format", "dot")
        assert '"ticker" -> "sink"' in r.stdout
        r = tool(*g, "echo", "/nope", "--once")
        assert r.returncode == 2 and "unknown topic /nope" in r.stderr
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)


def test_bench_help_names_every_section_and_an_unknown_one_is_one_line_and_exit_2():
    from bench.__main__ import ABOUT, EXTRA, SECTIONS
    assert set(ABOUT) == set(SECTIONS) | set(EXTRA)
    ok = subprocess.run([sys.executable, "-m", "bench", "--help"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and all(f"  {name} " in ok.stdout for name in ABOUT), ok.stdout
    bad = subprocess.run([sys.executable, "-m", "bench", "nope"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "nope" in bad.stderr and not bad.stdout
