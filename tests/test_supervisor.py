"""Real graphs of real processes: delivery, shutdown, respawn, required nodes, orphans."""

import json
import os
import signal
import subprocess
import time

import pytest

from graph import shm
from tests.conftest import graph_processes, launch, read_lines, start_launch, write


def chain(tmp_path, count=200, rate=0.0, relay="", sink_delay=0.0, extra=""):
    return write(tmp_path / "chain.yaml", f"""
        launch:
          - node: {{name: ticker, module: tests.nodes.ticker, params: {{count: {count}, rate_hz: {rate},
                    width: 320, height: 240}}}}
          - node: {{name: relay, module: tests.nodes.relay {relay}}}
          - node: {{name: sink, module: tests.nodes.sink, params: {{result: {tmp_path}/result.json,
                    delay_s: {sink_delay}}}}}
        {extra}
    """)


def result(tmp_path):
    return json.loads((tmp_path / "result.json").read_text())


@pytest.mark.parametrize("transport", ["ipc", "tcp"])  # ipc: frames through shared memory; tcp: in the socket
def test_lossless_chain_delivers_every_frame_in_order(tmp_path, transport):
    f = chain(tmp_path, count=300, sink_delay=0.002)
    f.write_text(f"network: {{transport: {transport}}}\n" + f.read_text())
    r = launch(str(f), "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    res = result(tmp_path)
    assert res["seqs"] == list(range(300)) and res["pixels_ok"]
    assert "sink" in r.stdout and "300" in r.stdout  # the summary table


def test_latest_delivery_drops_stale_frames_for_a_slow_node(tmp_path):
    f = chain(tmp_path, count=60, rate=60.0, sink_delay=0.05,
              relay=", delivery: latest").read_text().replace("delay_s: 0.05}", "delay_s: 0.05}, delivery: latest")
    (tmp_path / "chain.yaml").write_text(f)
    r = launch(str(tmp_path / "chain.yaml"), "--quiet")
    assert r.returncode == 0, r.stdout
    seqs = result(tmp_path)["seqs"]
    assert 5 <= len(seqs) < 45  # a 20 Hz sink on a 60 Hz stream: skips frames, never queues them
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_required_node_death_shuts_the_graph_down(tmp_path):
    # the ticker alone would run for 500 s (100000 frames at 200 Hz): only a shutdown ends this run in time
    f = chain(tmp_path, count=100000, rate=200.0, relay=", required: true, params: {crash_after: 20}")
    t0 = time.monotonic()
    try:
        r = launch(str(f), timeout=60, mark=str(tmp_path))
    except subprocess.TimeoutExpired:
        pytest.fail("the graph went on after its required node died (still running after 60 s)")
    elapsed = time.monotonic() - t0
    assert r.returncode == 1, r.stdout
    assert "required node 'relay' exited with status 3" in r.stdout
    assert "shutting down: required node 'relay' died" in r.stdout
    assert "the graph goes on without it" not in r.stdout
    assert elapsed < 30, f"{elapsed:.1f} s: the graph was not stopped at once"  # a real run: about 3 s
    assert not graph_processes(str(tmp_path))
    ticker = next(line for line in r.stdout.splitlines() if line.startswith("ticker "))
    assert int(ticker.split()[2]) < 100000, ticker  # the source was stopped, not run to its end
    assert len(result(tmp_path)["seqs"]) <= 20  # the sink got what the relay passed on before it died


def test_respawned_node_comes_back_and_the_graph_goes_on(tmp_path):
    f = chain(tmp_path, count=300, rate=100.0,
              relay=", respawn: true, respawn_delay: 0.2, max_respawns: 5, params: {crash_after: 60}")
    r = launch(str(f), timeout=90)
    assert r.returncode == 0, r.stdout
    assert "respawning relay (1/5)" in r.stdout
    seqs = result(tmp_path)["seqs"]
    assert max(seqs) > 150  # frames that only the respawned relay can have passed on


def _start(args, tmp_path):
    return start_launch(*args, mark=str(tmp_path))


def _wait_started(proc, marker, n=3, timeout=30):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len(graph_processes(marker)) >= n:
            return
        time.sleep(0.05)
    raise AssertionError("graph did not start")


def test_ctrl_c_stops_everything_and_flushes_outputs(tmp_path):
    proc = _start([str(chain(tmp_path, count=100000, rate=100.0))], tmp_path)
    lines = read_lines(proc)
    deadline = time.monotonic() + 60  # however long the nodes take to start on a loaded machine
    while not any("graph started" in line for line in lines) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert any("graph started" in line for line in lines), "".join(lines)
    time.sleep(1.5)  # frames flowing
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=20)
    assert time.monotonic() - t0 < 10
    out = "".join(lines)
    assert proc.returncode == 130, out
    assert not graph_processes(str(tmp_path))
    seqs = result(tmp_path)["seqs"]  # the sink's on_end ran: its output is complete and valid
    assert seqs and seqs == list(range(len(seqs))), out


def _rings_of(pids):
    return [p for p in shm.SHM_DIR.glob("emc*.*.*.*") if int(p.name.split(".")[-3]) in pids]


def test_sigkill_of_the_launcher_leaves_no_node_behind(tmp_path):
    proc = _start([str(chain(tmp_path, count=100000, rate=100.0))], tmp_path)
    _wait_started(proc, str(tmp_path))
    pids = set(graph_processes(str(tmp_path)))
    deadline = time.monotonic() + 20
    while not _rings_of(pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _rings_of(pids)  # 320x240 frames go through shared memory
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 5
    while graph_processes(str(tmp_path)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not graph_processes(str(tmp_path))
    shm.remove_orphans()  # what the next launch does first: the dead writers' rings go
    assert not _rings_of(pids)


def test_node_input_error_exits_2_with_one_line(tmp_path):
    f = write(tmp_path / "cap.yaml", f"""
        launch:
          - node: {{name: capture, module: nodes.capture, params: {{source: {tmp_path}/missing.mp4}}}}
    """)
    r = launch(str(f))
    assert r.returncode == 2
    errors = [line for line in r.stdout.splitlines() if "error:" in line]
    assert len(errors) == 1 and "missing.mp4: no such file or folder" in errors[0], r.stdout
    assert "Traceback" not in r.stdout + r.stderr


def test_nice_and_scheduling_policy_apply_per_node(tmp_path):
    f = chain(tmp_path, count=100000, rate=100.0).read_text().replace(
        "module: tests.nodes.relay", "module: tests.nodes.relay, nice: 7, scheduling: batch")
    (tmp_path / "nice.yaml").write_text(f)
    proc = _start([str(tmp_path / "nice.yaml")], tmp_path)
    try:
        _wait_started(proc, str(tmp_path))
        nices, policies = {}, {}
        for pid in graph_processes(str(tmp_path)):
            name = open(f"/proc/{pid}/cmdline").read().rsplit("/", 1)[-1].split(".json")[0]
            nices[name] = int(open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[16])
            policies[name] = os.sched_getscheduler(pid)
        assert nices == {"ticker": 0, "relay": 7, "sink": 0}, nices
        assert policies == {"ticker": os.SCHED_OTHER, "relay": os.SCHED_BATCH, "sink": os.SCHED_OTHER}, policies
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=20)
