"""`python -m launch.agent --listen ADDR:PORT`: runs a launcher's nodes on this host.

One agent per extra machine of a graph (the launch file's `machines:` map names its address and port).
It listens on that one address, as a CURVE server with this machine's key pair (`--name`'s, in
`--keys`): only machines whose public key is in the keys folder get past the handshake, and every
refused attempt is counted (and told to the launcher on each heartbeat, and logged). Of those, only the
launcher's key (`--launcher NAME`; by default the one other machine's key in the folder) may start nodes:
the other machines of a graph are listed so that their nodes may connect to this machine's, not to run
graphs here. One launcher at a time: a second is told, by name, whose graph runs. Before any node starts
the launcher has the agent check what this machine's part of the graph needs (its tcp ports free, its
output folders made and writable). For its launcher it starts nodes, and only nodes: modules of this
project's `nodes` package (`nodes.capture`, ...), each a process of its own (`python -m graph.run`, as
the launcher runs its local ones), dead with the agent (PR_SET_PDEATHSIG). It tells the launcher each
node's output lines and exit status; the node itself reports readiness, stats and heartbeats to the
launcher over CURVE. Respawns and `required` are the launcher's: it asks again (the same node, started
afresh here), or stops the graph.

When the launcher goes quiet (no heartbeat for `LAUNCHER_TIMEOUT_S`: it was killed, or the link went
down) the agent stops every node of the session (SIGTERM, SIGKILL a second later), removes the
session's files and shared-memory rings, and waits for the next launcher: nodes never outlive their
graph by more than about 4 s.

Protocol (ROUTER here, DEALER in the launcher: launch/remote.py), one JSON object a message:
launcher -> agent `hello` {launcher, pid}, `check` {address, ports, folders}, `ping` {t0}, `start` {node,
config, nice, scheduling}, `signal` {node, sig}, `bye`; agent -> launcher `welcome` {name, run_dir}, `busy`
{launcher, pid, since}, `not_launcher` {launchers}, `checked` {ports, folders} (what is wrong with each),
`pong` {t0, t1, refused}, `started` {node, pid}, `refused` {node, why}, `log` {node, line}, `exit` {node,
code}.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from launch.spec import unwritable

ROOT = Path(__file__).resolve().parent.parent
NODES = ROOT / "nodes"
LAUNCHER_TIMEOUT_S = 3.0  # the launcher pings every 0.5 s
KILL_AFTER_S = 1.0  # SIGTERM, then SIGKILL
MODULE = re.compile(r"^nodes(\.[A-Za-z_][A-Za-z0-9_]*)+$")


class AgentError(Exception):
    """A bad command line: one line, exit status 2."""


def node_module_problem(module: str) -> str:
    """'' when `module` is one of this project's node modules; else why not (the agent runs nothing else)."""
    if not MODULE.match(module):
        return f"module {module!r} is not one of this project's nodes.* modules"
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        spec = None
    origin = Path(spec.origin).resolve() if spec is not None and spec.origin else None
    if origin is None or NODES.resolve() not in origin.parents:
        return f"module {module!r} is not in {NODES}"
    return ""


def port_problems(address: str, ports: list[int]) -> dict[int, str]:
    """Why each of `ports` cannot be bound on `address` (empty: all free): checked before any node starts, so
    that a port another program holds is one line naming it, not a node that dies on its bind."""
    out: dict[int, str] = {}
    for port in ports:
        with socket.socket(socket.AF_INET6 if ":" in address else socket.AF_INET) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as ZeroMQ binds: TIME_WAIT is no conflict
            try:
                s.bind((address, port))
            except OSError as exc:
                out[port] = exc.strerror or str(exc)
    return out


def folder_problems(folders: list[str]) -> dict[str, str]:
    """Why each output folder (relative: to this repository, the nodes' working folder) cannot be made or
    written here (empty: all fine); made as a side effect, as the launcher makes its own."""
    why = {folder: unwritable(ROOT / folder) for folder in folders}
    return {folder: w for folder, w in why.items() if w is not None}


@dataclass
class Running:
    proc: subprocess.Popen
    lines: queue.Queue[str | None] = field(default_factory=queue.Queue)
    reader: threading.Thread | None = None
    done: bool = False


