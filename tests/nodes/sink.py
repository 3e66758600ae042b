"""Test node module for the launcher."""

from tests.graphnodes import Sink as NODE

__all__ = ["NODE"]
