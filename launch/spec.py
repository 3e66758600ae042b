"""Launch description: YAML -> validated, fully substituted data. Parsing has no side effects.

Format (modelled on ROS 2's YAML launch files):

    network: {transport: ipc}          # or tcp on 127.0.0.1; another host only if set
    launch:
      - arg: {name: source, default: synthetic, description: what to capture}
      - arg: {name: frames, default: 0, type: int, min: 0}   # also float, bool, str, folder; max, choices
      - arg: {name: split, default: "off", pattern: "^(off|[0-9]+(MB|s))$"}   # a regular expression
      - node:
          name: capture
          module: nodes.capture
          params: {source: $(var source)}
          remap: {/camera/image: /cam/image}
          delivery: reliable           # default for inputs; per input: qos: {frame: latest}
          required: true
          respawn: false
          stall_timeout: 10            # s without progress (the watchdog): respawn -> killed and restarted,
                                       # required -> the graph stops with status 1
          nice: 0                      # 1-19: yields the CPU to the nodes on the latency path
          scheduling: normal           # or batch: for lossless runs, where every core is busy
          if: $(var capture)           # or unless:
      - include: {file: other.yaml, args: {x: "1"}}
      - include: {file: camera.yaml, namespace: cam1}   # its nodes cam1_NAME, its topics /cam1/...
      - group: {if: $(var record), launch: [...]}

Across hosts (README, "Nodes on several hosts"):

    machines:                          # name -> address (or {address, port}); the launcher's first
      laptop: 169.254.17.1             # its ports: PORT (control), PORT+1 (reports), then outputs
      stage: {address: 169.254.17.2, port: 7600}   # its agent: python -m launch.agent --listen ADDR:PORT
    launcher: laptop                   # where this launcher runs (default: the first machine)
    keys: keys                         # this machine's key pair and the others' public keys
    insecure: false                    # true: plaintext tcp between hosts (a warning; never by default)
    launch:
      - node: {name: capture, module: nodes.capture, machine: stage}
      - group: {machine: $(var capture_on), launch: [...]}   # or include: {..., machine: stage}

Substitutions `$(var NAME)`, `$(env NAME [DEFAULT])`, `$(if COND THEN ELSE)`,
`$(eq A B)` and `$(now)` (the launch's start, YYYYmmdd-HHMMSS)
are resolved eagerly, innermost first; a value that is one whole substitution
is re-read as YAML so `30` becomes an int and `true` a bool. Every error is a
`LaunchError` naming the file, the line and the key.
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

LAUNCH_DIR = Path(__file__).resolve().parent
MACHINE = r"^([A-Za-z_][A-Za-z0-9_\-]*)?$"
NAMESPACE = r"^([A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*)?$"
SUBST = re.compile(r"\$\(([^()$]*)\)")
STARTED = time.strftime("%Y%m%d-%H%M%S")


class LaunchError(Exception):
    """One line: `FILE:LINE: what is wrong`."""


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)


class ArgSpec(Strict):
    """A launch argument; `type`, `min`, `max`, `choices` and `pattern` make a bad value one line at launch,
    naming the argument, instead of a node's failure (or a silent zero-frame run) later."""

    name: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")
    default: Any = None
    description: str = ""
    type: Literal["str", "int", "float", "bool", "folder"] | None = None  # folder: one the run can make
    min: float | None = None
    max: float | None = None
    choices: list[Any] | None = None
    pattern: str | None = None  # a str's accepted forms; `description` should spell them out

    def check(self, value: Any, where: str) -> Any:
        """The value, validated; LaunchError `WHERE: name:=value: what is wrong; what to pass`."""
        if self.type is None and self.choices is None and self.pattern is None:
            return value
        kind = {"int": int, "float": float, "bool": bool}.get(self.type or "str", str)
        schema: Any = Annotated[kind, Field(ge=self.min, le=self.max, strict=kind in (int, bool) or None,
                                            allow_inf_nan=False if kind is float else None,
                                            min_length=1 if kind is str else None,
                                            pattern=self.pattern if kind is str else None)]
        if self.choices is not None:
            schema = Literal[tuple(self.choices)]
        try:
            value = TypeAdapter(schema).validate_python(value)
        except ValidationError as exc:
            err = exc.errors()[0]
            what = "not one of the accepted forms" if err["type"] == "string_pattern_mismatch" else err["msg"].lower()
            raise LaunchError(f"{where}: {self.name}:={_text(value)}: {what}; "
                              f"pass {self.name}:={self._hint()}") from None
        if self.type == "folder":
            _check_folder(self.name, Path(value), where)
        return value

    def _hint(self) -> str:
        if self.choices is not None:
            return " | ".join(_text(c) for c in self.choices)
        what = {"int": "N", "float": "X", "bool": "true|false", "folder": "DIR"}.get(self.type or "", "VALUE")
        if self.min is not None and self.max is not None:
            what += f", {self.min:g} to {self.max:g}"
        elif self.min is not None or self.max is not None:
            what += f" {'>=' if self.min is not None else '<='} {self.min if self.min is not None else self.max:g}"
        return what + (f" ({self.description})" if self.description else "")


