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


def launch(*args: str, timeout: float = 60, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "launch", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def graph_processes(marker: str) -> list[int]:
    """PIDs of node processes whose command line contains `marker` (a run's config dir)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if "graph.run" in cmd and marker in cmd:
                pids.append(int(d.name))
    return pids


@pytest.fixture
def seed_dir() -> Path:
    if not SEED.is_dir():
        pytest.fail(f"the seed's data is expected in {SEED}")
    return SEED
