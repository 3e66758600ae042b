"""Calibrate cameras with a ChArUco board: `python -m cameras.calibrate board|cameras ...` (see --help of each).

`board` writes the board to print (or show on a screen). `cameras` takes, per camera, a folder of frames or a
video of the board being moved about, and writes `cameras.yaml` (DESIGN.md, "Two or more cameras"):

1. Intrinsics, per camera, from every frame in which it saw the board (`cv2.calibrateCamera` on the
   ChArUco corners, k3 fixed at 0: a webcam's lens needs k1, k2, p1, p2 and a dozen views cannot pin more);
   views far off the others are dropped once and the fit repeated.
2. Extrinsics from the moments the board was seen by two or more cameras at once (frames of one name in
   every folder, or of one index in every video): each camera's board pose (`solvePnP`), chained from the
   first camera to the others, then refined together (Levenberg-Marquardt on every corner's reprojection
   in every camera, Huber-weighted; the intrinsics stay as step 1 found them).
3. The world frame: the first shared moment's board lies on the floor; every shared view in its plane is
   floor too (a board laid at several spots pins the floor's tilt better than one), the floor's normal
   is up (Y), the first camera's right, laid on the floor, is X, Z comes towards that camera; the origin is
   the first board's centre; metres.

Each camera's `rms_px` is its corners' reprojection RMS under the file's cameras (its own views' board poses
for the frames only it saw, the rig's for the shared ones). Any failure is one line, with what to do, exit 2.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from cameras.board import BoardError, BoardSpec, Detection, detect, fit_square_mm, page_image, parse_page, png_with_dpi
from cameras.camera import Camera, RigError, save_cameras
from cameras.lm import huber_lm

IMAGE_EXTENSIONS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
Progress = Callable[[str], None]
NEAR_SQUARE_PX = 18.0  # squares at least this big in the image give intrinsics-grade corners


class CalibrationError(RigError):
    """Calibration cannot give a good rig: one line saying why and what to film instead."""


def _quiet(_: str) -> None:
    pass


# -- poses ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Pose:
    """A rigid transform x -> R x + t, kept as OpenCV's rotation vector for the solvers."""

    r: np.ndarray
    t: np.ndarray

    @staticmethod
    def from_matrix(R: np.ndarray, t: np.ndarray) -> Pose:
        return Pose(cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0].ravel(), np.asarray(t, dtype=np.float64).ravel())

    @property
    def R(self) -> np.ndarray:
        return cv2.Rodrigues(self.r)[0]

    def then(self, other: Pose) -> Pose:
        """This transform followed by `other`."""
        r, t = cv2.composeRT(self.r, self.t, other.r, other.t)[:2]
        return Pose(r.ravel(), t.ravel())

    def inverse(self) -> Pose:
        R = self.R
        return Pose(-self.r, -R.T @ self.t)


def board_pose(det: Detection, K: np.ndarray, dist: np.ndarray) -> Pose:
    """The board -> camera pose of one view: IPPE (the planar solver) refined by Levenberg-Marquardt."""
    obj, img = det.object_points, det.image_points
    ok, r, t = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, r, t = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    r, t = cv2.solvePnPRefineLM(obj, img, K, dist, r, t)
    return Pose(r.ravel(), t.ravel())


# -- intrinsics -----------------------------------------------------------------------------------------------
@dataclass
class Intrinsics:
    K: np.ndarray
    dist: np.ndarray
    rms_px: float
    poses: dict[str, Pose]  # board -> camera, per view used
    dropped: list[str] = field(default_factory=list)


def px_per_m(det: Detection) -> float:
    """How big the board looks (image px per board metre, from the corners' hull): it sets corner accuracy."""
    img = cv2.contourArea(cv2.convexHull(det.image_points.astype(np.float32)))
    obj = cv2.contourArea(cv2.convexHull(det.object_points[:, :2].astype(np.float32)))
    return float(np.sqrt(img / obj)) if obj > 0 else 0.0