def _check_folder(name: str, folder: Path, where: str) -> None:
    """Without making it (parsing has no side effects): the nearest existing ancestor is a folder."""
    for parent in (folder, *folder.absolute().parents):
        if parent.exists():
            if not parent.is_dir():
                raise LaunchError(f"{where}: {name}:={folder}: {parent} is a file, not a folder; "
                                  f"pass {name}:= a folder that can be made")
            return


def unwritable(folder: Path) -> str | None:
    """Why `folder` cannot be made or written into (None: it can), made as a side effect: on the launcher's
    machine and, by its agent, on another's."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def make_folder(name: str, folder: Path, where: str) -> None:
    """Make a `folder` argument's folder and prove it writable, before any node starts (so a run that
    cannot write its outputs stops at once and leaves nothing behind)."""
    why = unwritable(folder)
    if why is not None:
        raise LaunchError(f"{where}: {name}:={folder}: cannot make or write this folder ({why}); "
                          f"pass {name}:= a folder you can write")


class Conditional(Strict):
    if_: bool = Field(True, alias="if")
    unless: bool = False

    @property
    def active(self) -> bool:
        return self.if_ and not self.unless


class NodeSpec(Conditional):
    name: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_\-]*$")
    module: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_.]*$")
    params: dict[str, Any] = Field(default_factory=dict)
    remap: dict[str, str] = Field(default_factory=dict)
    delivery: Literal["reliable", "latest"] = "reliable"
    qos: dict[str, Literal["reliable", "latest"]] = Field(default_factory=dict)
    respawn: bool = False
    respawn_delay: float = Field(1.0, ge=0)
    max_respawns: int = Field(3, ge=0)
    required: bool = False
    # seconds stalled (launch/watchdog.py) before the launcher acts: a respawn node is killed and restarted, a
    # required one stops the graph (status 1), any other is killed and the graph goes on without it; 0 or
    # absent: stalls are only named
    stall_timeout: float | None = Field(None, ge=0)
    nice: int = Field(0, ge=0, le=19)  # CPU priority below the default: for nodes off the latency path
    # Linux policy; batch: a woken process does not preempt a running one, so when every core is busy (a
    # lossless run) each handler finishes its sample before the next process gets the core
    scheduling: Literal["normal", "batch"] = "normal"
    # its topics (after remap; all but /stats) go under /NAMESPACE/ (an include's namespace sets it)
    namespace: str = Field("", pattern=NAMESPACE)
    # the machine (of `machines:`) that runs it; empty: the launcher's (a group's or include's sets it)
    machine: str = Field("", pattern=MACHINE)


class IncludeSpec(Conditional):
    file: str
    args: dict[str, Any] = Field(default_factory=dict)
    # the included nodes are named NAMESPACE_NAME and their topics put under /NAMESPACE/: one file included
    # once per camera gives each camera its own chain (nested includes: /outer/inner/)
    namespace: str = Field("", pattern=NAMESPACE)
    machine: str = Field("", pattern=MACHINE)  # for its nodes that name none


class GroupSpec(Conditional):
    launch: list[Any]
    machine: str = Field("", pattern=MACHINE)  # for its nodes that name none


class NetworkSpec(Strict):
    transport: Literal["ipc", "tcp"] = "ipc"
    host: str = "127.0.0.1"


DEFAULT_PORT = 7600


class MachineSpec(Strict):
    address: str = Field(pattern=r"^[0-9A-Za-z.:\-]+$")
    port: int = Field(DEFAULT_PORT, ge=1024, le=65000)  # the agent's (or the launcher's control); outputs above


class FileSpec(Strict):
    network: NetworkSpec = Field(default_factory=NetworkSpec)
    summary: str | None = None
    machines: dict[str, MachineSpec | str] = Field(default_factory=dict)
    launcher: str | None = None
    keys: str = "keys"
    insecure: bool = False
    launch: list[Any]


@dataclass
class ResolvedNode:
    spec: NodeSpec
    where: str  # "file:line" of the node entry
    lines: dict[str, int]  # "params.filters" -> line
    file: str


@dataclass
class LaunchDescription:
    file: Path
    args: dict[str, ArgSpec] = field(default_factory=dict)
    values: dict[str, Any] = field(default_factory=dict)
    nodes: list[ResolvedNode] = field(default_factory=list)
    network: NetworkSpec = field(default_factory=NetworkSpec)
    summary: str | None = None
    where: dict[str, str] = field(default_factory=dict)  # arg name -> "file:line" of its declaration
    machines: dict[str, MachineSpec] = field(default_factory=dict)
    launcher: str = ""  # the launcher's machine ("" when the launch file names none: one host)
    keys: Path = Path("keys")
    insecure: bool = False
    folders: list[tuple[str, str, str]] = field(default_factory=list)  # `type: folder` args: name, folder, where

    @property
    def remote(self) -> list[str]:
        """The machines, other than the launcher's, that run a node."""
        return sorted({n.spec.machine for n in self.nodes if n.spec.machine and n.spec.machine != self.launcher})

    def make_folders(self, folders: list[tuple[str, str, str]] | None = None) -> None:
        """Every `type: folder` argument's folder (of this file and of those it includes), or only `folders`
        (those of the launcher's machine: launch.plan.Plan.folders), made and writable (the one side effect,
        run by the CLI)."""
        for name, folder, where in self.folders if folders is None else folders:
            make_folder(name, Path(folder), where)


