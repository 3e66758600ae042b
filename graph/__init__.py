"""The node runtime (node.py) and its ZeroMQ transport (transport.py, shm.py).

Names are loaded on first use, so that importing the package costs nothing:
`python -m graph.run` installs its stop handlers before numpy, zmq and
pydantic load, and a node stopped during start-up leaves no traceback.
"""

from __future__ import annotations

import importlib
from typing import Any

_HOMES = {"Node": "graph.node", "NodeError": "graph.node", "NodeParams": "graph.node", "Port": "graph.node",
          "run_node": "graph.node", "Publisher": "graph.transport", "Subscriber": "graph.transport"}

__all__ = sorted(_HOMES)


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'graph' has no attribute {name!r}")
