"""Test node module for the launcher."""

from tests.graphnodes import Relay as NODE

__all__ = ["NODE"]