class Agent:
    def __init__(self, listen: str, name: str, keys: Path, insecure: bool, launchers: list[str]) -> None:
        import zmq

        from graph.security import Guard, Security, key_pair, public_key
        from launch.supervisor import _child_setup  # loaded now: its imports would stall the loop for seconds

        self._child_setup = _child_setup

        self.zmq = zmq
        self.name = name
        self.listen = listen
        self.ctx = zmq.Context.instance()
        self.security = Security(keys, name, {}, insecure)
        self.guard = Guard(self.ctx, self.security)
        self.launchers = launchers
        # CURVE's User-Id (the z85 public key, graph/security.py's ZAP handler) of each key that may launch
        self._launcher_ids = {public_key(keys, n).decode(): n for n in launchers} if not insecure else {}
        self.sock = self.ctx.socket(zmq.ROUTER)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.setsockopt(zmq.ROUTER_HANDOVER, 1)  # a launcher that reconnects keeps its identity
        if not insecure:
            public, secret = key_pair(keys, name)
            self.sock.curve_secretkey = secret
            self.sock.curve_publickey = public
            self.sock.curve_server = True
        self.guard.watch(self.sock)
        try:
            self.sock.bind(f"tcp://{listen}")
        except zmq.ZMQError as exc:
            raise AgentError(f"--listen {listen}: cannot listen there ({exc.strerror}); pass this machine's "
                             f"address as the launch file's machines: map names it, and a free port") from None
        self.launcher: bytes | None = None
        self.launcher_name = ""
        self.launcher_pid = 0
        self.since = ""
        self.last_seen = 0.0
        self.run_dir: Path | None = None
        self.nodes: dict[str, Running] = {}
        self.refused_starts = 0
        self.last_request = ""  # the last request refused (the guard names the last connection)
        self.launcher_user = ""  # its key's User-Id: a peer that took over its routing id gets nowhere
        self._stop = False
        self._said_refused = 0

    # -- messages ------------------------------------------------------------------
    def say(self, text: str) -> None:
        print(f"[agent {self.name}] {text}", flush=True)

    def send(self, msg: dict[str, Any]) -> None:
        if self.launcher is not None:
            try:
                self.sock.send_multipart([self.launcher, json.dumps(msg).encode()], self.zmq.NOBLOCK)
            except self.zmq.ZMQError:
                pass  # gone: its timeout ends the session

    def reply(self, ident: bytes, msg: dict[str, Any]) -> None:
        self.sock.send_multipart([ident, json.dumps(msg).encode()], self.zmq.NOBLOCK)

    def handle(self, ident: bytes, msg: dict[str, Any], user: str) -> None:
        """One message from `ident`, whose CURVE key is `user` (z85; '' with --insecure)."""
        op = msg.get("op")
        if op == "hello":
            if not self.security.insecure and user not in self._launcher_ids:
                self.refused_starts += 1  # a listed machine, but not a launcher: it may connect, not run graphs
                self.last_request = f"hello from key {user[:8]}..., not a launcher's ({', '.join(self.launchers)})"
                self.reply(ident, {"op": "not_launcher", "launchers": self.launchers})
                return
            if self.launcher is not None and ident != self.launcher and self._launcher_alive():
                self.reply(ident, {"op": "busy", "launcher": self.launcher_name, "pid": self.launcher_pid,
                                   "since": self.since})
                return
            if self.launcher is not None:
                self.end_session("a new launcher took over")
            self.launcher, self.launcher_name, self.last_seen = ident, str(msg.get("launcher", "?")), time.monotonic()
            self.launcher_pid, self.since, self.launcher_user = int(msg.get("pid", 0)), time.strftime("%H:%M:%S"), user
            self.run_dir = Path(tempfile.mkdtemp(prefix=f"emc-{self.name}-"))
            self.say(f"launcher {self.launcher_name} connected")
            self.send({"op": "welcome", "name": self.name, "run_dir": str(self.run_dir), "t1": time.time_ns()})
            return
        if ident != self.launcher or user != self.launcher_user:
            return  # an authenticated peer that is not our launcher: nothing to say to it
        self.last_seen = time.monotonic()
        if op == "ping":
            self.send({"op": "pong", "t0": msg.get("t0"), "t1": time.time_ns(), "refused": self.refused()})
        elif op == "check":
            ports = port_problems(str(msg.get("address", "")), [int(p) for p in msg.get("ports", [])])
            folders = folder_problems([str(f) for f in msg.get("folders", [])])
            self.send({"op": "checked", "ports": ports, "folders": folders})
        elif op == "start":
            self.start(msg)
        elif op == "signal":
            run = self.nodes.get(str(msg.get("node")))
            if run is not None and run.proc.poll() is None:
                try:
                    run.proc.send_signal(int(msg.get("sig", signal.SIGTERM)))
                except ProcessLookupError:
                    pass
        elif op == "bye":
            self.end_session("the launcher finished")

    def refused(self) -> int:
        return self.guard.refused + self.refused_starts

    def start(self, msg: dict[str, Any]) -> None:
        name = str(msg.get("node", ""))
        config = msg.get("config")
        module = config.get("module", "") if isinstance(config, dict) else ""
        problem = node_module_problem(module) if module else "no node config"
        if problem or self.run_dir is None:
            self.refused_starts += 1
            self.last_request = f"start of {name!r}: {problem}"
            self.say(f"refused to start {name!r}: {problem}")
            self.send({"op": "refused", "node": name, "why": problem})
            return
        old = self.nodes.get(name)
        if old is not None and old.proc.poll() is None:
            self.send({"op": "refused", "node": name, "why": f"node {name!r} is already running here"})
            return
        text = json.dumps(config).replace("@RUN@", str(self.run_dir))
        config = json.loads(text)
        if "security" in config:
            config["security"].update(keys=str(self.security.keys), me=self.name)
        config["clock_offset_ns"] = int(msg.get("clock_offset_ns", 0))
        path = self.run_dir / f"{name}.json"
        path.write_text(json.dumps(config))
        env = dict(os.environ, PYTHONUNBUFFERED="1", EMC_SHM_PREFIX=self.run_dir.name)
        proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "graph.run", str(path)], cwd=ROOT,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
            preexec_fn=self._child_setup(int(msg.get("nice", 0)), str(msg.get("scheduling", "normal"))), process_group=0,
        )
        run = Running(proc)
        run.reader = threading.Thread(target=_read_lines, args=(proc.stdout, run.lines), daemon=True)
        run.reader.start()
        self.nodes[name] = run
        self.send({"op": "started", "node": name, "pid": proc.pid})

    # -- processes -------------------------------------------------------------------
    def forward(self) -> None:
        """Output lines and exits of the nodes, to the launcher."""
        for name, run in self.nodes.items():
            if run.done:
                continue
            ended = False
            while True:
                try:
                    line = run.lines.get_nowait()
                except queue.Empty:
                    break
                if line is None:
                    ended = True
                    break
                self.send({"op": "log", "node": name, "line": line})
            if ended or (run.proc.poll() is not None and not run.reader.is_alive() and run.lines.empty()):
                run.done = True
                self.send({"op": "exit", "node": name, "code": run.proc.wait()})

    def stop_all(self) -> None:
        alive = [r for r in self.nodes.values() if r.proc.poll() is None]
        for r in alive:
            _signal(r.proc, signal.SIGTERM)
        deadline = time.monotonic() + KILL_AFTER_S
        while any(r.proc.poll() is None for r in alive) and time.monotonic() < deadline:
            time.sleep(0.02)
        for r in alive:
            if r.proc.poll() is None:
                _signal(r.proc, signal.SIGKILL)
        for r in alive:
            r.proc.wait()

    def end_session(self, why: str) -> None:
        running = [n for n, r in self.nodes.items() if r.proc.poll() is None]
        if running:
            self.say(f"{why}: stopping {', '.join(running)}")
        self.stop_all()
        self.forward()
        if self.run_dir is not None:
            from graph import shm

            shutil.rmtree(self.run_dir, ignore_errors=True)
            if shm.available():
                shm.remove_leftovers(self.run_dir.name)
        self.say(f"session of launcher {self.launcher_name} ended ({why})")
        self.nodes.clear()
        self.launcher, self.run_dir = None, None

    def _launcher_alive(self) -> bool:
        return time.monotonic() - self.last_seen < LAUNCHER_TIMEOUT_S

    def run(self) -> int:
        def on_signal(*_: Any) -> None:
            self._stop = True

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        mode = "PLAINTEXT (--insecure)" if self.security.insecure else f"CURVE, keys in {self.security.keys}"
        who = "any launcher" if self.security.insecure else f"launcher {', '.join(self.launchers) or '(none listed)'}"
        self.say(f"listening on tcp://{self.listen} ({mode}); runs nodes.* modules for {who}")
        if self.security.insecure:
            self.say("warning: --insecure: anyone who reaches this address can start nodes here")
        said_starts = 0
        try:
            while not self._stop:
                if self.sock.poll(50, self.zmq.POLLIN):
                    while True:
                        try:
                            frames = self.sock.recv_multipart(self.zmq.NOBLOCK, copy=False)
                        except self.zmq.Again:
                            break
                        if len(frames) < 2:
                            continue
                        try:
                            msg = json.loads(frames[1].bytes)
                        except ValueError:
                            continue
                        user = "" if self.security.insecure else str(frames[1].get("User-Id"))
                        if isinstance(msg, dict):
                            self.handle(frames[0].bytes, msg, user)
                self.forward()
                if self.launcher is not None and not self._launcher_alive():
                    self.end_session(f"launcher {self.launcher_name} gone: no heartbeat for {LAUNCHER_TIMEOUT_S:.0f} s")
                if self.refused() != self._said_refused:
                    self._said_refused = self.refused()
                    self.say(f"refused {self._said_refused} connection(s) or request(s) so far (last: "
                             f"{self.last_request if self.refused_starts != said_starts else self.guard.last_refused})")
                    said_starts = self.refused_starts
        finally:
            if self.launcher is not None:
                self.end_session("the agent stopped")
            self.sock.close(linger=0)
            self.guard.close()
            self.ctx.term()
        return 0


