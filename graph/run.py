"""Process entry the launcher uses: `python -m graph.run CONFIG.json`.

The config (written by the launcher) names the node's module, its validated
params and the resolved endpoints of every port.
"""

from __future__ import annotations

import importlib
import sys

import cv2

from graph.node import Node, load_config, run_node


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
    return run_node(node_class(config["module"]), config)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
