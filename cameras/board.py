"""The ChArUco calibration board: its spec, its printable image and its detection (OpenCV 5's `cv2.aruco`).

A ChArUco board is a chessboard with an ArUco marker in each white square: the markers name the corners,
so a board half out of the frame or half hidden by a hand still gives known corners, and the chessboard
corners are found to a fraction of a pixel. Board frame (OpenCV's): origin at the board's top-left outer
corner, x along its first side (the `squares[0]` squares), y down the printed page, z into the page; the
printed face is seen from -z. The metric size only scales the result, so what matters is that `square_m`
is what the print measures, not what was asked for (printers scale to fit).
"""

from __future__ import annotations

import re
import struct
import zlib
from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np

PAPER_MM = {"A5": (148.0, 210.0), "A4": (210.0, 297.0), "A3": (297.0, 420.0), "A2": (420.0, 594.0),
            "A1": (594.0, 841.0), "A0": (841.0, 1189.0), "LETTER": (215.9, 279.4), "TABLOID": (279.4, 431.8)}
MARKER_SHARE = 0.6
MARGIN_MM = 10.0  # printers leave a few millimetres unprinted; the board keeps clear of them


class BoardError(ValueError):
    """A bad board size or spec: one line naming it and what would do."""


@dataclass(frozen=True)
class BoardSpec:
    """What a detector must know of a printed board.

    `marker_m` defaults to 0.6 of a square (OpenCV's examples use 0.75): the white gap it leaves around
    each chessboard corner is what the corner is refined in, and on a board far away or seen at a slant a
    narrow gap lets the marker's edges pull the corner by tenths of a pixel (measured on the fake rig:
    corner RMS 0.58 px at 0.75, 0.07 px at 0.6, for a board on the floor 3.5 m away).
    """

    squares: tuple[int, int] = (7, 5)
    square_m: float = 0.038
    marker_m: float | None = None
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if min(self.squares) < 2 or self.squares[0] * self.squares[1] < 6:
            raise BoardError(f"a board of {self.squares[0]}x{self.squares[1]} squares is too small (at least 3x2)")
        if self.square_m <= 0:
            raise BoardError(f"square size {self.square_m} m: must be positive")
        if self.marker_m is None:
            object.__setattr__(self, "marker_m", MARKER_SHARE * self.square_m)
        if not 0 < self.marker_m < self.square_m:
            raise BoardError(f"marker size {self.marker_m} m must be smaller than the square ({self.square_m} m)")
        if not hasattr(cv2.aruco, self.dictionary):
            raise BoardError(f"{self.dictionary}: not an ArUco dictionary (e.g. DICT_4X4_50, DICT_5X5_100)")
        need = (self.squares[0] * self.squares[1]) // 2
        if cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0] < need:
            raise BoardError(f"{self.dictionary} has fewer than the {need} markers a "
                             f"{self.squares[0]}x{self.squares[1]} board needs; take a bigger dictionary")

    @property
    def size_m(self) -> tuple[float, float]:
        return self.squares[0] * self.square_m, self.squares[1] * self.square_m

    @property
    def centre(self) -> np.ndarray:
        """The board's centre in its own frame: where the world's origin goes when it lies on the floor."""
        w, h = self.size_m
        return np.array([w / 2, h / 2, 0.0])

    @property
    def corners(self) -> np.ndarray:
        """(n, 3) inner chessboard corners in the board frame, by corner id."""
        return cv_board(self).getChessboardCorners().astype(np.float64)

    @property
    def outline(self) -> np.ndarray:
        """(4, 3) the printed squares' outer corners."""
        w, h = self.size_m
        return np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]], dtype=np.float64)

    def describe(self) -> str:
        return (f"{self.squares[0]}x{self.squares[1]} squares of {self.square_m * 1000:.1f} mm, markers "
                f"{self.marker_m * 1000:.1f} mm, {self.dictionary}")


@cache
def cv_board(spec: BoardSpec) -> cv2.aruco.CharucoBoard:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    return cv2.aruco.CharucoBoard(spec.squares, spec.square_m, spec.marker_m, d)


