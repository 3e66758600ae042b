"""Cameras of a rig: their models, `cameras.yaml`, triangulation, the ChArUco board and its calibration.

One home for what capture (several cameras), the 3-D solver and render all need to know about cameras, as
`body/` is the body model's; no node imports another node for it. World frame and file format: DESIGN.md,
"Two or more cameras (3-D)". `cameras.fake` is the fake rig (calibrated virtual cameras with their truth).
"""

from cameras.camera import Camera, CameraNames, RigError, load_cameras, look_at, save_cameras
from cameras.triangulate import Axis, triangulate_axis, triangulate_points

__all__ = ["Axis", "Camera", "CameraNames", "RigError", "load_cameras", "look_at", "save_cameras", "triangulate_axis",
           "triangulate_points"]
