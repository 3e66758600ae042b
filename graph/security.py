"""CURVE on every tcp socket between machines: who may connect, and how many were turned away.

Each machine of a graph has one key pair (`python -m launch.keys NAME`: `NAME.key`, public, and
`NAME.key_secret`, which never leaves the machine) in a keys folder that also holds the public keys
of the machines it works with. A socket that binds on tcp is a CURVE server: the ZAP handler
(pyzmq's `ThreadAuthenticator`, one per process) lets in only clients whose public key is a `*.key`
file of that folder. A socket that connects is a CURVE client: it knows the server's public key from
the machine that owns the address it connects to, so a stranger who takes over an address cannot
pass for a publisher, and everything on the wire is encrypted (libsodium, inside libzmq).

Every handshake a bound socket refuses (a plaintext client, a key not listed, a client that does
not know our key) is counted by a socket monitor (`Guard.refused`), for the stats: strangers are
named, not only kept out. ipc and loopback tcp (one host, as before) stay as they were.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zmq
import zmq.auth
from zmq.auth.thread import ThreadAuthenticator
from zmq.utils.monitor import recv_monitor_message

REFUSED_EVENTS = zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL | zmq.EVENT_HANDSHAKE_FAILED_AUTH


class KeyFileError(Exception):
    """A key file missing or unreadable: one line naming it and the command that makes it."""


def host_of(endpoint: str) -> str:
    """`tcp://169.254.17.2:7601` -> `169.254.17.2`; '' for anything but tcp."""
    if not endpoint.startswith("tcp://"):
        return ""
    return endpoint[len("tcp://"):].rsplit(":", 1)[0]


def public_key(keys: Path, name: str) -> bytes:
    path = keys / f"{name}.key"
    try:
        public, _ = zmq.auth.load_certificate(path)
    except (OSError, ValueError):
        raise KeyFileError(f"{path}: no public key of machine {name!r}; make it on {name} with "
                        f"`python -m launch.keys {name}` and copy {name}.key here") from None
    return public


def key_pair(keys: Path, name: str) -> tuple[bytes, bytes]:
    path = keys / f"{name}.key_secret"
    try:
        public, secret = zmq.auth.load_certificate(path)
    except (OSError, ValueError):
        secret = None
    if secret is None:
        raise KeyFileError(f"{path}: no key pair of this machine ({name!r}); make it here with "
                        f"`python -m launch.keys {name} --dir {keys}`")
    return public, secret


@dataclass
class Security:
    """One process's keys: its machine's pair, and the public key of each machine by address."""

    keys: Path
    me: str
    servers: dict[str, str]  # address -> machine name
    insecure: bool = False
    public: bytes = b""
    secret: bytes = b""
    _server_keys: dict[str, bytes] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.insecure:
            self.public, self.secret = key_pair(self.keys, self.me)
            self._server_keys = {addr: public_key(self.keys, name) for addr, name in self.servers.items()}

    @classmethod
    def from_config(cls, cfg: dict[str, Any] | None) -> Security | None:
        if not cfg:
            return None
        return cls(Path(cfg["keys"]), cfg["me"], dict(cfg["servers"]), bool(cfg.get("insecure")))

    def to_config(self) -> dict[str, Any]:
        return {"keys": str(self.keys), "me": self.me, "servers": self.servers, "insecure": self.insecure}

    def covers(self, endpoint: str) -> bool:
        """Whether this endpoint is one of the graph's machines (not ipc, not a loopback tool)."""
        return host_of(endpoint) in self.servers

    def serve(self, sock: zmq.Socket, endpoint: str) -> None:
        """Before `bind`: a CURVE server with this machine's key."""
        if self.insecure or not self.covers(endpoint):
            return
        sock.curve_secretkey = self.secret
        sock.curve_publickey = self.public
        sock.curve_server = True

    def client(self, sock: zmq.Socket, endpoint: str) -> None:
        """Before `connect`: a CURVE client that accepts only the key of the machine at that address."""
        if self.insecure or not self.covers(endpoint):
            return
        sock.curve_secretkey = self.secret
        sock.curve_publickey = self.public
        sock.curve_serverkey = self._server_keys[host_of(endpoint)]


class Guard:
    """The process's ZAP handler (only listed keys) and a count of the handshakes it refused.

    Monitor sockets are read on a thread of their own (each socket used by that thread alone once handed
    over); `refused` is a plain int read by the stats."""

    def __init__(self, ctx: zmq.Context, security: Security) -> None:
        self.ctx = ctx
        self.security = security
        self.refused = 0
        self.last_refused = ""
        self._monitors: list[zmq.Socket] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._auth: ThreadAuthenticator | None = None
        if not security.insecure:
            self._auth = ThreadAuthenticator(ctx)
            self._auth.start()
            self._auth.configure_curve(domain="*", location=str(security.keys))
        self._thread = threading.Thread(target=self._watch, name="guard", daemon=True)
        self._thread.start()

    def watch(self, sock: zmq.Socket) -> None:
        """Count the refused handshakes of this (bound) socket."""
        mon = sock.get_monitor_socket(REFUSED_EVENTS)
        with self._lock:
            self._monitors.append(mon)

    def _watch(self) -> None:
        poller = zmq.Poller()
        known: list[zmq.Socket] = []
        while not self._stop.is_set():
            with self._lock:
                for mon in self._monitors[len(known):]:
                    poller.register(mon, zmq.POLLIN)
                    known.append(mon)
            for mon, _ in poller.poll(100):
                try:
                    msg = recv_monitor_message(mon, zmq.NOBLOCK)
                except zmq.ZMQError:
                    continue
                if msg["event"] & REFUSED_EVENTS:
                    self.refused += 1
                    self.last_refused = f"{zmq.Event(msg['event']).name} from {msg.get('endpoint', b'')!r}"

    def close(self) -> None:
        """Every monitor closed once the thread is done with them, those it had yet to pick up too (a node that
        ends within 0.1 s of its last watch): one left open would hang the context's term() for ever."""
        self._stop.set()
        self._thread.join(timeout=2)
        with self._lock:
            for mon in self._monitors:
                mon.close(linger=0)
        if self._auth is not None:
            self._auth.stop()