@cache
def _detector(spec: BoardSpec) -> cv2.aruco.CharucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX  # markers placed well enough to name corners
    # a board on the floor across the room shows markers of 10 px, squashed to half: read their cells from
    # a finer grid, away from the cells' blurred borders, and let small markers stand close together
    # (on the fake rig's floor views: 20 of 24 boards found instead of 14)
    params.perspectiveRemovePixelPerCell = 8
    params.perspectiveRemoveIgnoredMarginPerCell = 0.25
    params.minCornerDistanceRate = 0.01
    params.minMarkerDistanceRate = 0.01
    params.minMarkerPerimeterRate = 0.015
    charuco = cv2.aruco.CharucoParameters()
    charuco.tryRefineMarkers = True
    return cv2.aruco.CharucoDetector(cv_board(spec), charuco, params)


def board_image(spec: BoardSpec, px_per_square: int, margin_px: int = 0) -> np.ndarray:
    """The board as an 8-bit grey image: board point (X, Y) m is pixel (X, Y) * px_per_square / square_m
    + margin_px - 0.5 (pixel centres at integers), so a renderer knows where every corner falls."""
    w, h = spec.squares[0] * px_per_square + 2 * margin_px, spec.squares[1] * px_per_square + 2 * margin_px
    return cv_board(spec).generateImage((w, h), marginSize=margin_px, borderBits=1)


@dataclass(frozen=True)
class Detection:
    """The board's corners found in one image: ids and their board-frame and image positions."""

    ids: np.ndarray  # (n,) int
    object_points: np.ndarray  # (n, 3) float64, board frame, metres
    image_points: np.ndarray  # (n, 2) float64, pixels

    def __len__(self) -> int:
        return len(self.ids)


def detect(spec: BoardSpec, image: np.ndarray, min_corners: int = 6) -> Detection | None:
    """The board's corners, or None when too few are found to give a pose (or all lie on one line)."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _, _ = _detector(spec).detectBoard(grey)
    if ids is None or len(ids) < min_corners:
        return None
    board = cv_board(spec)
    if board.checkCharucoCornersCollinear(ids):
        return None
    ids = ids.ravel().astype(np.int64)
    obj = board.getChessboardCorners()[ids].astype(np.float64)
    return Detection(ids, obj, refine_corners(grey, spec, obj, corners.reshape(-1, 2).astype(np.float64)))


def refine_corners(grey: np.ndarray, spec: BoardSpec, obj: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Each corner refined in a window a third of its own square's image size.

    The detector refines every corner in one fixed window, which on a board far away or seen at a slant
    reaches the markers' edges and pulls the corner by tenths of a pixel; a window scaled to the square
    (from the board's homography at that corner) sees only the corner's own two edges.
    """
    H, _ = cv2.findHomography(obj[:, :2], uv)
    if H is None:
        return uv
    h = spec.square_m / 2
    steps = np.array([[h, 0.0], [0.0, h], [-h, 0.0], [0.0, -h]])
    around = (obj[:, None, :2] + steps[None]).reshape(-1, 2)
    moved = cv2.perspectiveTransform(around.reshape(-1, 1, 2), H).reshape(len(obj), 4, 2)
    half_square = np.linalg.norm(moved - uv[:, None], axis=-1).min(axis=1)  # px from the corner to a square's middle
    win = np.clip(np.rint(half_square * 0.3), 2, 12).astype(int)
    out = uv.copy()
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    for w in np.unique(win):
        sel = win == w
        pts = uv[sel].astype(np.float32).reshape(-1, 1, 2)
        out[sel] = cv2.cornerSubPix(grey, pts, (int(w), int(w)), (-1, -1), criteria).reshape(-1, 2)
    return out


# -- printing -------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Page:
    """What to draw the board on: pixels, and millimetres when it is paper (None on a screen)."""

    width_px: int
    height_px: int
    width_mm: float | None = None
    height_mm: float | None = None
    dpi: float | None = None


