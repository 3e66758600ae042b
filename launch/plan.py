"""Wire a launch description into a graph: ports, links, types, endpoints.

Everything here is checked before any process starts: unknown modules,
invalid params, inputs nobody publishes, type mismatches on a link, and
handlers missing for declared inputs. The result is printable (`--print`).

Across hosts each node runs on its machine (`machine:`); a link within a host stays ipc (and shared
memory), and an output read on another host also binds tcp on its own machine's address, at ports
counted up from that machine's `port` in the plan's order (so `--print` shows the real endpoints and
nothing listens where the launch file named no address). Every output of a node on another host also
has a `latest/tcp` socket (after those, so the links' ports do not move) for the launcher's machine's
tools (launch/tools.py) to watch it, CURVE like the rest: ipc endpoints of another host's nodes live in
its agent's run folder (`REMOTE_RUN`, filled in by the agent), out of the tools' reach.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from graph.node import STATS_TOPIC, Node, Port
from graph.run import node_class
from graph.security import host_of
from launch.agent import node_module_problem
from launch.spec import LaunchDescription, LaunchError, NodeSpec, ResolvedNode
from messages import NodeStats

STATS_PORT = Port(STATS_TOPIC, NodeStats)
REMOTE_RUN = "@RUN@"  # in a remote node's ipc endpoints and config: its agent's own run folder


@dataclass
class PlannedNode:
    name: str
    module: str
    cls: type[Node]
    params: dict[str, Any]
    inputs: dict[str, dict[str, Any]] = field(default_factory=dict)
    outputs: dict[str, dict[str, Any]] = field(default_factory=dict)
    source: ResolvedNode | None = None
    graph: dict[str, Any] | None = None  # the whole launch, for nodes that record it
    machine: str = ""  # where it runs: "" = the launcher's machine
    security: dict[str, Any] | None = None  # graph/security.py's config, on a graph across hosts

    def config(self, control: str, report: str, run_dir: str) -> dict[str, Any]:
        return {
            "name": self.name, "module": self.module, "params": self.params,
            "inputs": self.inputs, "outputs": self.outputs,
            "control": control, "report": report, "run_dir": REMOTE_RUN if self.machine else run_dir,
            **({"graph": self.graph} if self.graph else {}),
            **({"security": self.security} if self.security else {}),
        }


def _process_settings(node: PlannedNode) -> str:
    """How the supervisor runs it, where that differs from the defaults."""
    spec = node.source.spec if node.source else None
    if spec is None:
        return ""
    flags = [("required", spec.required), (f"respawn (up to {spec.max_respawns})", spec.respawn),
             (f"nice {spec.nice}", spec.nice), (f"scheduling {spec.scheduling}", spec.scheduling != "normal")]
    shown = [text for text, on in flags if on]
    return f"  [{', '.join(shown)}]" if shown else ""


@dataclass
class Plan:
    nodes: list[PlannedNode]
    topics: dict[str, dict[str, Any]]  # topic -> {type, publishers: [node], subscribers: [(node, delivery)]}
    desc: LaunchDescription | None = None

    @property
    def hosts(self) -> bool:
        """Whether the graph spans machines."""
        return any(n.machine for n in self.nodes)

    def where(self, node: PlannedNode) -> str:
        """`stage (169.254.17.2)`, or `laptop (...), the launcher's`."""
        desc = self.desc
        if desc is None or not desc.machines:
            return "this machine"
        name = node.machine or desc.launcher
        return f"{name} ({desc.machines[name].address}{'' if node.machine else ', the launcher'})"

    def describe(self) -> str:
        out = []
        if self.desc is not None and self.desc.machines:
            out.append("machines:")
            for name, m in self.desc.machines.items():
                pick = f" --launcher {self.desc.launcher}" if len(self.desc.machines) > 2 else ""  # its folder: 2+ keys
                role = ("the launcher" if name == self.desc.launcher
                        else f"agent: python -m launch.agent --listen {m.address}:{m.port}{pick}")
                runs = [n.name for n in self.nodes if (n.machine or self.desc.launcher) == name]
                out.append(f"  {name:<10} {m.address}  ({role}): {', '.join(runs) or 'no nodes'}")
            if self.hosts:
                how = ("plaintext tcp between hosts (insecure: true)" if self.desc.insecure
                       else f"tcp + CURVE, keys in {self.desc.keys}")
                out.append(f"  security: {how}")
        out.append("nodes:")
        for n in self.nodes:
            on = f"  on {self.where(n)}" if self.desc is not None and self.desc.machines else ""
            out.append(f"  {n.name}  ({n.module}){_process_settings(n)}{on}")
            for k, v in n.params.items():
                out.append(f"      param {k} = {v!r}")
            for k, v in n.inputs.items():
                via = f"  via {', '.join(_shown(e) for e in v['endpoints'])}" if self.hosts else ""
                out.append(f"      in  {k:<8} <- {v['topic']}  [{v['delivery']}]{via}")
            for k, v in n.outputs.items():
                out.append(f"      out {k:<8} -> {v['topic']}  ({v['type']})")
        out.append("topics:")
        for t, info in sorted(self.topics.items()):
            subs = ", ".join(f"{n}[{d}]" for n, d in info["subscribers"]) or "-"
            out.append(f"  {t}  {info['type']}  from {', '.join(info['publishers'])}  to {subs}")
        return "\n".join(out)

    def ports(self, machine: str) -> list[int]:
        """The tcp ports the graph binds on `machine` ('' = the launcher's: its control and report too), to be
        checked free before anything starts."""
        desc = self.desc
        if desc is None or not self.hosts:
            return []
        home = machine or desc.launcher
        ours = [int(ep.rsplit(":", 1)[1]) for n in self.nodes if n.machine == machine for o in n.outputs.values()
                for key, ep in o["endpoints"].items() if key.endswith("/tcp") and host_of(ep)]
        own = [desc.machines[home].port, desc.machines[home].port + 1] if not machine else []
        return own + ours

    def folders(self, machine: str) -> list[tuple[str, str, str]]:
        """The `type: folder` arguments (name, folder, where declared) to make and prove writable on `machine`
        before anything starts: those its nodes write into (a param that is the folder or a path in it); the
        launcher's ('') also those it writes the summary into, and those no node on another machine uses."""
        desc = self.desc
        if desc is None:
            return []
        out = []
        for name, folder, where in desc.folders:
            users = {n.machine for n in self.nodes if any(_within(v, folder) for v in n.params.values())}
            if _within(desc.summary, folder):
                users.add("")
            if machine in users or (not machine and not users):
                out.append((name, folder, where))
        return out

    def to_json(self) -> dict[str, Any]:
        """What introspection tools need to join a running graph (on another host: its nodes' tcp sockets, and
        the keys to pass their CURVE)."""
        security = next((n.security for n in self.nodes if n.security), None)
        return {"topics": self.topics, **({"security": security} if security else {}),
                "nodes": {n.name: {"module": n.module, "params": n.params, "inputs": n.inputs, "outputs": n.outputs,
                                   **({"machine": n.machine} if n.machine else {})} for n in self.nodes}}

    def mermaid(self) -> str:
        lines = ["graph LR"]
        for t, info in sorted(self.topics.items()):
            if t == STATS_TOPIC:
                continue
            for p in info["publishers"]:
                for s, d in info["subscribers"]:
                    lines.append(f"  {p} -->|{t} {d}| {s}")
        return "\n".join(lines)


def _within(value: Any, folder: str) -> bool:
    """Whether a param's value is `folder` or a path in it."""
    return isinstance(value, str) and bool(value) and (Path(value) == Path(folder) or Path(folder) in Path(value).parents)


def _shown(endpoint: str) -> str:
    if endpoint.startswith("tcp://"):
        return endpoint + " (tcp+CURVE)"
    return "ipc" if endpoint.startswith("ipc://") else endpoint


def _free_tcp_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def plan(desc: LaunchDescription, run_dir: Path) -> Plan:
    planned: list[PlannedNode] = []
    publishers: dict[str, list[tuple[PlannedNode, str, Port]]] = {}
    declared: dict[str, tuple[dict[str, Port], dict[str, Port]]] = {}
    for rn in desc.nodes:
        spec = rn.spec
        try:
            cls = node_class(spec.module)
        except ImportError as exc:
            raise LaunchError(f"{rn.where}: node {spec.name!r}: unknown node module {spec.module!r} ({exc})") from None
        try:
            params = cls.Params.model_validate(spec.params)
        except ValidationError as exc:
            err = exc.errors()[0]
            key = ".".join(str(p) for p in err["loc"])
            line = rn.lines.get(f"params.{key}") or rn.lines.get("params") or rn.where.rsplit(":", 1)[1]
            what = "unknown parameter" if err["type"] == "extra_forbidden" else err["msg"]
            raise LaunchError(f"{rn.file}:{line}: node {spec.name!r}: params.{key}: {what}") from None
        if spec.machine and desc.machines:
            problem = node_module_problem(spec.module)
            if problem:
                raise LaunchError(f"{rn.where}: node {spec.name!r}: machine {spec.machine!r}: an agent runs only this "
                                  f"project's nodes ({problem}); run it on the launcher's machine")
        inputs, outputs = cls.ports(params)
        outputs.setdefault("stats", STATS_PORT)
        for name in spec.qos:
            if name not in inputs and not cls.subscribes_all:
                raise LaunchError(f"{rn.where}: node {spec.name!r}: qos names unknown input {name!r}")
        for name in inputs:  # a node whose inputs depend on its params may take them all in on_message
            if not hasattr(cls, f"on_{name}") and cls.on_message is Node.on_message:
                raise LaunchError(f"{rn.where}: node {spec.name!r}: input {name!r} has no handler on_{name}()")
        pn = PlannedNode(spec.name, spec.module, cls, params.model_dump(mode="json"), source=rn, machine=spec.machine)
        for name, port in outputs.items():
            topic = graph_topic(spec, port.topic)
            publishers.setdefault(topic, []).append((pn, name, port))
        declared[spec.name] = (inputs, outputs)
        planned.append(pn)

    topics: dict[str, dict[str, Any]] = {}
    for topic, pubs in publishers.items():
        if len(pubs) > 1 and topic != STATS_TOPIC:
            names = ", ".join(p[0].name for p in pubs)
            raise LaunchError(f"{pubs[1][0].source.where}: topic {topic} is published by several nodes ({names})")
        topics[topic] = {"type": pubs[0][2].type.__name__, "publishers": [p[0].name for p in pubs], "subscribers": []}

    endpoint_id = 0
    for pn in planned:
        spec = pn.source.spec
        inputs, outputs = declared[pn.name]
        if pn.cls.subscribes_all:
            inputs = {
                _port_name(t): Port(t, pubs[0][2].type)
                for t, pubs in publishers.items() if {p[0].name for p in pubs} - {pn.name}
            }
        for name, port in inputs.items():
            topic = port.topic if pn.cls.subscribes_all else graph_topic(spec, port.topic)
            pubs = publishers.get(topic, [])
            if not pubs:
                if getattr(port, "optional", False):
                    continue
                known = ", ".join(sorted(publishers)) or "none"
                raise LaunchError(
                    f"{pn.source.where}: node {pn.name!r} input {name!r} subscribes to {topic}, "
                    f"which no node publishes (published: {known})"
                )
            ptype = pubs[0][2].type
            if not issubclass(ptype, port.type):
                raise LaunchError(
                    f"{pn.source.where}: node {pn.name!r} input {name!r} expects {port.type.__name__} "
                    f"but {topic} carries {ptype.__name__}"
                )
            delivery = spec.qos.get(name, spec.delivery)
            pn.inputs[name] = {"topic": topic, "delivery": delivery, "type": ptype.__name__,
                               "publishers": {}, "endpoints": []}
            topics[topic]["subscribers"].append((pn.name, delivery))
    by_name = {pn.name: pn for pn in planned}
    next_port = {name: m.port + (2 if name == desc.launcher else 1) for name, m in desc.machines.items()}
    for pn in planned:
        spec = pn.source.spec
        _, outputs = declared[pn.name]
        for name, port in outputs.items():
            topic = graph_topic(spec, port.topic)
            endpoints = {}
            for mode in ("reliable", "latest"):
                endpoint_id += 1
                if pn.machine:
                    endpoints[mode] = f"ipc://{REMOTE_RUN}/{endpoint_id}.{mode[0]}"
                elif desc.network.transport == "ipc" or desc.remote:
                    endpoints[mode] = f"ipc://{run_dir}/{endpoint_id}.{mode[0]}"
                else:
                    endpoints[mode] = f"tcp://{desc.network.host}:{_free_tcp_port(desc.network.host)}"
            # read on another host: a tcp socket per delivery mode read there, on this node's machine's address
            home = pn.machine or desc.launcher
            for mode in ("reliable", "latest"):
                if any(d == mode and by_name[r].machine != pn.machine for r, d in topics[topic]["subscribers"]
                       if r != pn.name):
                    endpoints[f"{mode}/tcp"] = f"tcp://{desc.machines[home].address}:{next_port[home]}"
                    next_port[home] += 1
            pn.outputs[name] = {"topic": topic, "type": port.type.__name__, "endpoints": endpoints,
                                "subscribers": {"reliable": 0, "latest": 0}}
    for pn in planned:  # the tools' way in to another host's outputs
        for out in pn.outputs.values() if pn.machine else ():
            if "latest/tcp" not in out["endpoints"]:
                out["endpoints"]["latest/tcp"] = f"tcp://{desc.machines[pn.machine].address}:{next_port[pn.machine]}"
                next_port[pn.machine] += 1
    if desc.remote:
        servers = {m.address: name for name, m in desc.machines.items()}
        for pn in planned:
            pn.security = {"keys": str(desc.keys), "me": desc.launcher, "servers": servers, "insecure": desc.insecure}
    everything = {"file": str(desc.file), "args": {k: str(v) for k, v in desc.values.items()},
                  "nodes": {pn.name: {"module": pn.module, "params": pn.params} for pn in planned}}
    for pn in planned:
        if pn.cls.subscribes_all:
            pn.graph = everything
    for pn in planned:
        for inp in pn.inputs.values():
            for pub_name in topics[inp["topic"]]["publishers"]:
                if pub_name == pn.name:
                    continue  # a node never listens to itself (its own /stats)
                pub = by_name[pub_name]
                out = next(o for o in pub.outputs.values() if o["topic"] == inp["topic"])
                across = "/tcp" if pub.machine != pn.machine else ""
                endpoint = out["endpoints"][inp["delivery"] + across]
                inp["endpoints"].append(endpoint)
                inp["publishers"].setdefault(pub_name, []).append(endpoint)
                out["subscribers"][inp["delivery"]] += 1
                out.setdefault("readers", {})[pn.name] = inp["delivery"]  # who a lossless output waits for
    return Plan(planned, topics, desc)


def graph_topic(spec: NodeSpec, topic: str) -> str:
    """A port's topic in the graph: remapped, then under the node's namespace (all but /stats, which every
    node shares), as ROS 2's PushRosNamespace puts an included file's topics under /NS/."""
    topic = spec.remap.get(topic, topic)
    if spec.namespace and topic != STATS_TOPIC:
        topic = f"/{spec.namespace}{topic}"
    return topic


def _port_name(topic: str) -> str:
    return topic.strip("/").replace("/", "_") or "root"
