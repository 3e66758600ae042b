"""Capture: camera, video file, image folder, MCAP log, and the fake camera."""

from nodes.capture.node import CaptureNode as NODE

__all__ = ["NODE"]
