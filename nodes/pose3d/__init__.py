"""3-D skeleton: every camera's blobs and 2-D pose of one moment -> `/body/pose3d` and motion3d.csv."""

from nodes.pose3d.node import Pose3dNode as NODE

__all__ = ["NODE"]
