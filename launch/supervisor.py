"""Process supervision: the only place that starts, watches and stops node processes.

Life of a launch: start every node (each its own process, killed by the
kernel if the launcher dies), wait until all report ready and listen on the
control topic, broadcast `start`, then watch: restart a node with `respawn`,
shut everything down when a `required` node dies, and finish when every node
has exited after end of stream. Shutdown is `stop` + SIGINT, then SIGTERM
after `sigterm_timeout`, then SIGKILL after `sigkill_timeout`. The watchdog
(launch/watchdog.py) names stalled nodes as they stall; past a node's
`stall_timeout` the supervisor acts on it as on a death: kill and respawn,
or stop the graph for a required node.

A node on another machine (`machine:`) is started by that machine's agent (launch/remote.py is the
launcher's side): its process is a `RemoteProc`, driven like a local `Popen`, its output lines come
through the agent, and it reports readiness, beats and stats to this launcher's tcp control and report
sockets (CURVE). A remote node's respawn is the same restart, asked of its agent (its process, its ipc
and tcp endpoints are made afresh there). A lost machine counts as the death of each of its nodes, named
with the machine, never respawned (nothing would answer).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import zmq

from graph.security import Guard, Security
from launch.plan import Plan, PlannedNode
from launch.remote import LOST, AgentLink
from launch.watchdog import Watchdog

READY_TIMEOUT_S = 60.0


POLICIES = {"normal": os.SCHED_OTHER, "batch": os.SCHED_BATCH}


def _child_setup(nice: int, scheduling: str) -> Callable[[], None]:
    def setup() -> None:  # in the child, before exec
        import ctypes

        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG: die with the launcher
        if nice:
            os.nice(nice)
        if scheduling != "normal":
            try:
                os.sched_setscheduler(0, POLICIES[scheduling], os.sched_param(0))
            except OSError:
                pass  # a sandbox that forbids it: the policy only tunes throughput

    return setup


@dataclass
class Child:
    node: PlannedNode
    config_path: Path
    log: IO[str]
    proc: subprocess.Popen | None = None
    respawns: int = 0
    ready: bool = False
    exit_code: int | None = None
    restart_at: float = 0.0
    final_stats: dict[str, Any] | None = None
    reader: threading.Thread | None = None
    kill_reason: str = ""  # why the supervisor killed it (the watchdog), for the frames it lost

    @property
    def spec(self) -> Any:
        return self.node.source.spec


@dataclass
class Supervisor:
    plan: Plan
    run_dir: Path
    log_dir: Path
    sigterm_timeout: float = 8.0
    sigkill_timeout: float = 3.0
    quiet: bool = False
    children: dict[str, Child] = field(default_factory=dict)
    _print_lock: threading.Lock = field(default_factory=threading.Lock)
    _errors_said: set[str] = field(default_factory=set)  # one line per problem, however many nodes hit it
    _signalled: int = 0
    _state_at: float = 0.0
    agents: dict[str, AgentLink] = field(default_factory=dict)  # machine -> its agent, for remote nodes
    security: Security | None = None

    def __post_init__(self) -> None:
        self.watchdog = Watchdog(self.plan)
        self.ctx = zmq.Context.instance()
        self.control = self.ctx.socket(zmq.XPUB)
        self.control.setsockopt(zmq.XPUB_VERBOSE, 1)
        self.control_endpoint = f"ipc://{self.run_dir}/control"
        self.control.bind(self.control_endpoint)
        self.report = self.ctx.socket(zmq.PULL)
        self.report_endpoint = f"ipc://{self.run_dir}/report"
        self.report.bind(self.report_endpoint)
        self.controls, self.reports = [self.control], [self.report]
        self.guard: Guard | None = None
        self.remote_control = self.remote_report = ""
        desc = self.plan.desc
        if self.plan.hosts and desc is not None:  # remote nodes reach us on our machine's address, CURVE
            me = desc.machines[desc.launcher]
            self.remote_control, self.remote_report = (f"tcp://{me.address}:{me.port}", f"tcp://{me.address}:{me.port + 1}")
            if self.security is not None:
                self.guard = Guard(self.ctx, self.security)
            for kind, endpoint in ((zmq.XPUB, self.remote_control), (zmq.PULL, self.remote_report)):
                sock = self.ctx.socket(kind)
                if kind == zmq.XPUB:
                    sock.setsockopt(zmq.XPUB_VERBOSE, 1)
                if self.security is not None:
                    self.security.serve(sock, endpoint)
                if self.guard is not None:
                    self.guard.watch(sock)
                sock.bind(endpoint)
                (self.controls if kind == zmq.XPUB else self.reports).append(sock)
        self._reports = zmq.Poller()
        for sock in self.reports:
            self._reports.register(sock, zmq.POLLIN)
        self.control_subscribers = 0
        self.started = False
        self.gone: list[str] = []  # nodes whose streams have ended for good
        self.log_dir.mkdir(parents=True, exist_ok=True)
        width = max(len(n.name) for n in self.plan.nodes) if self.plan.nodes else 4
        self._width = width
        for node in self.plan.nodes:
            cfg = self.run_dir / f"{node.name}.json"
            if node.machine:
                config = node.config(self.remote_control, self.remote_report, str(self.run_dir))
            else:
                config = node.config(self.control_endpoint, self.report_endpoint, str(self.run_dir))
            cfg.write_text(json.dumps(config))
            log = open(self.log_dir / f"{node.name}.log", "a", buffering=1)
            self.children[node.name] = Child(node, cfg, log)

    # -- output --------------------------------------------------------------------
    def say(self, text: str, name: str = "launch") -> None:
        with self._print_lock:
            if not self.quiet or name == "launch":
                print(f"[{name:<{self._width}}] {text}", flush=True)

    def _pump(self, child: Child, stream: IO[bytes]) -> None:
        for raw in iter(stream.readline, b""):
            self._line(child, raw.decode(errors="replace").rstrip("\n"))
        stream.close()

    def _line(self, child: Child, line: str) -> None:
        child.log.write(line + "\n")
        if line.startswith("error:"):
            with self._print_lock:
                if line not in self._errors_said:  # several nodes loading one bad file: said once
                    self._errors_said.add(line)
                    print(f"[{child.node.name:<{self._width}}] {line}", flush=True)
        else:
            self.say(line, child.node.name)

    def who(self, child: Child) -> str:
        """`'capture'`, or `'capture' on machine 'stage'` for a remote node."""
        m = child.node.machine
        return f"{child.node.name!r} on machine {m!r}" if m else repr(child.node.name)

    def _broadcast(self, text: str) -> None:
        for sock in self.controls:
            sock.send_string(text)

    # -- processes -----------------------------------------------------------------
    def _spawn(self, child: Child) -> None:
        if child.node.machine:
            config = json.loads(child.config_path.read_text())
            child.proc = self.agents[child.node.machine].start(child.node.name, config, child.spec.nice,
                                                               child.spec.scheduling)  # type: ignore[assignment]
            child.ready = False
            child.exit_code = None
            return
        env = dict(os.environ, PYTHONUNBUFFERED="1", EMC_SHM_PREFIX=self.run_dir.name)  # its rings, ours to clean
        child.proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "graph.run", str(child.config_path)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env=env, preexec_fn=_child_setup(child.spec.nice, child.spec.scheduling), process_group=0,
        )
        child.ready = False
        child.exit_code = None
        child.reader = threading.Thread(target=self._pump, args=(child, child.proc.stdout), daemon=True)
        child.reader.start()

    def _alive(self) -> list[Child]:
        return [c for c in self.children.values() if c.proc is not None and c.proc.poll() is None]

    def _pump_agents(self) -> None:
        now = time.monotonic()
        for link in self.agents.values():
            was_lost = link.lost
            for msg in link.pump(now):
                child = self.children.get(str(msg.get("node")))
                if child is None:
                    continue
                if msg["op"] == "log":
                    self._line(child, str(msg.get("line", "")))
                elif msg["op"] == "refused":
                    self.say(f"error: the agent on machine {link.name!r} refused node {child.node.name!r}: {msg.get('why')}")
            if link.lost and not was_lost:
                gone = [n for n, p in link.procs.items() if p.returncode == LOST]
                self.say(f"error: {link.lost}; its nodes: {', '.join(gone) or 'none running'}")

    def _drain_reports(self, timeout_ms: int) -> None:
        if self.agents:
            self._pump_agents()
        for control in self.controls:
            if control.poll(0, zmq.POLLIN):
                while True:
                    try:
                        note = control.recv(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    self.control_subscribers += 1 if note[:1] == b"\x01" else -1
        for report, _ in self._reports.poll(timeout_ms):
            self._take_reports(report)

    def _take_reports(self, report: zmq.Socket) -> None:
        while True:
            try:
                rep = report.recv_json(zmq.NOBLOCK)
            except zmq.Again:
                return
            if not isinstance(rep, dict) or "event" not in rep:
                continue
            child = self.children.get(rep.get("node"))
            if child is None:
                continue
            if rep["event"] == "beat":
                self.watchdog.on_beat(rep, time.monotonic())
            elif rep["event"] == "lost":
                self.watchdog.on_lost(rep)
            elif rep["event"] == "ready":
                if self.started:  # a respawned node: tell it the graph runs and who has finished
                    if not child.ready:
                        self.watchdog.watch(child.node.name, time.monotonic())
                    self._broadcast("start")
                    for gone in self.gone:
                        self._broadcast(f"gone {gone}")
                child.ready = True
            elif rep["event"] == "final":
                child.final_stats = rep["stats"]

    def _signal_all(self, sig: int) -> None:
        for c in self._alive():
            try:
                # a node still starting has nothing to flush, and SIGINT in the middle of Python's own
                # imports (before any handler of ours exists) prints a KeyboardInterrupt traceback
                c.proc.send_signal(signal.SIGTERM if sig == signal.SIGINT and not c.ready else sig)
            except ProcessLookupError:
                pass

    def _wait_all(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while self._alive() and time.monotonic() < deadline:
            self._drain_reports(50)
        return not self._alive()

    def shutdown(self, reason: str) -> None:
        if not self._alive():
            return
        self.say(f"shutting down: {reason}")
        self._broadcast("stop")
        self._signal_all(signal.SIGINT)
        if self._wait_all(self.sigterm_timeout):
            return
        self.say(f"still running after {self.sigterm_timeout:.0f} s: SIGTERM to {', '.join(c.node.name for c in self._alive())}")
        self._signal_all(signal.SIGTERM)
        if self._wait_all(self.sigkill_timeout):
            return
        self.say(f"still running: SIGKILL to {', '.join(c.node.name for c in self._alive())}")
        self._signal_all(signal.SIGKILL)
        self._wait_all(2.0)

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self._signalled = signum

    # -- main ----------------------------------------------------------------------
    def run(self) -> int:
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)
        for child in self.children.values():
            self._spawn(child)
        code = self._wait_ready()
        if code is not None:
            return code
        self._broadcast("start")
        self.started = True
        now = time.monotonic()
        self.watchdog.started = now
        for name in self.children:
            self.watchdog.watch(name, now)
        self.say(f"graph started: {len(self.children)} nodes")
        return self._watch()

    def _wait_ready(self) -> int | None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while True:
            self._drain_reports(50)
            if self._signalled:
                self.shutdown("interrupted before start")
                return 130
            dead = [c for c in self.children.values() if c.proc.poll() is not None]
            if dead:
                c = dead[0]
                code = c.proc.returncode
                if code == LOST:
                    self.shutdown(f"node {self.who(c)} was lost with its machine before the graph started")
                    return 1
                self.shutdown(f"node {self.who(c)} exited with status {code} before the graph started")
                return 2 if code == 2 else 1
            if all(c.ready for c in self.children.values()) and self.control_subscribers >= len(self.children):
                return None
            if time.monotonic() > deadline:
                waiting = ", ".join(c.node.name for c in self.children.values() if not c.ready)
                self.shutdown(f"nodes not ready after {READY_TIMEOUT_S:.0f} s: {waiting}")
                return 1

    def _watch(self) -> int:
        failure = 0
        while True:
            self._drain_reports(50)
            if self._signalled:
                self.shutdown(f"interrupted (signal {self._signalled})")
                return 130 if self._signalled == signal.SIGINT else 143
            now = time.monotonic()
            code = self._check_stalls(now)
            if code is not None:
                return code
            for child in self.children.values():
                if child.restart_at and now >= child.restart_at:
                    child.restart_at = 0.0
                    child.respawns += 1
                    self.say(f"respawning {child.node.name} ({child.respawns}/{child.spec.max_respawns})")
                    self._spawn(child)
                    continue
                if child.proc is None or child.exit_code is not None or child.restart_at:
                    continue
                code = child.proc.poll()
                if code is None:
                    continue
                child.exit_code = code
                self.watchdog.unwatch(child.node.name, now)
                if code == 0:
                    self._mark_gone(child.node.name)
                    continue
                name = child.node.name
                who, how = self.who(child), f"exited with status {code}"
                if code == LOST:
                    how = f"was lost with machine {child.node.machine!r}"
                if code == 2:
                    self.shutdown(f"node {who} stopped on an input error (status 2)")
                    return 2
                lost = code == LOST
                if child.spec.respawn and child.respawns < child.spec.max_respawns and not lost:
                    self.say(f"node {name!r} exited with status {code}; respawn in {child.spec.respawn_delay:g} s")
                    self.watchdog.restarted(name, child.kill_reason or f"exit status {code}")
                    child.kill_reason = ""
                    child.restart_at = now + child.spec.respawn_delay
                    child.exit_code = None
                    continue
                if child.spec.required:
                    self.say(f"error: required node {who} {how}")
                    self.shutdown(f"required node {who} died")
                    return 1
                self.say(f"node {who} {how}; the graph goes on without it")
                failure = 1
                self._mark_gone(name)
            pending = any(c.restart_at for c in self.children.values())
            if not self._alive() and not pending:
                break
        for c in self.children.values():
            if c.reader:
                c.reader.join(timeout=2)
        self._drain_reports(100)
        return failure

    def refused(self) -> dict[str, int]:
        """Connections (and agent requests) refused for want of a listed key, by who refused them."""
        out: dict[str, int] = {}
        if self.guard is not None and self.plan.desc is not None:
            out[f"launcher ({self.plan.desc.launcher})"] = self.guard.refused
        for name, link in self.agents.items():
            out[f"agent ({name})"] = link.refused
        for name, c in self.children.items():
            if c.final_stats and "refused" in c.final_stats.get("extra", {}):
                out[name] = int(c.final_stats["extra"]["refused"])
        return out

    def _check_stalls(self, now: float) -> int | None:
        """Name stalls as they start and end; act on those past their node's stall_timeout (an exit code
        when that stops the graph)."""
        found, ended = self.watchdog.check(now)
        for stall in found:
            self.say(stall.line)
        for stall in ended:
            self.say(f"watchdog: {stall.node} resumed after {stall.ended - stall.started:.1f} s")
        if now - self._state_at >= 1.0 or found or ended:
            self._state_at = now
            self.watchdog.write(self.log_dir / "watchdog.json", now)
        for child in self.children.values():
            timeout = child.spec.stall_timeout
            stall = self.watchdog.over(child.node.name, timeout, now) if timeout else None
            if stall is None or child.proc is None or child.proc.poll() is not None:
                continue
            name, took = child.node.name, f"stalled {now - stall.started:.1f} s (stall_timeout {timeout:g} s)"
            if child.spec.respawn and child.respawns < child.spec.max_respawns:
                stall.action = "killed and restarted"
                self.say(f"watchdog: {name} {took}: killed, to be restarted")
            elif child.spec.required:
                stall.action = "stopped the graph"
                self.say(f"error: required node {name!r} {took}: stopping the graph")
                child.proc.kill()  # a stopped or stuck process would not answer the stop request
                self.shutdown(f"required node {name!r} stalled")
                return 1
            else:
                stall.action = "killed"
                self.say(f"watchdog: {name} {took}: killed")
            child.kill_reason = f"killed after it {took}"
            child.proc.kill()
        return None

    def _mark_gone(self, name: str) -> None:
        self.gone.append(name)
        self._broadcast(f"gone {name}")

    def close(self) -> None:
        for c in self.children.values():
            c.log.close()
        for link in self.agents.values():
            link.close()
        for sock in self.controls + self.reports:
            sock.close(linger=0)
        if self.guard is not None:
            self.guard.close()