def calibrate_intrinsics(name: str, dets: Mapping[str, Detection], size: tuple[int, int], square_m: float,
                         min_views: int = 6, max_views: int = 40, near_px: float = NEAR_SQUARE_PX) -> Intrinsics:
    """K and dist from the camera's board views.

    Views whose squares look smaller than `near_px` (a board far away or on the floor) are left out when
    there are enough others: their corners are found several times less exactly and pull the focal
    length by pixels. Near-repeats add time, not information: the rest are evenly thinned to `max_views`.
    """
    keys = sorted(dets)
    if len(keys) < min_views:
        raise CalibrationError(f"{name}: the board was found in {len(keys)} frame{'s' if len(keys) != 1 else ''}, "
                               f"at least {min_views} are needed: film it closer, whole, turned and moved into "
                               "every part of the image")
    scale = {k: px_per_m(dets[k]) * square_m for k in keys}  # px a square
    near = [k for k in keys if scale[k] >= near_px]
    keys = near if len(near) >= min_views else sorted(sorted(keys, key=lambda k: -scale[k])[:max(min_views, len(near))])
    if len(keys) > max_views:
        keys = [keys[round(i)] for i in np.linspace(0, len(keys) - 1, max_views)]
    flags = cv2.CALIB_FIX_K3

    def fit(use: list[str]) -> tuple[float, np.ndarray, np.ndarray, list, list, np.ndarray]:
        obj = [dets[k].object_points.astype(np.float32) for k in use]
        img = [dets[k].image_points.astype(np.float32) for k in use]
        rms, K, dist, rv, tv, _, _, per = cv2.calibrateCameraExtended(obj, img, size, None, None, flags=flags)
        return rms, K, dist.ravel()[:5], rv, tv, per.ravel()

    rms, K, dist, rv, tv, per = fit(keys)
    bad = [k for k, e in zip(keys, per, strict=True) if e > max(3 * np.median(per), 1.0)]
    if bad and len(keys) - len(bad) >= min_views:
        keys = [k for k in keys if k not in bad]
        rms, K, dist, rv, tv, per = fit(keys)
    else:
        bad = []
    poses = {k: Pose(r.ravel(), t.ravel()) for k, r, t in zip(keys, rv, tv, strict=True)}
    return Intrinsics(K, np.pad(dist, (0, 5 - len(dist))), float(rms), poses, bad)


