"""Skeleton solver: markers -> member angles, smoothing, motion.csv / motion.bvh export."""

from nodes.skeleton.node import SkeletonNode as NODE

__all__ = ["NODE"]