# -- YAML with line numbers -------------------------------------------------------
def _load_with_lines(path: Path) -> tuple[Any, dict[tuple, int]]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise LaunchError(f"{path}: cannot read launch file: {exc.strerror}") from None
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark else 0
        problem = getattr(exc, "problem", None) or str(exc)
        raise LaunchError(f"{path}:{line}: YAML syntax error: {problem}") from None
    lines: dict[tuple, int] = {}

    def build(node: yaml.Node, at: tuple) -> Any:
        lines[at] = node.start_mark.line + 1
        if isinstance(node, yaml.MappingNode):
            out = {}
            for k, v in node.value:
                key = k.value
                lines[(*at, key)] = k.start_mark.line + 1
                out[key] = build(v, (*at, key))
            return out
        if isinstance(node, yaml.SequenceNode):
            return [build(v, (*at, i)) for i, v in enumerate(node.value)]
        loader = yaml.SafeLoader("")
        return loader.construct_object(node, deep=True)

    data = build(root, ()) if root is not None else None
    return data, lines


def find_launch_file(name: str) -> Path:
    """A launch file by path, or by name (with or without .yaml) in launch/."""
    for cand in (Path(name), LAUNCH_DIR / name, LAUNCH_DIR / f"{name}.yaml"):
        if cand.is_file():
            return cand.resolve()
    raise LaunchError(f"{name}: no such launch file (looked in . and {LAUNCH_DIR})")


# -- substitutions ----------------------------------------------------------------
def _truthy(text: str) -> bool:
    return text.strip().lower() in ("1", "true", "yes", "on")


def substitute(value: Any, args: dict[str, Any], where: str) -> Any:
    if isinstance(value, dict):
        return {k: substitute(v, args, where) for k, v in value.items()}
    if isinstance(value, list):
        return [substitute(v, args, where) for v in value]
    if not isinstance(value, str) or "$(" not in value:
        return value
    text = value
    while True:
        m = SUBST.search(text)
        if m is None:
            break
        text = text[: m.start()] + _one(m.group(1), args, where) + text[m.end():]
    if "$(" in text:
        raise LaunchError(f"{where}: unbalanced substitution in {value!r}")
    return _typed(text) if _whole_substitution(value.strip()) else text


def _whole_substitution(text: str) -> bool:
    if not text.startswith("$("):
        return False
    depth = 0
    for i, ch in enumerate(text):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if depth == 0 and i > 1:
            return i == len(text) - 1
    return False


