"""Shared helpers: run the launcher as a user would, find the seed's data."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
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
