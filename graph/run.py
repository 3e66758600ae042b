"""Process entry the launcher uses: `python -m graph.run CONFIG.json`.

The config (written by the launcher) names the node's module, its validated
params and the resolved endpoints of every port.
"""

from __future__ import annotations

import os
import signal
import sys

# Until the node installs its own handlers, a stop request during start-up (imports, LUT
# building) ends the process quietly instead of printing a KeyboardInterrupt traceback.
signal.signal(signal.SIGINT, lambda *_: os._exit(130))
signal.signal(signal.SIGTERM, lambda *_: os._exit(143))

# One thread per library, as cv2.setNumThreads(1) below: OpenBLAS's idle workers spin (1.9 % of all the
# graph's CPU, measured with perf), and two cores have no room for them; llvmpipe rasterizing in the render
# node's own thread (0 helpers) ran the render + record graph 8-9 % faster than with 1 or 2 helper threads,
# measured in turns. Set before numpy or GL are first loaded; an explicit setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("LP_NUM_THREADS", "0")

import importlib  # noqa: E402

import cv2  # noqa: E402

from graph.node import Node, load_config, run_node  # noqa: E402


def node_class(module: str) -> type[Node]:
    """Every node module exposes its class as `NODE`."""
    mod = importlib.import_module(module)
    cls = getattr(mod, "NODE", None)
    if not (isinstance(cls, type) and issubclass(cls, Node)):
        raise ImportError(f"module {module} has no NODE class")
    return cls


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m graph.run CONFIG.json", file=sys.stderr)
        return 2
    cv2.setNumThreads(1)
    config = load_config(argv[0])
    profile_dir = os.environ.get("EMC_PROFILE")  # EMC_PROFILE=DIR: each node writes DIR/<name>.prof (cProfile)
    if not profile_dir:
        return run_node(node_class(config["module"]), config)
    import cProfile

    profiler = cProfile.Profile()
    try:
        return profiler.runcall(run_node, node_class(config["module"]), config)
    finally:
        os.makedirs(profile_dir, exist_ok=True)
        profiler.dump_stats(os.path.join(profile_dir, f"{config['name']}.prof"))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
