"""Test node module for the launcher."""

from tests.graphnodes import Ticker as NODE

__all__ = ["NODE"]