# -- extrinsics -----------------------------------------------------------------------------------------------
def _residuals(det: Detection, pose: Pose, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    uv = cv2.projectPoints(det.object_points, pose.r, pose.t, K, dist)[0].reshape(-1, 2)
    return (uv - det.image_points).ravel()


def refine_rig(obs: list[tuple[int, str, Detection]], intrinsics: list[tuple[np.ndarray, np.ndarray]],
               cams: list[Pose], boards: dict[str, Pose], iterations: int = 30,
               huber_px: float = 1.5) -> tuple[list[Pose], dict[str, Pose]]:
    """Bundle adjustment of camera poses (camera 0 fixed: reference -> camera k) and board poses (board ->
    reference) on observations (camera index, view, corners), intrinsics fixed; analytic Jacobians, the
    corners Huber-weighted (`cameras.lm`, the solver `cameras.refine` shares)."""
    views = sorted(boards)
    vi = {v: i for i, v in enumerate(views)}
    n_cam = len(cams) - 1
    n_par = 6 * (n_cam + len(views))

    def unpack(x: np.ndarray) -> tuple[list[Pose], dict[str, Pose]]:
        c = [cams[0]] + [Pose(x[6 * i:6 * i + 3], x[6 * i + 3:6 * i + 6]) for i in range(n_cam)]
        b = {v: Pose(x[6 * (n_cam + i):6 * (n_cam + i) + 3], x[6 * (n_cam + i) + 3:6 * (n_cam + i) + 6])
             for i, v in enumerate(views)}
        return c, b

    def evaluate(x: np.ndarray, jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        c, b = unpack(x)
        res, rows = [], []
        for k, v, det in obs:
            K, dist = intrinsics[k]
            bp = b[v]
            if k == 0:
                uv, J = cv2.projectPoints(det.object_points, bp.r, bp.t, K, dist)
                jb, jc = J[:, :6], None
            else:
                r3, t3, dr3dr1, _, dr3dr2, _, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = cv2.composeRT(bp.r, bp.t, c[k].r, c[k].t)
                uv, J = cv2.projectPoints(det.object_points, r3, t3, K, dist)
                Jr, Jt = J[:, :3], J[:, 3:6]
                jb = np.hstack([Jr @ dr3dr1 + Jt @ dt3dr1, Jt @ dt3dt1])
                jc = np.hstack([Jr @ dr3dr2 + Jt @ dt3dr2, Jt @ dt3dt2])
            res.append((uv.reshape(-1, 2) - det.image_points).ravel())
            if jac:
                row = np.zeros((jb.shape[0], n_par))
                o = 6 * (n_cam + vi[v])
                row[:, o:o + 6] = jb
                if jc is not None:
                    row[:, 6 * (k - 1):6 * k] = jc
                rows.append(row)
        return np.concatenate(res), (np.vstack(rows) if jac else None)

    x = np.concatenate([np.r_[p.r, p.t] for p in cams[1:]] + [np.r_[boards[v].r, boards[v].t] for v in views])
    return unpack(huber_lm(evaluate, x, huber_px, iterations))


def floor_views(spec: BoardSpec, boards: Mapping[str, Pose], first: str) -> list[str]:
    """The views whose board lies in the plane of the board at `first` (within 4 deg and 3 cm): the floor."""
    n0 = boards[first].R[:, 2]
    c0 = boards[first].R @ spec.centre + boards[first].t
    return [v for v, p in boards.items() if abs(np.dot(p.R[:, 2], n0)) > np.cos(np.radians(4))
            and abs(np.dot(p.R @ spec.centre + p.t - c0, n0)) < 0.03]


def world_frame(spec: BoardSpec, boards: Mapping[str, Pose], first: str) -> Pose:
    """World -> reference camera (boards are board -> reference): the floor fitted to every floor view's
    corners together, the origin at the centre of the board at `first`; see the module docstring."""
    pts = np.concatenate([spec.corners @ boards[v].R.T + boards[v].t for v in floor_views(spec, boards, first)])
    mean = pts.mean(axis=0)
    up = np.linalg.svd(pts - mean)[2][-1]
    if np.dot(up, -mean) < 0:  # up is towards the reference camera (at the origin of its own frame)
        up = -up
    c0 = boards[first].R @ spec.centre + boards[first].t
    origin = c0 - np.dot(c0 - mean, up) * up
    x = np.array([1.0, 0.0, 0.0]) - up[0] * up
    x /= np.linalg.norm(x)
    return Pose.from_matrix(np.column_stack([x, up, np.cross(x, up)]), origin)


@dataclass
class RigCalibration:
    cameras: list[Camera]
    rms_px: dict[str, float]
    shared_views: int
    floor_count: int


def calibrate_rig(spec: BoardSpec, detections: Mapping[str, Mapping[str, Detection]],
                  sizes: Mapping[str, tuple[int, int]], min_views: int = 6, max_rms: float = 1.0,
                  progress: Progress = _quiet) -> RigCalibration:
    """Cameras (in `detections`' order, the first the reference) from their board detections by view."""
    names = list(detections)
    intr: dict[str, Intrinsics] = {}
    for name in names:
        started = time.perf_counter()
        intr[name] = calibrate_intrinsics(name, detections[name], sizes[name], spec.square_m, min_views)
        i = intr[name]
        dropped = f", {len(i.dropped)} poor views left out" if i.dropped else ""
        progress(f"{name}: intrinsics from {len(i.poses)} views: RMS {i.rms_px:.3f} px, f {i.K[0, 0]:.1f} px, "
                 f"centre ({i.K[0, 2]:.1f}, {i.K[1, 2]:.1f}){dropped} ({time.perf_counter() - started:.1f} s)")
    need = min(2, len(names))
    shared = sorted(v for v in {v for d in detections.values() for v in d}
                    if sum(v in detections[n] for n in names) >= need)
    if not shared:
        raise CalibrationError(f"the board was never seen by two cameras at once ({', '.join(names)} share no "
                               "frame name or video frame index): film it where every camera sees it, all at the "
                               "same moments (name the frames alike, or start the videos together)")
    # place the cameras one by one, each from the shared view it sees best with one already placed
    poses = {n: {v: board_pose(detections[n][v], intr[n].K, intr[n].dist) for v in shared if v in detections[n]}
             for n in names}
    placed = {names[0]: Pose(np.zeros(3), np.zeros(3))}  # reference -> camera
    while len(placed) < len(names):
        best = None
        for n in names:
            if n in placed:
                continue
            for m in placed:
                for v in shared:
                    if v in poses[n] and v in poses[m]:
                        score = min(len(detections[n][v]), len(detections[m][v]))
                        if best is None or score > best[0]:
                            best = (score, n, m, v)
        if best is None:
            lone = [n for n in names if n not in placed]
            raise CalibrationError(f"the board was never seen by {', '.join(lone)} at the same time as "
                                   f"{', '.join(placed)}: film it where these cameras see it together")
        _, n, m, v = best
        placed[n] = placed[m].then(poses[m][v].inverse()).then(poses[n][v])  # ref -> m -> board -> n
    cams = [placed[n] for n in names]
    boards: dict[str, Pose] = {}
    for v in shared:
        n = next(n for n in names if v in poses[n])
        boards[v] = poses[n][v].then(placed[n].inverse())  # board -> camera n -> reference
    obs = [(k, v, detections[n][v]) for k, n in enumerate(names) for v in shared if v in detections[n]]
    started = time.perf_counter()
    cams, boards = refine_rig(obs, [(intr[n].K, intr[n].dist) for n in names], cams, boards)
    world = world_frame(spec, boards, shared[0])
    tilt = np.degrees(np.arccos(np.clip(-world.R[1, 1], -1.0, 1.0)))  # the reference camera's down vs the floor's
    if tilt > 60:
        raise CalibrationError(f"the board of {shared[0]}, the first moment {need} cameras saw it, does not lie on "
                               f"the floor ({names[0]} would be tilted {tilt:.0f} deg): film it flat on the floor "
                               "first, seen by every camera (or drop the frames before that)")
    floor = len(floor_views(spec, boards, shared[0]))
    progress(f"extrinsics from {len(shared)} moments the board was seen by {need} or more cameras "
             f"({floor} on the floor; {time.perf_counter() - started:.1f} s)")
    out, rms = [], {}
    for k, n in enumerate(names):
        pose = world.then(cams[k])  # world -> reference -> camera k
        w, h = sizes[n]
        out.append(Camera(n, w, h, intr[n].K, intr[n].dist, pose.R, pose.t))
        res = [_residuals(detections[n][v], boards[v].then(cams[k]), intr[n].K, intr[n].dist)
               for v in shared if v in detections[n]]
        res += [_residuals(detections[n][v], p, intr[n].K, intr[n].dist)
                for v, p in intr[n].poses.items() if v not in boards]
        rms[n] = float(np.sqrt(np.mean(np.concatenate(res) ** 2) * 2))  # per corner: x and y together
        progress(f"{n}: at ({', '.join(f'{x:.3f}' for x in out[-1].centre)}) m, reprojection RMS {rms[n]:.3f} px")
    poor = {n: e for n, e in rms.items() if e > max_rms}
    if poor:
        n, e = max(poor.items(), key=lambda kv: kv[1])
        raise CalibrationError(f"{n}: reprojection RMS {e:.2f} px is above {max_rms:g} px: film the board flat (glued "
                               "to card), still and sharp, in good light, and check --squares and the dictionary")
    return RigCalibration(out, rms, len(shared), floor)


# -- reading frames -------------------------------------------------------------------------------------------
def _natural(name: str) -> list[object]:
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name)]


