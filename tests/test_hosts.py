"""Graphs across hosts (issue 17): machines in launch files, agents, tcp + CURVE, strangers kept out.

The end-to-end tests put each machine in a Linux network namespace of its own (tests/netns.py: veth
pairs to a bridge, 169.254.17.0/24, no route out), made and removed by the test; they need root, as CI
has. The quick ones (launch files, keys, the bad-input lines) run on loopback.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zmq
import zmq.auth

from launch.agent import node_module_problem
from tests import netns
from tests.conftest import ROOT, graph_processes, launch, node_pid, read_lines, start_launch, wait_for_line, write

PY = sys.executable
FULL_BODY = ROOT / "launch" / "full_body.yaml"


def _keys(tmp: Path, me: str, *others: str) -> Path:
    """A machine's keys folder: its pair (made by the command users run) and the others' public keys."""
    folder = tmp / f"keys_{me}"
    if not (folder / f"{me}.key_secret").exists():
        r = subprocess.run([PY, "-m", "launch.keys", me, "--dir", str(folder)], cwd=ROOT, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    for other in others:
        src = tmp / f"keys_{other}" / f"{other}.key"
        if not src.exists():
            _keys(tmp, other)
        shutil.copy(src, folder / f"{other}.key")
    return folder


def _env(mark: str) -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT), EMC_TEST_MARK=mark)


def _two_hosts(tmp: Path, laptop: str, stage: str, keys: Path, body: str, port: int = 7600) -> Path:
    return write(tmp / "hosts.yaml", f"""
        summary: {tmp}/summary.json
        machines:
          laptop: {laptop}
          stage: {{address: {stage}, port: {port}}}
        keys: {keys}
        launch:
        {body}
    """)


# -- launch files, keys and bad input (loopback, quick) -----------------------------------------------
def test_print_shows_where_each_node_runs_and_each_links_endpoint(tmp_path):
    keys = _keys(tmp_path, "laptop", "stage")
    f = _two_hosts(tmp_path, "169.254.17.1", "169.254.17.2", keys, f"""
          - include: {{file: {FULL_BODY}, args: {{render: false, capture_on: stage, out: {tmp_path}/out}}}}
    """)
    r = launch("--print", str(f))
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "stage      169.254.17.2  (agent: python -m launch.agent --listen 169.254.17.2:7600): capture, segment" in out
    assert "laptop     169.254.17.1  (the launcher): components, skeleton, evaluate" in out
    assert "capture  (nodes.capture)  [required, scheduling batch]  on stage (169.254.17.2)" in out
    assert "in  frame    <- /camera/image  [reliable]  via ipc" in out  # within a host: ipc (and shared memory)
    assert "in  labels   <- /segment/labels  [reliable]  via tcp://169.254.17.2:7602 (tcp+CURVE)" in out
    assert "in  truth    <- /camera/truth  [reliable]  via tcp://169.254.17.2:7601 (tcp+CURVE)" in out
    assert "security: tcp + CURVE" in out
    one = launch("--print", "full_body.yaml", "render:=false")  # one host: as before, no machines
    assert one.returncode == 0 and "machines:" not in one.stdout and " via " not in one.stdout


def test_machine_by_group_and_by_argument_and_unknown_machine_is_one_line(tmp_path):
    keys = _keys(tmp_path, "laptop", "stage")
    f = _two_hosts(tmp_path, "169.254.17.1", "169.254.17.2", keys, """
          - group:
              machine: stage
              launch:
                - node: {name: capture, module: nodes.capture}
          - node: {name: segment, module: nodes.segment}
    """)
    r = launch("--print", str(f))
    assert r.returncode == 0, r.stderr
    assert "capture  (nodes.capture)  on stage" in r.stdout and "segment  (nodes.segment)  on laptop" in r.stdout
    assert "via tcp://169.254.17.2:7601 (tcp+CURVE)" in r.stdout
    r = launch("--print", "full_body.yaml", "capture_on:=stgae")
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "full_body.yaml:" in r.stderr and "node 'capture': machine: unknown machine 'stgae'" in r.stderr


def test_keys_command_makes_a_pair_and_never_overwrites_one(tmp_path):
    r = subprocess.run([PY, "-m", "launch.keys", "stage", "--dir", str(tmp_path / "k")], cwd=ROOT, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    public, secret = zmq.auth.load_certificate(tmp_path / "k" / "stage.key_secret")
    assert secret and zmq.auth.load_certificate(tmp_path / "k" / "stage.key")[0] == public
    assert (tmp_path / "k" / "stage.key_secret").stat().st_mode & 0o077 == 0  # the secret: this user only
    again = subprocess.run([PY, "-m", "launch.keys", "stage", "--dir", str(tmp_path / "k")], cwd=ROOT,
                           capture_output=True, text=True)
    assert again.returncode == 2 and again.stderr.count("\n") == 1 and "already exists" in again.stderr
    assert zmq.auth.load_certificate(tmp_path / "k" / "stage.key_secret")[1] == secret


def test_agent_runs_only_this_projects_node_modules():
    assert node_module_problem("nodes.capture") == ""
    assert "not one of this project's nodes.* modules" in node_module_problem("tests.nodes.ticker")
    assert node_module_problem("os") and node_module_problem("nodes") and node_module_problem("nodes.nope")


@dataclass
class Agent:
    proc: subprocess.Popen
    lines: list[str]


def _agent(cmd: list[str], mark: str) -> Agent:
    proc = subprocess.Popen(cmd, cwd=ROOT, env=_env(mark), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = read_lines(proc)
    assert wait_for_line(lines, "listening on", 20), "".join(lines)
    return Agent(proc, lines)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=10)


def _no_nodes_left(mark: str, timeout: float) -> list[int]:
    deadline = time.monotonic() + timeout
    while graph_processes(mark) and time.monotonic() < deadline:
        time.sleep(0.1)
    return graph_processes(mark)


@pytest.mark.parametrize("case", ["unreachable", "wrong agent key", "launcher key not listed", "outside nodes.",
                                  "stage port taken", "stage folder unwritable", "launcher port taken"])
def test_bad_hosts_input_is_one_line_exit_2_and_nothing_started(tmp_path, case):
    mark = f"{tmp_path}-{case}"
    keys = _keys(tmp_path, "laptop", "stage")
    if case == "wrong agent key":  # the agent holds another pair than the stage.key we have
        (tmp_path / "other").mkdir()
        agent_keys = _keys(tmp_path / "other", "stage")
        shutil.copy(keys / "laptop.key", agent_keys / "laptop.key")
    elif case == "launcher key not listed":
        agent_keys = _keys(tmp_path, "stage")
        (agent_keys / "laptop.key").unlink(missing_ok=True)
    else:
        agent_keys = _keys(tmp_path, "stage", "laptop")
    module = "tests.nodes.ticker" if case == "outside nodes." else "nodes.capture"
    recorder = """
          - arg: {name: rec, default: /proc/emc-rec, type: folder}  # made nowhere: the stage's agent says so
          - node: {name: record, module: nodes.record, machine: stage, params: {path: $(var rec)/session.mcap}}"""
    f = _two_hosts(tmp_path, "{address: 127.0.0.1, port: 17620}", "127.0.0.2", keys, f"""
          - node: {{name: capture, module: {module}, machine: stage, params: {{}}}}{recorder if "folder" in case else ""}
    """, port=17600)
    agent = None if case == "unreachable" else _agent(
        [PY, "-m", "launch.agent", "--listen", "127.0.0.2:17600", "--keys", str(agent_keys)], mark)
    held = socket.create_server(("127.0.0.2" if case == "stage port taken" else "127.0.0.1",
                                 17601 if case == "stage port taken" else 17621)) if "port" in case else None
    try:
        r = launch(str(f), mark=mark, timeout=60)
        assert r.returncode == 2, r.stdout + r.stderr
        assert "Traceback" not in r.stdout + r.stderr
        errors = [line for line in (r.stdout + r.stderr).splitlines() if "error:" in line]
        assert errors, r.stdout + r.stderr
        expected = {"unreachable": "no agent answers at 127.0.0.2:17600",
                    "wrong agent key": "does not hold the key",
                    "launcher key not listed": "does not list this machine's key",
                    "outside nodes.": "node 'capture': machine 'stage': an agent runs only this project's nodes",
                    "stage port taken": "machine 'stage': port 17601 on 127.0.0.2 cannot be bound (Address already "
                                        "in use); stop what holds it (another graph, another program), or move "
                                        "stage's ports in machines: (stage: {address: 127.0.0.2, port: N}",
                    "stage folder unwritable": "rec:=/proc/emc-rec: machine 'stage' cannot make or write this folder",
                    "launcher port taken": "machine 'laptop': port 17621 on 127.0.0.1 cannot be bound"}
        assert expected[case] in errors[0], errors
        assert case != "stage folder unwritable" or errors[0].endswith("); pass rec:= a folder its nodes can write there")
        assert "graph started" not in r.stdout
        assert len(errors) == 1 and r.stderr.count("\n") == 1, r.stderr
        assert not _no_nodes_left(mark, 5)
        if case.endswith(("taken", "unwritable")):  # the agent's session ended with the refusal: it waits for the next
            assert wait_for_line(agent.lines, "session of launcher laptop ended", 5), "".join(agent.lines)
    finally:
        if held is not None:
            held.close()
        if agent is not None:
            _stop(agent.proc)


def test_an_agent_serving_a_launcher_turns_a_second_away_in_one_line_and_the_first_goes_on(tmp_path):
    mark = f"{tmp_path}-busy"
    keys = _keys(tmp_path, "laptop", "stage")
    agent = _agent([PY, "-m", "launch.agent", "--listen", "127.0.0.2:17640", "--keys", str(_keys(tmp_path, "stage",
                                                                                                 "laptop"))], mark)
    files = [write(tmp_path / f"g{i}.yaml", f"""
        summary: {tmp_path}/summary{i}.json
        machines: {{laptop: {{address: 127.0.0.1, port: {17650 + 10 * i}}}, stage: {{address: 127.0.0.2, port: 17640}}}}
        keys: {keys}
        launch:
          - node: {{name: capture, module: nodes.capture, machine: stage, params: {{frames: 150, realtime: true}}}}  # 5 s
    """) for i in (1, 2)]
    first = start_launch(str(files[0]), mark=mark)
    lines = read_lines(first)
    try:
        assert wait_for_line(lines, "graph started", 30), "".join(lines)
        second = launch(str(files[1]), mark=mark, timeout=30)
        code = first.wait(timeout=30)
    finally:
        _stop(first)
        _stop(agent.proc)
    assert second.returncode == 2, second.stdout + second.stderr
    assert second.stderr.count("\n") == 1 and "Traceback" not in second.stderr, second.stderr
    assert (f"error: machine 'stage': the agent at 127.0.0.2:17640 already runs the graph of launcher 'laptop' "
            f"(pid {first.pid}, since ") in second.stderr
    assert "wait for it to end or stop it, then launch again" in second.stderr
    assert code == 0, "".join(lines)  # the first ran to its end, undisturbed
    assert json.loads((tmp_path / "summary1.json").read_text())["nodes"]["capture"]["frames_out"] == 150
    assert not (tmp_path / "summary2.json").exists()


def test_only_the_launchers_key_starts_nodes_through_an_agent_a_peers_key_only_connects(tmp_path):
    mark = f"{tmp_path}-peer"
    stage_keys = _keys(tmp_path, "stage", "laptop", "peer")  # peer: another machine of the graph, listed
    r = subprocess.run([PY, "-m", "launch.agent", "--listen", "127.0.0.2:17670", "--keys", str(stage_keys)], cwd=ROOT,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert "the keys of several machines (laptop, peer); pass --launcher NAME" in r.stderr
    agent = _agent([PY, "-m", "launch.agent", "--listen", "127.0.0.2:17670", "--keys", str(stage_keys),
                    "--launcher", "laptop"], mark)
    f = write(tmp_path / "peer.yaml", f"""
        summary: {tmp_path}/summary.json
        machines: {{peer: {{address: 127.0.0.1, port: 17680}}, stage: {{address: 127.0.0.2, port: 17670}}}}
        keys: {_keys(tmp_path, "peer", "stage")}
        launch:
          - node: {{name: capture, module: nodes.capture, machine: stage, params: {{frames: 5}}}}
    """)
    try:
        assert any("runs nodes.* modules for launcher laptop" in line for line in agent.lines), agent.lines
        r = launch(str(f), mark=mark, timeout=30)
        assert wait_for_line(agent.lines, "refused 1 connection(s) or request(s)", 5), "".join(agent.lines)
    finally:
        _stop(agent.proc)
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    # past the handshake (its key is listed: its nodes may connect), but not a launcher
    assert ("error: machine 'stage': the agent at 127.0.0.2:17670 lets only launcher laptop start nodes (it lists "
            "peer.key for connections only); launch from laptop, or restart that agent with --launcher peer") in r.stderr
    assert "graph started" not in r.stdout and not _no_nodes_left(mark, 2)
    assert not any("connected" in line for line in agent.lines), agent.lines


def test_a_guard_closed_right_after_its_last_watch_lets_the_process_end():
    # a node that ends within the guard thread's 0.1 s poll of its last watch left a monitor open: term() hung
    code = """
