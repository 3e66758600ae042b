"""The fake rig: N calibrated virtual webcams around an actor, with their exact truth, and board images.

Cameras stand on a circle of `distance` around the actor's spot (the world's origin, on the floor), one
every `spread_deg` degrees starting in front of the actor (camera 0, on +Z: the world's X is its right, as
DESIGN.md has it), at `height`, level, aimed at the actor's middle. Intrinsics are those of a VGA webcam
(about 60 deg across, principal point a few pixels off centre, mild barrel distortion), a little different
per camera as two real ones are.

Board images are what a user films (`python -m cameras.calibrate cameras`'s README steps): the board flat on the
floor at the actor's spot (the first shared view: it fixes the world's origin and up), then held there at
angles facing the cameras (shared views), then held close to each camera alone, turned and moved about the
image (intrinsics need corners near the image's edges, where the lens bends them most). Each is drawn with
`cv2.warpPerspective` from the printed board's image onto a supersampled ideal pinhole image, bent by the
lens with `cv2.remap`, averaged down to the camera's pixels, then a little defocus, uneven light and sensor
noise: calibration is then tested against known truth, as a real one cannot be.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from cameras.board import BoardSpec, board_image
from cameras.camera import Camera, RigError, load_cameras, look_at, save_cameras

# the fake rig's board: python -m cameras.calibrate board --size A1 --squares 5x4 --square-mm 140 (a VGA webcam
# 3.5 m from the board on the floor sees an A3 board's squares 5 px tall, too small to read its markers)
RIG_BOARD = BoardSpec(squares=(5, 4), square_m=0.14)
SUPERSAMPLE = 2
TEXTURE_PX_PER_SQUARE = 64


def webcam_intrinsics(index: int, width: int = 640, height: int = 480) -> tuple[np.ndarray, np.ndarray]:
    """K and dist of a plausible VGA webcam, varied a little with `index` (two webcams never agree)."""
    s = width / 640
    f = (554.0 + 7.0 * index) * s  # ~60 deg horizontal field of view
    K = np.array([[f, 0.0, width / 2 + (3.2 - 2.1 * index) * s],
                  [0.0, f * 1.003, height / 2 + (-2.6 + 1.4 * index) * s],
                  [0.0, 0.0, 1.0]])
    dist = np.array([-0.085 + 0.012 * index, 0.11 - 0.02 * index, 0.0006, -0.0004, 0.0])
    return K, dist


def make_rig(n: int = 2, spread_deg: float = 70.0, distance: float = 3.0, height: float = 1.9,
             aim_height: float = 0.9, width: int = 640, height_px: int = 480) -> list[Camera]:
    """The rig's true cameras, named cam0, cam1, ...; world frame and placement as the module says."""
    if n < 1:
        raise ValueError("a rig has at least one camera")
    cameras = []
    for i in range(n):
        a = math.radians(i * spread_deg)
        centre = np.array([distance * math.sin(a), height, distance * math.cos(a)])
        R = look_at(centre, (0.0, aim_height, 0.0))
        K, dist = webcam_intrinsics(i, width, height_px)
        cameras.append(Camera(f"cam{i}", width, height_px, K, dist, R, -R @ centre))
    return cameras


FAKE_RIG = "fake"  # what `cameras:=` names the fake rig by, wherever a camera file is asked for
FAKE_RIG_SIZE = 5  # cam0 ... cam4, 70 degrees apart: any of them may be asked for by name


def load_rig(source: str | Path, names: Sequence[str] | None = None) -> dict[str, Camera]:
    """The cameras of `cameras.yaml` at `source`, or of the fake rig (`fake`); with `names`, exactly those, in
    that order (RigError, one line, for a camera the rig does not have)."""
    if str(source) == FAKE_RIG:
        rig = {c.name: c for c in make_rig(FAKE_RIG_SIZE)}
        missing = [n for n in names or () if n not in rig]
        if missing:
            raise RigError(f"the fake rig has no camera {', '.join(map(repr, missing))} (it has "
                           f"{', '.join(rig)}); name the views cam0, cam1, ...")
    else:
        rig = load_cameras(source, names)
    return {n: rig[n] for n in names} if names is not None else rig


# -- board poses ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BoardPose:
    """Where a board is: board point X (board frame) is at `R @ X + t` in the world; `only` names the one
    camera of a view meant for it alone (None: every camera that sees it)."""

    name: str
    R: np.ndarray
    t: np.ndarray
    only: str | None = None


def _rot(axis: Sequence[float], deg: float) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis, dtype=np.float64) * math.radians(deg))[0]


def _facing(centre: np.ndarray, toward: np.ndarray, spec: BoardSpec, roll: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """R, t of a board upright (its y down the world's -Y) centred at `centre` with its face toward `toward`."""
    z = centre - toward  # the board's z points into the page, away from the viewer
    z = z / np.linalg.norm(z)
    x = np.cross([0.0, -1.0, 0.0], z)
    x = x / np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1) @ _rot((0, 0, 1), roll)
    return R, centre - R @ spec.centre


