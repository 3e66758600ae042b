"""Record and replay: MCAP logs of the graph's messages (mcap_io.py is the file format)."""

from nodes.record.node import RecordNode as NODE

__all__ = ["NODE"]