import zmq
from pathlib import Path
from graph.security import Guard, Security
ctx = zmq.Context.instance()
guard = Guard(ctx, Security(Path("none"), "me", {}, insecure=True))
socks = [ctx.socket(zmq.XPUB) for _ in range(4)]
for s in socks:
    s.bind("tcp://127.0.0.1:*")
    guard.watch(s)
for s in socks:
    s.close(linger=0)
guard.close()
ctx.term()
print("ended")
"""
    for _ in range(3):
        r = subprocess.run([PY, "-c", code], cwd=ROOT, env=_env("guard"), capture_output=True, text=True, timeout=20)
        assert r.returncode == 0 and r.stdout == "ended\n", r.stderr


def test_insecure_is_plaintext_only_when_both_sides_say_so_with_a_warning(tmp_path):
    mark = f"{tmp_path}-insecure"
    f = write(tmp_path / "plain.yaml", f"""
        summary: {tmp_path}/summary.json
        machines: {{laptop: 127.0.0.1, stage: {{address: 127.0.0.2, port: 17610}}}}
        insecure: true
        launch:
          - node: {{name: capture, module: nodes.capture, machine: stage, params: {{frames: 5}}}}
    """)
    agent = _agent([PY, "-m", "launch.agent", "--listen", "127.0.0.2:17610", "--name", "stage", "--insecure",
                    "--keys", str(tmp_path / "none")], mark)
    try:
        assert any("warning: --insecure" in line for line in agent.lines)
        r = launch(str(f), mark=mark, timeout=60)
    finally:
        _stop(agent.proc)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "warning: insecure: true: tcp between the machines is plaintext" in r.stderr
    assert "[capture] captured 5 frames" in r.stdout  # its lines come through the agent
    assert "capture" in json.loads((tmp_path / "summary.json").read_text())["nodes"]  # its stats came over tcp
    assert not _no_nodes_left(mark, 5)


# -- across network namespaces ---------------------------------------------------------------------
@dataclass
class Hosts:
    net: netns.Net
    tmp: Path
    mark: str
    keys: dict[str, Path]
    agent: Agent

    def file(self, body: str) -> Path:
        return _two_hosts(self.tmp, self.net.machines["laptop"], self.net.machines["stage"], self.keys["laptop"], body)

    def start(self, *args: str) -> tuple[subprocess.Popen, list[str]]:
        proc = subprocess.Popen(self.net.cmd("laptop", PY, "-m", "launch", *args), cwd=ROOT, env=_env(self.mark),
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        return proc, read_lines(proc)


@pytest.fixture
def hosts(tmp_path) -> Iterator[Hosts]:
    """laptop (the launcher), stage (an agent) and a stranger's machine, each a namespace; all removed after,
    and every process the test started killed."""
    assert netns.available(), "these tests make network namespaces: run them as root (CI does)"
    mark = f"hosts-{tmp_path.name}"
    keys = {"laptop": _keys(tmp_path, "laptop", "stage"), "stage": _keys(tmp_path, "stage", "laptop")}
    with netns.network("laptop", "stage", "stranger") as net:
        agent = None
        try:
            agent = _agent(net.cmd("stage", PY, "-m", "launch.agent", "--listen", f"{net.machines['stage']}:7600",
                                   "--keys", str(keys["stage"])), mark)
            yield Hosts(net, tmp_path, mark, keys, agent)
        finally:
            if agent is not None:
                _stop(agent.proc)
            for pid in graph_processes(mark):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass


STRANGER = r"""
import json, sys, time, zmq, zmq.auth
laptop, stage, keys, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
ctx = zmq.Context.instance()
mine_pub, mine_sec = zmq.auth.load_certificate(keys + "/stranger.key_secret")
stage_pub = zmq.auth.load_certificate(keys + "/stage.key")[0]   # public keys are public: it may know them
laptop_pub = zmq.auth.load_certificate(keys + "/laptop.key")[0]
def sock(kind, endpoint, server=None):
    s = ctx.socket(kind)
    s.setsockopt(zmq.LINGER, 0)
    if server is not None:
        s.curve_publickey, s.curve_secretkey, s.curve_serverkey = mine_pub, mine_sec, server
    if kind == zmq.SUB:
        s.setsockopt(zmq.SUBSCRIBE, b"")
    s.connect(endpoint)
    return s