def parse_page(size: str, dpi: float = 300.0) -> Page:
    """`A4` (any ISO A size, Letter, Tabloid), `297x210mm` or `1920x1080px`; paper turns to fit the board."""
    key = size.strip().upper()
    if key in PAPER_MM:
        w, h = PAPER_MM[key]
    else:
        m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*[xX]\s*(\d+(?:\.\d+)?)\s*(MM|PX)", key)
        if not m:
            raise BoardError(f"--size {size!r}: give a paper (A4, A3, Letter, ...), WxHmm (e.g. 297x210mm) or WxHpx "
                             "(e.g. 1920x1080px, for a screen)")
        w, h = float(m[1]), float(m[2])
        if m[3] == "PX":
            return Page(int(w), int(h))
    if w < h:  # boards are wider than tall: a landscape page
        w, h = h, w
    to_px = dpi / 25.4
    return Page(round(w * to_px), round(h * to_px), w, h, dpi)


def fit_square_mm(spec: BoardSpec, page: Page) -> float:
    """The largest whole-millimetre square for which the board fits the paper inside its margins."""
    if page.width_mm is None or page.height_mm is None:
        raise BoardError("a board on a screen has no millimetres: measure a square on the screen and give "
                         "--square-mm to the calibration")
    sx, sy = spec.squares
    return float(np.floor(min((page.width_mm - 2 * MARGIN_MM) / sx, (page.height_mm - 2 * MARGIN_MM) / sy)))


def page_image(spec: BoardSpec, page: Page) -> np.ndarray:
    """The board centred on the page, its spec written under it so the print says how to calibrate with it."""
    sx, sy = spec.squares
    if page.dpi is not None:  # paper: the squares are the spec's millimetres
        pps = round(spec.square_m * 1000 * page.dpi / 25.4)
        if sx * pps > page.width_px or sy * pps > page.height_px:
            raise BoardError(f"squares of {spec.square_m * 1000:.1f} mm do not fit the page "
                             f"({page.width_mm:.0f}x{page.height_mm:.0f} mm): give a smaller --square-mm")
    else:  # a screen: as big as fits with a margin of half a square
        pps = int(min(page.width_px / (sx + 1), page.height_px / (sy + 1)))
    if pps < 20:
        raise BoardError(f"{page.width_px}x{page.height_px} px is too small for a {sx}x{sy} board (under 20 px a "
                         "square); give a bigger --size or a higher --dpi")
    img = np.full((page.height_px, page.width_px), 255, np.uint8)
    board = board_image(spec, pps)
    y0, x0 = (page.height_px - board.shape[0]) // 2, (page.width_px - board.shape[1]) // 2
    img[y0:y0 + board.shape[0], x0:x0 + board.shape[1]] = board
    text = f"ChArUco {spec.describe()}" + (" - print at 100 %, then measure a square" if page.dpi else "")
    below = page.height_px - (y0 + board.shape[0])
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 1.0, 1)
    scale = min(pps / 120, 0.4 * below / th, 0.9 * page.width_px / tw)
    if scale >= 0.4:  # legible, in the margin under the board (never on it: it would be read as the board)
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        org = ((page.width_px - tw) // 2, page.height_px - below // 2 + th // 2)
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, 96, max(1, round(scale)), cv2.LINE_AA)
    return img


def png_with_dpi(image: np.ndarray, dpi: float | None) -> bytes:
    """PNG bytes; with `dpi`, a pHYs chunk so that printing at 100 % gives the spec's millimetres."""
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise BoardError("could not encode the board as PNG")
    data = buf.tobytes()
    if dpi is None:
        return data
    ppm = round(dpi / 0.0254)
    body = b"pHYs" + struct.pack(">IIB", ppm, ppm, 1)
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    end_ihdr = 8 + 4 + 4 + 13 + 4  # signature, IHDR length, type, data, crc
    return data[:end_ihdr] + chunk + data[end_ihdr:]
