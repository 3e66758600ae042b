"""Render: the moderngl character, the overlay video and the live browser preview."""

from nodes.render.node import RenderNode as NODE

__all__ = ["NODE"]