def read_frames(path: Path, every: int = 1) -> Iterator[tuple[str, np.ndarray]]:
    """(view name, grey frame): a folder's images by file name, or a video's frames by index."""
    if path.is_dir():
        files = sorted((p for p in path.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS), key=lambda p: _natural(p.name))
        if not files:
            raise CalibrationError(f"{path}: no images in this folder (PNG or JPEG frames of the board)")
        for p in files[::every]:
            img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise CalibrationError(f"{p}: not a readable image")
            yield p.stem, img
        return
    if not path.exists():
        raise CalibrationError(f"{path}: no such folder or video")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise CalibrationError(f"{path}: not a folder of frames nor a video OpenCV can read")
    i = n = 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            if i % every == 0:
                n += 1
                yield f"{i:06d}", cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            i += 1
    finally:
        cap.release()
    if n == 0:
        raise CalibrationError(f"{path}: the video has no frames OpenCV can decode")


def detect_all(spec: BoardSpec, name: str, frames: Iterable[tuple[str, np.ndarray]], progress: Progress = _quiet,
               where: str = "") -> tuple[tuple[int, int], dict[str, Detection]]:
    """The frames' size and the board in each frame that shows enough of it."""
    size: tuple[int, int] | None = None
    found: dict[str, Detection] = {}
    total = 0
    last = time.perf_counter()
    for key, img in frames:
        total += 1
        h, w = img.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise CalibrationError(f"{where or name}: frame {key} is {w}x{h}, the first was {size[0]}x{size[1]}: one "
                                   "camera, one frame size")
        det = detect(spec, img)
        if det is not None:
            found[key] = det
        if time.perf_counter() - last > 2.0:
            progress(f"{name}: {total} frames read, board in {len(found)}")
            last = time.perf_counter()
    if size is None:
        raise CalibrationError(f"{where or name}: no frames")
    progress(f"{name}: board found in {len(found)} of {total} frames of {where or name}")
    return size, found


