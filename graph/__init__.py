"""The node runtime (node.py) and its ZeroMQ transport (transport.py)."""

from graph.node import Node, NodeError, NodeParams, Port, run_node
from graph.transport import Publisher, Subscriber

__all__ = ["Node", "NodeError", "NodeParams", "Port", "Publisher", "Subscriber", "run_node"]
