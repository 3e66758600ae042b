"""The launcher's side of its agents (launch/agent.py): one link per extra machine, and remote processes
that the supervisor drives as it drives local ones (`poll`, `send_signal`, `kill`, `returncode`).

Connecting checks everything before any node starts anywhere, and names what is wrong in one line: no
agent at the address (unreachable, or not started), an agent whose key is not the one in our keys
folder, an agent that does not list our key, one that lets another machine's key launch (ours is listed
only to connect), one busy with another launcher, and then what this machine's part of the graph needs
there: its tcp ports free and its output folders writable (the agent looks). The link then pings
twice a second; the replies measure the clock offset between the hosts (the reply with the shortest
round trip, as NTP does) and carry the agent's count of refused connections. An agent that has not
answered for `AGENT_TIMEOUT_S` is lost: its machine is named, and its nodes count as dead.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from typing import Any

import zmq
from zmq.utils.monitor import recv_monitor_message

from graph.security import Security
from launch.spec import LaunchError, MachineSpec

AGENT_TIMEOUT_S = 3.0
PING_S = 0.5
CONNECT_TIMEOUT_S = 4.0
LOST = -1000  # the returncode of a node whose machine was lost


@dataclass
class RemoteProc:
    """A node process on another machine, as its agent tells it (a Popen look-alike)."""

    link: AgentLink
    node: str
    pid: int = 0
    returncode: int | None = None
    why: str = ""  # refused by the agent, or lost with the machine

    def poll(self) -> int | None:
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            self.link.send({"op": "signal", "node": self.node, "sig": int(sig)})

    def kill(self) -> None:
        self.send_signal(9)


@dataclass
class AgentLink:
    name: str
    machine: MachineSpec
    ctx: zmq.Context
    security: Security | None
    launcher: str
    sock: zmq.Socket | None = None
    procs: dict[str, RemoteProc] = field(default_factory=dict)
    last_seen: float = 0.0
    next_ping: float = 0.0
    offset_ns: int = 0
    rtt_ns: int = 0
    refused: int = 0
    lost: str = ""
    run_dir: str = ""

    @property
    def address(self) -> str:
        return f"{self.machine.address}:{self.machine.port}"

    def connect(self, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        """Hello and welcome, or a LaunchError saying why not."""
        sock = self.ctx.socket(zmq.DEALER)
        sock.setsockopt(zmq.LINGER, 0)
        # the same identity after a reconnect (a link that blinked): the agent still knows its launcher
        sock.setsockopt(zmq.ROUTING_ID, f"{self.launcher}-{os.getpid()}-{time.time_ns()}".encode())
        endpoint = f"tcp://{self.address}"
        if self.security is not None:
            self.security.client(sock, endpoint)
        mon = sock.get_monitor_socket()
        sock.connect(endpoint)
        self.sock = sock
        t0 = time.time_ns()
        sock.send(json.dumps({"op": "hello", "launcher": self.launcher, "pid": os.getpid(), "t0": t0}).encode())
        seen: set[int] = set()
        deadline = time.monotonic() + timeout_s
        reply = None
        try:
            while time.monotonic() < deadline and reply is None:
                while mon.poll(0):
                    seen.add(int(recv_monitor_message(mon)["event"]))
                if zmq.EVENT_HANDSHAKE_FAILED_AUTH in seen:
                    raise LaunchError(f"machine {self.name!r}: the agent at {self.address} does not list this "
                                      f"machine's key; copy {self.launcher}.key into its keys folder and restart it")
                if seen & {zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL, zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL}:
                    keyfile = f"{self.security.keys}/{self.name}.key" if self.security else "a key"
                    raise LaunchError(f"machine {self.name!r}: the agent at {self.address} does not hold the key "
                                      f"{keyfile} (a key that does not match, or an agent run --insecure); copy "
                                      f"that machine's own {self.name}.key here")
                if sock.poll(50, zmq.POLLIN):
                    reply = json.loads(sock.recv())
        finally:
            sock.disable_monitor()
            mon.close(linger=0)
        if reply is None:
            if zmq.EVENT_CONNECTED not in seen:
                raise LaunchError(f"machine {self.name!r}: no agent answers at {self.address} (unreachable, or not "
                                  f"started: run `python -m launch.agent --listen {self.address}` there)")
            raise LaunchError(f"machine {self.name!r}: the agent at {self.address} did not answer within "
                              f"{timeout_s:.0f} s; restart it")
        if reply.get("op") == "busy":
            raise LaunchError(f"machine {self.name!r}: the agent at {self.address} already runs the graph of launcher "
                              f"{reply.get('launcher')!r} (pid {reply.get('pid')}, since {reply.get('since')}); "
                              f"wait for it to end or stop it, then launch again")
        if reply.get("op") == "not_launcher":
            names = ", ".join(reply.get("launchers", [])) or "none"
            raise LaunchError(f"machine {self.name!r}: the agent at {self.address} lets only launcher {names} start "
                              f"nodes (it lists {self.launcher}.key for connections only); launch from {names}, or "
                              f"restart that agent with --launcher {self.launcher}")
        if reply.get("name") != self.name:
            raise LaunchError(f"machine {self.name!r}: the agent at {self.address} is machine "
                              f"{reply.get('name')!r}; fix the address in machines:")
        self._measure(t0, int(reply["t1"]), time.time_ns())
        self.run_dir = reply.get("run_dir", "")
        self.last_seen = time.monotonic()

    def check(self, ports: list[int], folders: list[tuple[str, str, str]], timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        """The agent's look at what this machine's part of the graph needs (`folders`: arg name, folder, where
        declared): LaunchError naming the first port taken or folder it cannot write."""
        assert self.sock is not None
        self.sock.send(json.dumps({"op": "check", "address": self.machine.address, "ports": ports,
                                   "folders": [f for _, f, _ in folders]}).encode())
        deadline = time.monotonic() + timeout_s
        reply: dict[str, Any] = {}
        while time.monotonic() < deadline and reply.get("op") != "checked":
            if self.sock.poll(50, zmq.POLLIN):
                reply = json.loads(self.sock.recv())
        if reply.get("op") != "checked":
            raise LaunchError(f"machine {self.name!r}: the agent at {self.address} did not answer within "
                              f"{timeout_s:.0f} s; restart it")
        if reply["ports"]:
            port, why = next(iter(reply["ports"].items()))
            raise LaunchError(port_line(self.name, self.machine, int(port), why))
        for name, folder, where in folders:
            if folder in reply["folders"]:
                raise LaunchError(f"{where}: {name}:={folder}: machine {self.name!r} cannot make or write this folder "
                                  f"({reply['folders'][folder]}); pass {name}:= a folder its nodes can write there")

    def _measure(self, t0: int, t1: int, t2: int) -> None:
        rtt = t2 - t0
        if not self.rtt_ns or rtt <= self.rtt_ns * 2:  # the best samples: a slow reply says little of the offset
            if not self.rtt_ns or rtt < self.rtt_ns:
                self.rtt_ns = rtt
            self.offset_ns = t1 - (t0 + t2) // 2

    def send(self, msg: dict[str, Any]) -> None:
        if self.sock is not None and not self.lost:
            try:
                self.sock.send(json.dumps(msg).encode(), zmq.NOBLOCK)
            except zmq.Again:
                pass

    def start(self, node: str, config: dict[str, Any], nice: int, scheduling: str) -> RemoteProc:
        proc = RemoteProc(self, node)
        self.procs[node] = proc
        if self.lost:
            proc.returncode, proc.why = LOST, self.lost
            return proc
        self.send({"op": "start", "node": node, "config": config, "nice": nice, "scheduling": scheduling,
                   "clock_offset_ns": self.offset_ns})
        return proc

    def pump(self, now: float) -> list[dict[str, Any]]:
        """Ping when due; the agent's messages (logs, exits, refusals) for the supervisor; [] and `lost` set
        when the agent has gone quiet."""
        out: list[dict[str, Any]] = []
        if self.sock is None or self.lost:
            return out
        if now >= self.next_ping:
            self.next_ping = now + PING_S
            self.send({"op": "ping", "t0": time.time_ns()})
        while self.sock.poll(0, zmq.POLLIN):
            try:
                msg = json.loads(self.sock.recv(zmq.NOBLOCK))
            except (zmq.Again, ValueError):
                break
            self.last_seen = now
            op = msg.get("op")
            proc = self.procs.get(str(msg.get("node")))
            if op == "pong":
                self._measure(int(msg["t0"]), int(msg["t1"]), time.time_ns())
                self.refused = int(msg.get("refused", 0))
            elif op == "started" and proc is not None:
                proc.pid = int(msg.get("pid", 0))
            elif op == "exit" and proc is not None:
                proc.returncode = int(msg["code"])
            elif op == "refused" and proc is not None:
                proc.returncode, proc.why = 2, f"the agent on {self.name} refused it: {msg.get('why')}"
                out.append(msg)
            elif op == "log":
                out.append(msg)
        if now - self.last_seen > AGENT_TIMEOUT_S:
            self.lost = (f"machine {self.name!r} ({self.address}) lost: its agent has not answered for "
                         f"{now - self.last_seen:.1f} s (the link is down, or the agent died)")
            for p in self.procs.values():
                if p.returncode is None:
                    p.returncode, p.why = LOST, self.lost
        return out

    def close(self) -> None:
        if self.sock is not None:
            self.send({"op": "bye"})
            self.sock.close(linger=500 if not self.lost else 0)
            self.sock = None


def port_line(name: str, machine: MachineSpec, port: int, why: str) -> str:
    """A port of the graph's that `name` cannot bind, and what to do."""
    return (f"machine {name!r}: port {port} on {machine.address} cannot be bound ({why}); stop what holds it "
            f"(another graph, another program), or move {name}'s ports in machines: ({name}: {{address: "
            f"{machine.address}, port: N}}: the graph binds N and up)")


def connect_agents(machines: dict[str, MachineSpec], names: list[str], ctx: zmq.Context, security: Security | None,
                   launcher: str, needs: dict[str, tuple[list[int], list[tuple[str, str, str]]]]) -> dict[str, AgentLink]:
    """A link to the agent of each machine in `names`, every one checked, with what the machine's part of the
    graph needs there (`needs`: ports, folders); LaunchError (and none left open) for the first that fails."""
    links: dict[str, AgentLink] = {}
    try:
        for name in names:
            link = AgentLink(name, machines[name], ctx, security, launcher)
            links[name] = link
            link.connect()
        for name, link in links.items():
            link.check(*needs[name])
    except LaunchError:
        for link in links.values():
            link.close()
        raise
    return links
