"""A calibrated camera and `cameras.yaml`.

OpenCV's convention throughout (DESIGN.md): a world point X (metres, Y up) is R X + t in the camera, whose
axes are x right, y down, z forward; pixels are K times the distorted normalised point, distortion
(k1, k2, p1, p2, k3) as `cv2.projectPoints` applies it, pixel centres at integer coordinates. Projection is
plain numpy (the same numbers as `cv2.projectPoints`, tested) so that batches of any shape go through in one
call; the inverse (undistortion) is iterative and left to OpenCV.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Annotated

import cv2
import numpy as np
import yaml
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator, model_validator

from graph.yamlfile import load_model, write_atomic

# undistortion converges to well below a thousandth of a pixel on a webcam's lens
_UNDISTORT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)


def _distinct(names: list[str]) -> list[str]:
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"{names} name a camera twice ({', '.join(twice)}): list each camera once")
    return names


CameraNames = Annotated[list[str], AfterValidator(_distinct)]  # a node's cameras (`views`), each named once


class RigError(ValueError):
    """A bad camera file or rig: the message names the file (or camera) and what is wrong, in one line."""


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera with lens distortion, placed in the world; arrays are float64."""

    name: str
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray

    def __post_init__(self) -> None:
        for key, shape in (("K", (3, 3)), ("dist", (5,)), ("R", (3, 3)), ("t", (3,))):
            value = np.asarray(getattr(self, key), dtype=np.float64).reshape(shape)
            value.setflags(write=False)
            object.__setattr__(self, key, value)

    @cached_property
    def centre(self) -> np.ndarray:
        """The optical centre in the world: where R X + t is zero (computed once: a camera never moves)."""
        c = -self.R.T @ self.t
        c.setflags(write=False)
        return c

    @cached_property
    def P(self) -> np.ndarray:
        """(3, 4) [R | t]: the projection of ideal normalised coordinates (triangulation's rows)."""
        p = np.hstack([self.R, self.t[:, None]])
        p.setflags(write=False)
        return p

    @property
    def rvec(self) -> np.ndarray:
        return cv2.Rodrigues(self.R)[0].ravel()

    def to_camera(self, x: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) camera coordinates."""
        return np.asarray(x, dtype=np.float64) @ self.R.T + self.t

    def depth(self, x: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (...,) distance along the optical axis (negative behind the lens)."""
        return self.to_camera(x)[..., 2]

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) ideal normalised points -> (..., 2) pixels, as `cv2.projectPoints` does after the division."""
        k1, k2, p1, p2, k3 = self.dist
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        K = self.K
        return np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=-1)

    def project(self, x: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 2) pixels; NaN for a point on or behind the lens's plane."""
        c = self.to_camera(x)
        z = c[..., 2:3]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = np.where(z > 1e-9, c[..., :2] / z, np.nan)
        return self.distort(xy)

    def normalise(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) pixels -> (..., 2) ideal normalised points (x/z, y/z in the camera): the lens undone."""
        uv = np.asarray(uv, dtype=np.float64)
        flat = uv.reshape(-1, 1, 2)
        if flat.shape[0] == 0:
            return uv.copy()
        out = cv2.undistortPoints(flat, self.K, self.dist, criteria=_UNDISTORT)
        return out.reshape(uv.shape)

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) pixels -> (..., 3) unit directions in the world of the rays through them (from `centre`)."""
        return self.rays_normalised(self.normalise(uv))

    def rays_normalised(self, xy: np.ndarray) -> np.ndarray:
        """`rays` of points already `normalise`d (a caller that needs them for other things too undoes the
        lens once)."""
        d = np.concatenate([xy, np.ones_like(xy[..., :1])], axis=-1) @ self.R  # R.T @ d, row-wise
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def check_frame(self, width: int, height: int, where: str = "") -> None:
        """A frame of another size than the calibration's would misplace every ray: say so, in one line."""
        if (width, height) != (self.width, self.height):
            raise RigError(f"{where + ': ' if where else ''}camera {self.name!r} gives {width}x{height} frames but "
                           f"was calibrated at {self.width}x{self.height}; calibrate it again at this size")