# -- command line ---------------------------------------------------------------------------------------------
def _squares(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"(\d+)[xX](\d+)", text.strip())
    if not m:
        raise argparse.ArgumentTypeError(f"{text!r}: give squares across x down, e.g. 7x5")
    return int(m[1]), int(m[2])


def _board_args(ap: argparse.ArgumentParser, square_help: str) -> None:
    d = BoardSpec()
    ap.add_argument("--squares", type=_squares, default=d.squares, metavar="XxY",
                    help=f"squares across and down (default {d.squares[0]}x{d.squares[1]})")
    ap.add_argument("--square-mm", type=float, help=square_help)
    ap.add_argument("--marker-mm", type=float, help="the markers' side (default 0.6 of a square)")
    ap.add_argument("--dictionary", default=d.dictionary, help=f"ArUco dictionary (default {d.dictionary})")


def _spec(ns: argparse.Namespace, square_mm: float) -> BoardSpec:
    return BoardSpec(ns.squares, square_mm / 1000, None if ns.marker_mm is None else ns.marker_mm / 1000, ns.dictionary)


def _cmd_board(ns: argparse.Namespace) -> int:
    page = parse_page(ns.size, ns.dpi)
    square_mm = ns.square_mm
    if square_mm is None:
        square_mm = fit_square_mm(BoardSpec(ns.squares, 1.0, dictionary=ns.dictionary), page) if page.dpi else 100.0
    spec = _spec(ns, square_mm)
    data = png_with_dpi(page_image(spec, page), page.dpi)
    try:
        ns.out.write_bytes(data)
    except OSError as exc:
        raise CalibrationError(f"{ns.out}: cannot write the board ({exc.strerror}); check the folder") from None
    sq = f"{spec.squares[0]}x{spec.squares[1]}"
    if page.dpi:
        print(f"wrote {ns.out}: {page.width_mm:.0f}x{page.height_mm:.0f} mm at {page.dpi:g} dpi, {spec.describe()}")
        print(f"print it at 100 % (not 'fit to page'), glue it flat to card, measure a square, then calibrate with: "
              f"python -m cameras.calibrate cameras --squares {sq} --square-mm MEASURED --views cam0=... cam1=... "
              "--out cameras.yaml")
    else:
        print(f"wrote {ns.out}: {page.width_px}x{page.height_px} px, {spec.squares[0]}x{spec.squares[1]} squares, "
              f"{spec.dictionary}; show it full screen, measure a square on the screen, then calibrate with: "
              f"python -m cameras.calibrate cameras --squares {sq} --square-mm MEASURED ...")
    return 0


def _parse_views(items: list[str]) -> dict[str, Path]:
    views: dict[str, Path] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise CalibrationError(f"--views {item!r}: give NAME=FOLDER or NAME=VIDEO, e.g. cam0=frames/cam0")
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
            raise CalibrationError(f"--views {item!r}: a camera name is letters, digits and _ (it names its topics)")
        if name in views:
            raise CalibrationError(f"--views: camera {name!r} given twice")
        views[name] = Path(path)
    return views