def _one(body: str, args: dict[str, Any], where: str) -> str:
    parts = body.split()
    if not parts:
        raise LaunchError(f"{where}: empty substitution $()")
    kind, rest = parts[0], parts[1:]
    if kind == "var" and len(rest) == 1:
        if rest[0] not in args:
            raise LaunchError(f"{where}: $(var {rest[0]}) names no declared arg (declared: {', '.join(args) or 'none'})")
        return _text(args[rest[0]])
    if kind == "env" and len(rest) in (1, 2):
        if rest[0] in os.environ:
            return os.environ[rest[0]]
        if len(rest) == 2:
            return rest[1]
        raise LaunchError(f"{where}: environment variable {rest[0]} is not set")
    if kind == "if" and len(rest) == 3:
        return rest[1] if _truthy(rest[0]) else rest[2]
    if kind == "eq" and len(rest) == 2:
        return "true" if rest[0] == rest[1] else "false"
    if kind == "now" and not rest:
        return STARTED
    raise LaunchError(
        f"{where}: unknown substitution $({body}) (use var NAME, env NAME [DEFAULT], if COND A B, eq A B, now)"
    )


def _text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return "" if v is None else str(v)


# -- parsing ----------------------------------------------------------------------
def _validation_error(exc: ValidationError, path: Path, lines: dict[tuple, int], at: tuple, what: str) -> LaunchError:
    err = exc.errors()[0]
    loc = tuple("if" if p == "if_" else p for p in err["loc"])
    line = lines.get((*at, *loc)) or lines.get((*at, *loc[:-1])) or lines.get(at, 0)
    key = ".".join(str(p) for p in loc) or what
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif err["type"] == "missing":
        msg = "missing required key"
    return LaunchError(f"{path}:{line}: {what}: {key}: {msg}")


def parse(file: str | Path, cli_args: dict[str, str] | None = None) -> LaunchDescription:
    path = find_launch_file(str(file))
    desc = LaunchDescription(file=path)
    given = dict(cli_args or {})
    _parse_file(path, given, desc, top=True)
    return desc


def _typed(value: Any) -> Any:
    """`frames:=30` is an int and `render:=false` a bool, as if written in the YAML."""
    if not isinstance(value, str):
        return value
    try:
        return yaml.safe_load(value) if value.strip() else ""
    except yaml.YAMLError:
        return value


def _parse_file(path: Path, given: dict[str, Any], desc: LaunchDescription, top: bool) -> None:
    data, lines = _load_with_lines(path)
    if not isinstance(data, dict):
        raise LaunchError(f"{path}:1: a launch file is a mapping with a 'launch:' list")
    try:
        spec = FileSpec.model_validate(data)
    except ValidationError as exc:
        raise _validation_error(exc, path, lines, (), "launch file") from None
    if top:
        desc.network = spec.network
        _parse_machines(spec, path, lines, desc)
    elif spec.machines or spec.launcher:
        raise LaunchError(f"{path}:{lines.get(('machines',)) or lines.get(('launcher',), 0)}: machines: only the "
                          f"launch file given to the launcher names machines; move the map there")
    values: dict[str, Any] = {}
    _parse_list(spec.launch, ("launch",), path, lines, given, values, desc)
    unknown = sorted(set(given) - set(desc.args))
    if unknown:
        raise LaunchError(
            f"{path}: unknown argument {unknown[0]!r} (declared: {', '.join(desc.args) or 'none'}; see --show-args)"
        )
    if top:
        desc.values = values
        desc.summary = substitute(spec.summary, values, f"{path}:{lines.get(('summary',), 0)}")
        _check_machines(desc, path, lines)


def _parse_machines(spec: FileSpec, path: Path, lines: dict[tuple, int], desc: LaunchDescription) -> None:
    for name, m in spec.machines.items():
        where = f"{path}:{lines.get(('machines', name), 0)}"
        if not re.fullmatch(MACHINE, name) or not name:
            raise LaunchError(f"{where}: machines: {name!r}: a machine name is letters, digits, _ and -")
        if isinstance(m, str):
            try:
                m = MachineSpec(address=m)
            except ValidationError:
                raise LaunchError(f"{where}: machines: {name}: {m!r} is not an address; "
                                  f"write {name}: ADDRESS or {name}: {{address: ADDRESS, port: PORT}}") from None
        desc.machines[name] = m
    if spec.launcher is not None and spec.launcher not in desc.machines:
        raise LaunchError(f"{path}:{lines.get(('launcher',), 0)}: launcher: unknown machine {spec.launcher!r} "
                          f"(machines: {', '.join(desc.machines) or 'none'}); name one of machines:")
    desc.launcher = spec.launcher or next(iter(desc.machines), "")
    keys = Path(spec.keys).expanduser()
    desc.keys = keys if keys.is_absolute() else (Path.cwd() / keys)
    desc.insecure = spec.insecure
    addresses = [m.address for m in desc.machines.values()]
    if len(set(addresses)) != len(addresses):
        raise LaunchError(f"{path}:{lines.get(('machines',), 0)}: machines: two machines share an address; "
                          f"give each machine its own")