def look_at(centre: Sequence[float], target: Sequence[float], up: Sequence[float] = (0.0, 1.0, 0.0)) -> np.ndarray:
    """R (world -> camera) of a camera at `centre` looking at `target`, level: its x axis is horizontal."""
    z = np.asarray(target, dtype=np.float64) - np.asarray(centre, dtype=np.float64)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle of the rotation that takes `b` to `a`."""
    cos = (np.trace(a @ b.T) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


# -- cameras.yaml ---------------------------------------------------------------------------------------------
class CameraEntry(BaseModel):
    """One camera of `cameras.yaml`, as DESIGN.md fixes it."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1)
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    K: list[list[float]]
    dist: list[float]
    R: list[list[float]]
    t: list[float]
    rms_px: float | None = Field(default=None, ge=0, description="reprojection RMS of its calibration")

    @field_validator("K", "R")
    @classmethod
    def _three_by_three(cls, v: list[list[float]]) -> list[list[float]]:
        if len(v) != 3 or any(len(row) != 3 for row in v):
            raise ValueError("must be a 3x3 matrix (three rows of three numbers)")
        if not np.isfinite(v).all():
            raise ValueError("must hold finite numbers")
        return v

    @field_validator("dist")
    @classmethod
    def _five(cls, v: list[float]) -> list[float]:
        if len(v) != 5 or not np.isfinite(v).all():
            raise ValueError("must be five finite numbers [k1, k2, p1, p2, k3]")
        return v

    @field_validator("t")
    @classmethod
    def _three(cls, v: list[float]) -> list[float]:
        if len(v) != 3 or not np.isfinite(v).all():
            raise ValueError("must be three finite numbers [x, y, z]")
        return v

    @model_validator(mode="after")
    def _geometry(self) -> CameraEntry:
        K, R = np.array(self.K), np.array(self.R)
        if K[0, 0] <= 0 or K[1, 1] <= 0 or K[1, 0] != 0 or list(K[2]) != [0, 0, 1]:
            raise ValueError(f"camera {self.name!r}: K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-5 or np.linalg.det(R) < 0:
            raise ValueError(f"camera {self.name!r}: R is not a rotation (orthonormal, determinant +1)")
        return self

    def camera(self) -> Camera:
        return Camera(self.name, self.width, self.height, np.array(self.K), np.array(self.dist), np.array(self.R),
                      np.array(self.t))


class CamerasFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    cameras: list[CameraEntry] = Field(min_length=1)

    @field_validator("cameras")
    @classmethod
    def _unique(cls, v: list[CameraEntry]) -> list[CameraEntry]:
        names = [c.name for c in v]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"camera names must be unique ({', '.join(twice)} twice)")
        return v


def load_cameras(path: str | Path, names: Iterable[str] | None = None) -> dict[str, Camera]:
    """Cameras by name; with `names`, exactly those must be in the file (a rig of other cameras is a mistake)."""
    path = Path(path)
    if not path.is_file():
        raise RigError(f"{path}: no such camera file (make one with python -m cameras.calibrate cameras)")
    entries = load_model(path, CamerasFile, RigError).cameras
    cameras = {e.name: e.camera() for e in entries}
    if names is not None:
        wanted = list(names)
        missing = [n for n in wanted if n not in cameras]
        if missing:
            raise RigError(f"{path}: no camera {', '.join(map(repr, missing))} (the file has "
                           f"{', '.join(cameras)}); calibrate these cameras together or rename them")
    return cameras


def load_rms(path: str | Path) -> dict[str, float | None]:
    """Each camera's calibration RMS (None for a hand-made file without one)."""
    return {e.name: e.rms_px for e in load_model(Path(path), CamerasFile, RigError).cameras}


def dump_cameras(cameras: Sequence[Camera], rms_px: dict[str, float] | None = None) -> str:
    """`cameras.yaml` text: one flow-style list per matrix row, so the file reads like the matrices."""
    rms_px = rms_px or {}
    out = ["cameras:"]
    for c in cameras:
        def row(values: Iterable[float]) -> str:
            return "[" + ", ".join(f"{float(v):.10g}" for v in values) + "]"
        out += [f"- name: {yaml.safe_dump(c.name, default_style=None).splitlines()[0]}",
                f"  width: {c.width}", f"  height: {c.height}",
                "  K: [" + ", ".join(row(r) for r in c.K) + "]",
                f"  dist: {row(c.dist)}",
                "  R: [" + ", ".join(row(r) for r in c.R) + "]",
                f"  t: {row(c.t)}"]
        if c.name in rms_px:
            out.append(f"  rms_px: {float(rms_px[c.name]):.4f}")
    return "\n".join(out) + "\n"


def save_cameras(path: str | Path, cameras: Sequence[Camera], rms_px: dict[str, float] | None = None,
                 header: str = "") -> None:
    """Whole or not at all: a reader never sees half a file (a temporary file beside it, then one rename)."""
    path = Path(path)
    text = "".join(f"# {line}\n" for line in header.splitlines()) + dump_cameras(cameras, rms_px)
    CamerasFile.model_validate(yaml.safe_load(text))  # never write what load_cameras would refuse
    write_atomic(path, text)