def _cmd_cameras(ns: argparse.Namespace) -> int:
    views = _parse_views(ns.views)
    if ns.every < 1 or ns.min_views < 3:
        raise CalibrationError("--every must be at least 1 and --min-views at least 3")
    spec = _spec(ns, ns.square_mm if ns.square_mm is not None else BoardSpec().square_m * 1000)
    print(f"board: {spec.describe()}", flush=True)

    def say(line: str) -> None:
        print(line, flush=True)

    detections, sizes = {}, {}
    for name, path in views.items():
        sizes[name], detections[name] = detect_all(spec, name, read_frames(path, ns.every), say, str(path))
    result = calibrate_rig(spec, detections, sizes, ns.min_views, ns.max_rms, say)
    where = ", ".join(f"{n}={p}" for n, p in views.items())
    try:
        save_cameras(ns.out, result.cameras, result.rms_px,
                     header=f"calibrated by python -m cameras.calibrate cameras from {where}\nboard: {spec.describe()}")
    except OSError as exc:
        raise CalibrationError(f"{ns.out}: cannot write ({exc.strerror}); check the folder") from None
    print(f"wrote {ns.out} ({len(result.cameras)} cameras; worst RMS {max(result.rms_px.values()):.3f} px)")
    return 0


FILMING = """\
How to film (each camera into its own folder, or a video each):
  1. the board flat on the floor where the actor will stand, seen by every camera: it fixes the world
     (origin, floor, up); lay it at two or three more spots on the floor if you can;
  2. the board held up there at several angles, facing between the cameras, seen by every camera;
  3. the board close to each camera alone, turned up to 40 deg, in every part of its image.
Frames of one moment have the same file name in every folder (or the same index in every video).
Any failure (too few views, no shared views, a poor fit, a bad path) is one line and exit 2; nothing
is written then."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m cameras.calibrate", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Steps: print the board (board), film it with every camera (cameras), use "
                                        "the cameras.yaml. Exit status 2 with one line for any bad input.")
    sub = ap.add_subparsers(dest="command", required=True)
    b = sub.add_parser("board", help="write a ChArUco board to print or show on a screen",
                       description="Write a ChArUco board as a PNG (with its dpi, so that printing at 100 %% gives "
                                   "the squares' millimetres). A 3 m rig of VGA webcams needs big squares: A1 or A2 "
                                   "paper with --squares 5x4 or 6x5 (a square of 10 cm or more).")
    b.add_argument("--out", type=Path, required=True, help="the PNG to write")
    b.add_argument("--size", default="A4", help="A4, A3, ... A0, Letter, Tabloid, WxHmm or WxHpx (a screen); default A4")
    b.add_argument("--dpi", type=float, default=300.0, help="print resolution for paper sizes (default 300)")
    _board_args(b, "square side; default: the largest whole millimetres the paper takes")
    c = sub.add_parser("cameras", help="calibrate cameras from films of the board, write cameras.yaml",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description=__doc__.split("\n\n", 1)[1].split("\n\nEach camera")[0],
                       epilog=FILMING)
    c.add_argument("--views", nargs="+", required=True, metavar="NAME=FOLDER|VIDEO",
                   help="each camera's frames: a folder of images or a video; the first camera is the reference")
    c.add_argument("--out", type=Path, required=True, help="cameras.yaml to write (whole or not at all)")
    _board_args(c, f"the printed square's side as measured (default {BoardSpec().square_m * 1000:g}, the A4 board)")
    c.add_argument("--every", type=int, default=1, help="read every Nth frame (a long video: 5 or 10)")
    c.add_argument("--min-views", type=int, default=6, help="fewest frames with the board per camera (default 6)")
    c.add_argument("--max-rms", type=float, default=1.0, help="refuse a camera whose reprojection RMS is above "
                   "this many pixels (default 1.0)")
    return ap


def main(argv: list[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    cv2.setNumThreads(1)
    try:
        return _cmd_board(ns) if ns.command == "board" else _cmd_cameras(ns)
    except (CalibrationError, BoardError, RigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