def _check_machines(desc: LaunchDescription, path: Path, lines: dict[tuple, int]) -> None:
    """Every node's machine is one of the map's; the launcher's machine means local."""
    for n in desc.nodes:
        m = n.spec.machine
        if m and m not in desc.machines:
            known = ", ".join(desc.machines) or "none: the launch file has no machines: map"
            raise LaunchError(f"{n.where}: node {n.spec.name!r}: machine: unknown machine {m!r} (machines: {known}); "
                              f"add it to machines: or name one of them")
        if m == desc.launcher:
            n.spec.machine = ""


def _parse_list(items: list[Any], at: tuple, path: Path, lines: dict[tuple, int],
                given: dict[str, Any], values: dict[str, Any], desc: LaunchDescription, machine: str = "") -> None:
    for i, item in enumerate(items):
        here = (*at, i)
        where = f"{path}:{lines.get(here, 0)}"
        if not isinstance(item, dict) or len(item) != 1:
            raise LaunchError(f"{where}: each launch entry is one of arg:, node:, include:, group:")
        (kind, body), = item.items()
        body_at = (*here, kind)
        if kind == "arg":
            arg = _validate(ArgSpec, body, path, lines, body_at, "arg")
            if arg.name in given:
                text = arg.type == "str" or arg.pattern is not None  # taken as written: `off` is no bool
                values[arg.name] = arg.check(given[arg.name] if text else _typed(given[arg.name]), where)
            elif arg.default is not None:
                values[arg.name] = arg.check(substitute(arg.default, values, where), where)
            else:
                raise LaunchError(f"{where}: arg {arg.name!r} is required: pass {arg.name}:=VALUE")
            desc.args.setdefault(arg.name, arg)
            desc.where.setdefault(arg.name, where)
            if arg.type == "folder":
                desc.folders.append((arg.name, str(values[arg.name]), where))
            continue
        body = substitute(body, values, where)
        if kind == "node":
            node = _validate(NodeSpec, body, path, lines, body_at, "node")
            if node.active:
                node.machine = node.machine or machine
                flat = {".".join(str(p) for p in k[len(body_at):]): v for k, v in lines.items() if k[: len(body_at)] == body_at}
                if any(n.spec.name == node.name for n in desc.nodes):
                    raise LaunchError(f"{where}: node name {node.name!r} is used twice")
                desc.nodes.append(ResolvedNode(node, where, flat, str(path)))
        elif kind == "include":
            inc = _validate(IncludeSpec, body, path, lines, body_at, "include")
            if inc.active:
                target = (path.parent / inc.file) if not Path(inc.file).is_absolute() else Path(inc.file)
                if not target.is_file():
                    raise LaunchError(f"{where}: include: no such file {inc.file}")
                sub = LaunchDescription(file=target)
                _parse_file(target, {k: v for k, v in inc.args.items()}, sub, top=False)
                for n in sub.nodes:
                    n.spec.machine = n.spec.machine or inc.machine or machine
                if inc.namespace:
                    for n in sub.nodes:
                        n.spec.name = f"{inc.namespace.replace('/', '_')}_{n.spec.name}"
                        n.spec.namespace = "/".join(p for p in (inc.namespace, n.spec.namespace) if p)
                for n in sub.nodes:
                    if any(m.spec.name == n.spec.name for m in desc.nodes):
                        raise LaunchError(f"{n.where}: node name {n.spec.name!r} is used twice")
                desc.nodes.extend(sub.nodes)
                desc.folders.extend(sub.folders)
        elif kind == "group":
            grp = _validate(GroupSpec, body, path, lines, body_at, "group")
            if grp.active:
                _parse_list(grp.launch, (*body_at, "launch"), path, lines, given, values, desc, grp.machine or machine)
        else:
            raise LaunchError(f"{where}: unknown launch entry {kind!r} (use arg, node, include, group)")


def _validate(model: type[Strict], body: Any, path: Path, lines: dict[tuple, int], at: tuple, what: str) -> Any:
    if not isinstance(body, dict):
        raise LaunchError(f"{path}:{lines.get(at, 0)}: {what}: expected a mapping")
    try:
        return model.model_validate(body)
    except ValidationError as exc:
        raise _validation_error(exc, path, lines, at, what) from None
