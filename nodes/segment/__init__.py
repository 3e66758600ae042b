"""Colour segmentation: seed HSV and colour filters -> label image (core.py is the algorithm)."""

from nodes.segment.node import SegmentNode as NODE

__all__ = ["NODE"]