got = 0
subs = [sock(zmq.SUB, f"tcp://{stage}:{p}", k) for p in (7601, 7602) for k in (None, stage_pub)]
pushes = [sock(zmq.PUSH, f"tcp://{laptop}:7601", k) for k in (None, laptop_pub)]
dealers = [sock(zmq.DEALER, f"tcp://{stage}:7600", k) for k in (None, stage_pub)]
end = time.monotonic() + seconds
while time.monotonic() < end:
    for s in pushes:   # inject: a forged end of the capture, and a forged heartbeat
        for msg in ({"node": "capture", "event": "final", "stats": {}}, {"node": "segment", "event": "beat"}):
            try:
                s.send_json(msg, zmq.NOBLOCK)
            except zmq.Again:
                pass
    for s in dealers:  # start a node of its own through the agent
        for msg in ({"op": "hello", "launcher": "stranger"},
                    {"op": "start", "node": "intruder", "config": {"module": "nodes.capture", "name": "intruder"}}):
            try:
                s.send_json(msg, zmq.NOBLOCK)
            except zmq.Again:
                pass
    for s in subs + dealers:
        while s.poll(0):
            s.recv_multipart()
            got += 1
    time.sleep(0.1)
print(json.dumps({"received": got}))
"""


@pytest.mark.slow
def test_two_hosts_give_the_one_host_motion_csv_and_strangers_get_nothing_in(hosts, tmp_path):
    frames = 150
    one = launch(str(FULL_BODY), "render:=false", f"frames:={frames}", f"out:={tmp_path}/one", "--quiet", timeout=180)
    assert one.returncode == 0, one.stdout + one.stderr
    f = hosts.file(f"""
          - include: {{file: {FULL_BODY}, args: {{render: false, frames: {frames}, out: {tmp_path}/two, capture_on: stage}}}}
    """)
    stranger_keys = _keys(tmp_path, "stranger", "stage", "laptop")  # its own pair: listed nowhere
    proc, lines = hosts.start(str(f))
    try:
        assert wait_for_line(lines, "[launch    ] graph started", 90), "".join(lines)
        stranger = subprocess.run(hosts.net.cmd("stranger", PY, "-c", STRANGER, hosts.net.machines["laptop"],
                                                hosts.net.machines["stage"], str(stranger_keys), "2.5"),
                                  cwd=ROOT, env=_env(hosts.mark), capture_output=True, text=True, timeout=60)
        assert stranger.returncode == 0, stranger.stderr
        code = proc.wait(timeout=120)
    finally:
        _stop(proc)
    out = "".join(lines)
    assert code == 0, out
    assert (tmp_path / "two" / "motion.csv").read_bytes() == (tmp_path / "one" / "motion.csv").read_bytes()
    assert json.loads(stranger.stdout)["received"] == 0  # subscribed, plain and with its own key: got nothing
    summary = json.loads((tmp_path / "summary.json").read_text())
    refused = summary["security"]["refused"]
    assert refused["launcher (laptop)"] > 0, refused  # its forged reports were turned away at the handshake
    assert refused["agent (stage)"] > 0, refused  # and so were its hellos and starts
    assert refused["segment"] > 0 and refused["capture"] > 0, refused  # and its subscriptions
    assert summary["nodes"]["capture"]["frames_out"] == 2 * frames  # images and truths: no forged "final"
    assert not any("intruder" in line for line in hosts.agent.lines)
    assert "security: refused" in out
    assert abs(summary["machines"]["stage"]["clock_offset_ms"]) < 50  # one kernel's clock: offset ~ 0
    assert not _no_nodes_left(hosts.mark, 5)


def _live(hosts: Hosts, tmp_path: Path, body: str) -> tuple[subprocess.Popen, list[str]]:
    proc, lines = hosts.start(str(hosts.file(body)))
    assert wait_for_line(lines, "[launch    ] graph started", 90), "".join(lines)
    time.sleep(1.0)
    assert not any("lost" in line for line in lines), "".join(lines)  # a healthy graph until the test acts
    return proc, lines


@pytest.mark.slow
@pytest.mark.parametrize("how", ["link down", "agent SIGKILL"])
def test_losing_the_machine_of_a_required_node_names_it_and_stops_the_graph(hosts, tmp_path, how):
    proc, lines = _live(hosts, tmp_path, f"""
          - include: {{file: {FULL_BODY}, args: {{render: false, realtime: true, evaluate: false,
                       out: {tmp_path}/out, capture_on: stage}}}}
    """)
    try:
        t0 = time.monotonic()
        if how == "link down":
            hosts.net.cut("stage")
        else:
            hosts.agent.proc.kill()  # `ip netns exec` execs: this is the agent itself
        line = wait_for_line(lines, "machine 'stage'", 10)
        named = time.monotonic() - t0
        code = proc.wait(timeout=60)
    finally:
        _stop(proc)
    out = "".join(lines)
    assert line and "lost" in line and "169.254.17.2:7600" in line, out
    assert named < 5.0, f"named after {named:.1f} s"
    assert code == 1, out
    assert "error: required node 'capture' on machine 'stage' was lost with machine 'stage'" in out
    # the launcher's nodes stopped; the stage's agent stopped its own when the launcher went quiet (link down)
    # or they died with their agent (SIGKILL)
    assert not _no_nodes_left(hosts.mark, 6), "a node process is left"


@pytest.mark.slow
def test_a_lost_machine_of_nodes_not_required_lets_the_graph_go_on(hosts, tmp_path):
    proc, lines = _live(hosts, tmp_path, f"""
          - include: {{file: {FULL_BODY}, args: {{render: false, realtime: true, evaluate: false, frames: 240,
                       out: {tmp_path}/out}}}}
          - node: {{name: watcher, module: nodes.skeleton.evaluator, machine: stage, delivery: latest,
                    params: {{body: full_body}}}}
    """)
    try:
        hosts.agent.proc.kill()
        assert wait_for_line(lines, "machine 'stage'", 5.0), "".join(lines)
        code = proc.wait(timeout=60)
    finally:
        _stop(proc)
    out = "".join(lines)
    assert "node 'watcher' on machine 'stage' was lost with machine 'stage'; the graph goes on without it" in out
    assert code == 1, out  # a node died, the rest ran to the end
    assert len((tmp_path / "out" / "motion.csv").read_text().splitlines()) > 200
    assert not _no_nodes_left(hosts.mark, 5)


@pytest.mark.slow
def test_a_sigkilled_launcher_leaves_no_node_on_any_agent(hosts, tmp_path):
    proc, lines = _live(hosts, tmp_path, f"""
          - include: {{file: {FULL_BODY}, args: {{render: false, realtime: true, out: {tmp_path}/out,
                       capture_on: stage}}}}
    """)
    remote = [p for p in graph_processes(hosts.mark) if b"emc-stage-" in Path(f"/proc/{p}/cmdline").read_bytes()]
    assert len(remote) == 2, "".join(lines)  # capture and segment, run by the agent
    proc.kill()
    proc.wait()
    t0 = time.monotonic()
    left = _no_nodes_left(hosts.mark, 5.0)
    assert not left, f"still running {time.monotonic() - t0:.1f} s after the launcher died: {left}"
    assert wait_for_line(hosts.agent.lines, "launcher laptop gone: no heartbeat", 2), "".join(hosts.agent.lines)
    assert hosts.agent.proc.poll() is None  # the agent waits for the next launcher


@pytest.mark.slow
def test_a_remote_respawn_node_killed_on_its_machine_comes_back_and_the_graph_goes_on(hosts, tmp_path):
    proc, lines = _live(hosts, tmp_path, f"""
          - include: {{file: {FULL_BODY}, args: {{render: false, realtime: true, evaluate: false, frames: 180,
                       respawn: true, out: {tmp_path}/out, capture_on: stage}}}}
    """)
    try:
        first = node_pid(hosts.mark, "segment")
        assert b"emc-stage-" in Path(f"/proc/{first}/cmdline").read_bytes()  # the agent's: its run folder
        os.kill(first, signal.SIGKILL)
        assert wait_for_line(lines, "respawning segment (1/20)", 10), "".join(lines)
        code = proc.wait(timeout=60)
    finally:
        _stop(proc)
    out = "".join(lines)
    assert code == 0, out
    assert "node 'segment' exited with status -9; respawn in 1 s" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["watchdog"]["restarts"]["segment"] == ["exit status -9"]
    assert summary["nodes"]["segment"]["frames_in"] > 0  # the respawned one's stats: it took frames
    assert summary["nodes"]["skeleton"]["frames_in"] > summary["nodes"]["segment"]["frames_in"] // 2
    assert not _no_nodes_left(hosts.mark, 5)


@pytest.mark.slow
def test_a_link_that_blinks_for_a_second_loses_no_machine_and_messages_flow_again(hosts, tmp_path):
    proc, lines = _live(hosts, tmp_path, f"""
          - include: {{file: {FULL_BODY}, args: {{render: false, realtime: true, evaluate: false, frames: 180,
                       out: {tmp_path}/out, capture_on: stage}}}}
    """)
    try:
        hosts.net.cut("stage")  # a third of the 3 s after which a machine counts as lost
        time.sleep(1.0)
        hosts.net.restore("stage")
        code = proc.wait(timeout=60)
    finally:
        _stop(proc)
    out = "".join(lines)
    assert code == 0, out
    assert "lost" not in out and "shutting down" not in out, out
    summary = json.loads((tmp_path / "summary.json").read_text())
    components = summary["nodes"]["components"]  # the blink held the label images back: late, or dropped as stale
    assert components["latency_ms_p99"] > 500 or components["dropped"] >= 10, components
    rows = (tmp_path / "out" / "motion.csv").read_text().splitlines()
    assert int(rows[-1].split(",")[0]) >= 170, rows[-1][:40]  # and frames from after it reached the skeleton
    assert not _no_nodes_left(hosts.mark, 5)


@pytest.mark.slow
def test_tools_on_the_launchers_machine_watch_topics_of_another_host_through_curve(hosts, tmp_path):
    proc, lines = hosts.start(str(hosts.file(f"""
          - include: {{file: {FULL_BODY}, args: {{render: false, realtime: true, frames: 900, out: {tmp_path}/out,
                       capture_on: stage}}}}
    """)), "--log-dir", str(tmp_path / "logs"))
    try:
        assert wait_for_line(lines, "[launch    ] graph started", 90), "".join(lines)
        graph = str(tmp_path / "logs" / "graph.json")
        tools = {name: subprocess.Popen(hosts.net.cmd("laptop", PY, "-m", "launch.tools", "--graph", graph, *argv),
                                        cwd=ROOT, env=_env(hosts.mark), stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True)
                 for name, argv in {"echo": ["echo", "/camera/truth", "--once", "--field", "header.seq"],
                                    "hz": ["hz", "/segment/labels", "--window", "1.5"],
                                    "stats": ["stats", "--once"]}.items()}
        done = {name: (t.wait(timeout=60), t.stdout.read(), t.stderr.read()) for name, t in tools.items()}
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        _stop(proc)
    for name, (code, stdout, stderr) in done.items():
        assert code == 0, (name, stdout, stderr)
    assert int(done["echo"][1]) >= 0  # a truth published by capture on the stage
    hz = done["hz"][1]
    assert hz.startswith("/segment/labels: ") and 10 < float(hz.split()[1]) < 60, hz  # ~30 Hz, from the stage
    rows = {line.split()[0]: line.split() for line in done["stats"][1].splitlines()[1:]}
    assert rows["capture"][1] != "-" and rows["segment"][1] != "-", done["stats"][1]  # the stage's nodes' /stats
    assert not _no_nodes_left(hosts.mark, 5)
