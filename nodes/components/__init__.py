"""Connected components per colour and oriented boxes (core.py is the algorithm)."""

from nodes.components.node import ComponentsNode as NODE

__all__ = ["NODE"]
