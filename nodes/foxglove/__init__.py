"""Live bridge: the running graph over the Foxglove WebSocket protocol (node.py; the views: messages/foxglove.py)."""

from nodes.foxglove.node import FoxgloveBridge as NODE

__all__ = ["NODE"]
