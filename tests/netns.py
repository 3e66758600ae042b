"""Linux network namespaces for tests of graphs across hosts: made, and removed, by the test itself.

`Net` puts each "machine" in a namespace of its own, joined by veth pairs to a bridge in one more
namespace (the switch), with link-local addresses (169.254.17.0/24) and no route out: traffic stays
between the test's namespaces. Needs root (CI runs as root). `cut`/`restore` take one machine's cable
out and back (`ip link set ... down`).
"""

from __future__ import annotations

import os
import secrets
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

SUBNET = "169.254.17"


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


@dataclass
class Net:
    tag: str
    machines: dict[str, str] = field(default_factory=dict)  # name -> address
    spaces: dict[str, str] = field(default_factory=dict)  # name -> namespace

    @property
    def switch(self) -> str:
        return f"emc{self.tag}sw"

    def ns(self, name: str) -> str:
        return self.spaces[name]

    def cmd(self, name: str, *argv: str) -> list[str]:
        """argv run inside machine `name`'s namespace."""
        return ["ip", "netns", "exec", self.spaces[name], *argv]

    def _port(self, name: str) -> str:
        return f"e{self.tag}{list(self.machines).index(name)}"

    def cut(self, name: str) -> None:
        _ip("-n", self.switch, "link", "set", self._port(name), "down")

    def restore(self, name: str) -> None:
        _ip("-n", self.switch, "link", "set", self._port(name), "up")


def available() -> bool:
    return os.geteuid() == 0 and subprocess.run(["ip", "netns", "list"], capture_output=True).returncode == 0


@contextmanager
def network(*names: str) -> Iterator[Net]:
    """Machines `names` at 169.254.17.1, .2, ... on one switch; every namespace and link removed after."""
    net = Net(secrets.token_hex(2))
    made: list[str] = []
    try:
        _ip("netns", "add", net.switch)
        made.append(net.switch)
        _ip("-n", net.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", net.switch, "link", "set", "br0", "up")
        for i, name in enumerate(names):
            space = f"emc{net.tag}{name}"
            _ip("netns", "add", space)
            made.append(space)
            net.spaces[name] = space
            net.machines[name] = f"{SUBNET}.{i + 1}"
            port = net._port(name)
            _ip("-n", net.switch, "link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", space)
            _ip("-n", net.switch, "link", "set", port, "master", "br0")
            _ip("-n", net.switch, "link", "set", port, "up")
            _ip("-n", space, "addr", "add", f"{net.machines[name]}/24", "dev", "eth0")
            _ip("-n", space, "link", "set", "eth0", "up")
            _ip("-n", space, "link", "set", "lo", "up")
        yield net
    finally:
        for space in reversed(made):
            subprocess.run(["ip", "netns", "del", space], capture_output=True, timeout=10)