def floor_pose(spec: BoardSpec, yaw_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The board lying face up centred on the world's origin, its x along X turned by `yaw_deg` about Y."""
    R = _rot((0, 1, 0), yaw_deg) @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # x -> X, y -> Z, z -> -Y
    return R, -R @ spec.centre


def board_poses(cameras: Sequence[Camera], spec: BoardSpec = RIG_BOARD, floor: int = 3, held: int = 8,
                solo: int = 20, seed: int = 0) -> list[BoardPose]:
    """A calibration session: `floor` views of the board lying on the floor (the first centred on the origin,
    the others a little about it), `held` views held up at the actor's spot, `solo` close to each camera."""
    rng = np.random.default_rng(seed)
    poses = []
    for i in range(floor):  # at 30 deg the default rig's two cameras read the far board's markers best
        R, t = floor_pose(spec, yaw_deg=30.0 + rng.uniform(-15, 15) * (i > 0))
        shift = np.array([rng.uniform(-0.4, 0.4), 0.0, rng.uniform(-0.4, 0.3)]) * (i > 0)
        poses.append(BoardPose(f"shared_{i:02d}", R, t + shift))
    centres = np.array([c.centre for c in cameras])
    middle = centres.mean(axis=0)
    for i in range(floor, floor + held):
        spot = np.array([rng.uniform(-0.25, 0.25), rng.uniform(0.8, 1.5), rng.uniform(-0.25, 0.25)])
        R, t = _facing(spot, middle, spec, roll=rng.uniform(-25, 25))
        tilt = _rot(rng.normal(size=3) / np.sqrt(3), rng.uniform(10, 30))
        poses.append(BoardPose(f"shared_{i:02d}", tilt @ R, spot - tilt @ R @ spec.centre))
    for cam in cameras:
        for j in range(solo):
            depth = rng.uniform(0.9, 1.7)
            # anywhere across the image, corners included: where the lens bends most
            u, v = rng.uniform(0.2, 0.8) * cam.width, rng.uniform(0.22, 0.78) * cam.height
            ray = cam.rays(np.array([u, v]))
            spot = cam.centre + ray * depth
            R, t = _facing(spot, cam.centre, spec, roll=rng.uniform(-30, 30))
            tilt = _rot(rng.normal(size=3) / np.sqrt(3), rng.uniform(15, 40))
            poses.append(BoardPose(f"{cam.name}_solo_{j:02d}", tilt @ R, spot - tilt @ R @ spec.centre,
                                   only=cam.name))
    return poses


# -- drawing --------------------------------------------------------------------------------------------------
@lru_cache(maxsize=8)
def _texture(spec: BoardSpec) -> tuple[np.ndarray, int]:
    """The printed board (channel 0) and where paper is (channel 1), with the paper's white border."""
    margin = TEXTURE_PX_PER_SQUARE // 2
    paper = board_image(spec, TEXTURE_PX_PER_SQUARE, margin).astype(np.float32)
    return np.dstack([paper, np.ones_like(paper)]), margin


@lru_cache(maxsize=16)
def _lens_map(camera: Camera, s: int) -> tuple[np.ndarray, np.ndarray]:
    """For each supersampled pixel of the camera's (distorted) image, where it is in the ideal pinhole one."""
    xs = (np.arange(camera.width * s, dtype=np.float64) - (s - 1) / 2) / s
    ys = (np.arange(camera.height * s, dtype=np.float64) - (s - 1) / 2) / s
    grid = np.stack(np.meshgrid(xs, ys), axis=-1)
    ideal = camera.normalise(grid) @ camera.K[:2, :2].T + camera.K[:2, 2]
    ideal = ideal * s + (s - 1) / 2
    return ideal[..., 0].astype(np.float32), ideal[..., 1].astype(np.float32)


def sees(camera: Camera, pose: BoardPose, spec: BoardSpec) -> bool:
    """Whether the camera sees the board's printed face, with some of it in the frame."""
    outline = spec.outline @ pose.R.T + pose.t
    if (camera.depth(outline) < 0.2).any():
        return False
    if np.dot(camera.centre - pose.t, pose.R[:, 2]) >= 0:  # looking at its back
        return False
    uv = camera.project(outline)
    return bool(((uv[:, 0] > 0) & (uv[:, 0] < camera.width) & (uv[:, 1] > 0) & (uv[:, 1] < camera.height)).any())


def render_board(camera: Camera, pose: BoardPose, spec: BoardSpec = RIG_BOARD, seed: int = 0,
                 noise: float = 2.0, blur_px: float = 0.5) -> np.ndarray:
    """The camera's 8-bit grey frame of the board at `pose` in a plain room."""
    rng = np.random.default_rng(seed)
    s = SUPERSAMPLE
    tex, margin = _texture(spec)
    ppm = TEXTURE_PX_PER_SQUARE / spec.square_m
    # texture pixel -> board metres -> camera -> ideal supersampled pixel
    tex_to_board = np.array([[1 / ppm, 0, (0.5 - margin) / ppm], [0, 1 / ppm, (0.5 - margin) / ppm], [0, 0, 1]])
    Rc, tc = camera.R @ pose.R, camera.R @ pose.t + camera.t
    plane = np.column_stack([Rc[:, 0], Rc[:, 1], tc])
    to_ss = np.array([[s, 0, (s - 1) / 2], [0, s, (s - 1) / 2], [0, 0, 1]])
    H = to_ss @ camera.K @ plane @ tex_to_board
    size = (camera.width * s, camera.height * s)
    # paper and coverage (alpha) in one two-channel image: one warp, one lens remap, one averaging down
    layers = cv2.warpPerspective(tex, H, size, flags=cv2.INTER_LINEAR, borderValue=0)
    mx, my = _lens_map(camera, s)
    layers = cv2.remap(layers, mx, my, cv2.INTER_LINEAR, borderValue=0)
    layers = cv2.resize(layers, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    paper, alpha = layers[..., 0], layers[..., 1]
    # a room: a wall in uneven light behind; ink 30, paper 215 under light that falls off across the frame
    yy, xx = np.mgrid[0:camera.height, 0:camera.width].astype(np.float32)
    gx, gy = rng.uniform(-0.3, 0.3, size=2)
    light = 1.0 + gx * (xx / camera.width - 0.5) + gy * (yy / camera.height - 0.5)
    wall = rng.uniform(90, 150) + 12 * np.sin(xx / rng.uniform(40, 90) + rng.uniform(0, 6)) * np.cos(yy / 70)
    board = 30 + paper * (185 / 255)
    img = (alpha * board + (1 - alpha) * wall) * light
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    img = img + rng.normal(0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def board_views(cameras: Sequence[Camera], poses: Sequence[BoardPose], spec: BoardSpec = RIG_BOARD,
                seed: int = 0, **render: float) -> dict[str, dict[str, np.ndarray]]:
    """Per camera, its frames by view name (a shared view has the same name in every camera that sees it)."""
    out: dict[str, dict[str, np.ndarray]] = {c.name: {} for c in cameras}
    for k, pose in enumerate(poses):
        for i, cam in enumerate(cameras):
            if (pose.only is None or pose.only == cam.name) and sees(cam, pose, spec):
                out[cam.name][pose.name] = render_board(cam, pose, spec, seed=seed * 100003 + k * 101 + i, **render)
    return out


def write_views(views: dict[str, dict[str, np.ndarray]], out: Path) -> None:
    """One folder per camera, one PNG per view: what `cameras.calibrate cameras --views NAME=FOLDER` reads."""
    for cam, frames in views.items():
        (out / cam).mkdir(parents=True, exist_ok=True)
        for name, img in frames.items():
            cv2.imwrite(str(out / cam / f"{name}.png"), img)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cameras.fake", description="Write the fake rig's board images (one "
                                 "folder per camera) and its true cameras.yaml, to try the calibration on.")
    ap.add_argument("--out", type=Path, required=True, help="folder to write cam0/, cam1/, ... and truth.yaml into")
    ap.add_argument("--cameras", type=int, default=2, help="how many cameras (default 2)")
    ap.add_argument("--spread", type=float, default=70.0, help="degrees between neighbouring cameras (default 70)")
    ap.add_argument("--distance", type=float, default=3.0, help="metres from each camera to the actor (default 3)")
    ap.add_argument("--seed", type=int, default=0)
    ns = ap.parse_args(argv)
    cameras = make_rig(ns.cameras, ns.spread, ns.distance)
    views = board_views(cameras, board_poses(cameras, seed=ns.seed), seed=ns.seed)
    ns.out.mkdir(parents=True, exist_ok=True)
    write_views(views, ns.out)
    save_cameras(ns.out / "truth.yaml", cameras, header="the fake rig's true cameras (python -m cameras.fake)")
    for cam, frames in views.items():
        print(f"{ns.out / cam}: {len(frames)} board frames")
    print(f"wrote {ns.out / 'truth.yaml'}; calibrate with python -m cameras.calibrate cameras "
          + " ".join(f"--views {c}={ns.out / c}" if i == 0 else f"{c}={ns.out / c}" for i, c in enumerate(views))
          + f" --squares {RIG_BOARD.squares[0]}x{RIG_BOARD.squares[1]} --square-mm {RIG_BOARD.square_m * 1000:g}"
          " --out cameras.yaml")
    return 0


if __name__ == "__main__":
    sys.exit(main())