def _signal(proc: subprocess.Popen, sig: int) -> None:
    try:
        proc.send_signal(sig)
    except ProcessLookupError:
        pass


def _read_lines(stream: IO[bytes], lines: queue.Queue[str | None]) -> None:
    for raw in iter(stream.readline, b""):
        lines.put(raw.decode(errors="replace").rstrip("\n"))
    stream.close()
    lines.put(None)


def _launchers(keys: Path, me: str) -> list[str]:
    """The default `--launcher`: the one other machine whose key the folder lists (none: every launcher is
    refused at the handshake; several: which of them launches cannot be guessed)."""
    others = sorted(p.stem for p in keys.glob("*.key") if p.stem != me) if keys.is_dir() else []
    if len(others) > 1:
        raise AgentError(f"--keys {keys}: the keys of several machines ({', '.join(others)}); pass --launcher NAME, "
                         f"the machine whose launcher may start nodes here (the others may only connect)")
    return others


def _own_name(keys: Path) -> str:
    pairs = sorted(p.name[: -len(".key_secret")] for p in keys.glob("*.key_secret")) if keys.is_dir() else []
    if len(pairs) != 1:
        found = ", ".join(pairs) or "none"
        raise AgentError(f"--keys {keys}: {'no key pair' if not pairs else 'several key pairs'} ({found}); "
                         f"pass --name NAME (make its pair with `python -m launch.keys NAME --dir {keys}`)")
    return pairs[0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m launch.agent", description=__doc__.split("\n\n")[0])
    parser.add_argument("--listen", required=True, metavar="ADDR:PORT", help="this machine's address in the launch file")
    parser.add_argument("--name", help="this machine's name in the launch file (default: its key pair's, in --keys)")
    parser.add_argument("--keys", type=Path, default=Path("keys"), help="key pair and allowed public keys (./keys)")
    parser.add_argument("--launcher", action="append", metavar="NAME",
                        help="the machine (its NAME.key in --keys) whose launcher may start nodes here; repeat for "
                             "several (default: the folder's one other key)")
    parser.add_argument("--insecure", action="store_true", help="plaintext: no keys (only on a network of your own)")
    ns = parser.parse_args(argv)
    try:
        if not re.fullmatch(r"[0-9A-Za-z.\-]+:[0-9]{1,5}", ns.listen):
            raise AgentError(f"--listen {ns.listen}: expected ADDR:PORT, e.g. --listen 169.254.17.2:7600")
        keys = ns.keys.resolve()
        name = ns.name or _own_name(keys)
        launchers = ns.launcher or ([] if ns.insecure else _launchers(keys, name))
        from graph.security import KeyFileError

        try:
            agent = Agent(ns.listen, name, keys, ns.insecure, launchers)
        except KeyFileError as exc:
            raise AgentError(str(exc)) from None
    except AgentError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return agent.run()


if __name__ == "__main__":
    sys.exit(main())
