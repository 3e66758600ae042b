"""Shared helpers: run the launcher as a user would, find the seed's data."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SEED = ROOT.parent / "shared" / "seed"


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text).lstrip())
    return path


def launch(*args: str, timeout: float = 60, cwd: Path = ROOT, mark: str = "") -> subprocess.CompletedProcess:
    """Run the launcher; `mark` tags its environment so graph_processes() can find its nodes."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), EMC_TEST_MARK=mark)
    return subprocess.run([sys.executable, "-m", "launch", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def start_launch(*args: str, mark: str = "") -> subprocess.Popen:
    """The launcher as a background process (text output, stderr in stdout), for tests that act on a running
    graph; read its lines with read_lines()."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), EMC_TEST_MARK=mark)
    return subprocess.Popen([sys.executable, "-m", "launch", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def read_lines(proc: subprocess.Popen) -> list[str]:
    """The launcher's output lines as they come (a thread reads them), so a test can wait for one."""
    lines: list[str] = []

    def read() -> None:
        for line in iter(proc.stdout.readline, ""):
            lines.append(line)

    threading.Thread(target=read, daemon=True).start()
    return lines


def wait_for_line(lines: list[str], text: str, timeout: float) -> str | None:
    """The first line containing `text`, waiting up to `timeout` s for it."""
    deadline = time.monotonic() + timeout
    while True:
        hit = next((line for line in list(lines) if text in line), None)
        if hit is not None or time.monotonic() > deadline:
            return hit
        time.sleep(0.05)


def node_pid(mark: str, name: str) -> int:
    """The live process of node `name` in the run tagged `mark`."""
    for pid in graph_processes(mark):
        try:
            if f"/{name}.json".encode() in Path(f"/proc/{pid}/cmdline").read_bytes():
                return pid
        except OSError:
            continue
    raise AssertionError(f"no process of node {name}")


def graph_processes(mark: str) -> list[int]:
    """PIDs of live node processes started by a launcher run with EMC_TEST_MARK=mark."""
    assert mark
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes()
                env = (d / "environ").read_bytes().split(b"\0")
                state = (d / "stat").read_text().split(") ")[-1][:1]
            except OSError:
                continue
            if b"graph.run" in cmd and f"EMC_TEST_MARK={mark}".encode() in env and state != "Z":
                pids.append(int(d.name))
    return pids


@pytest.fixture(scope="session")
def seed_dir() -> Path:
    if not SEED.is_dir():
        pytest.fail(f"the seed's data is expected in {SEED}")
    return SEED
