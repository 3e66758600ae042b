"""The camera rig: projection as OpenCV does it, triangulation of points and marker axes, cameras.yaml and its
one-line errors, the ChArUco board, and calibration on the fake rig's board images against its truth."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest

from cameras import Camera, RigError, load_cameras, look_at, save_cameras, triangulate_axis, triangulate_points
from cameras.board import BoardSpec, detect, page_image, parse_page, png_with_dpi
from cameras.calibrate import CalibrationError, calibrate_rig, main
from cameras.camera import load_rms, rotation_error_deg
from cameras.fake import RIG_BOARD, board_poses, board_views, make_rig, write_views

RNG = np.random.default_rng(7)


def actor_points(n: int) -> np.ndarray:
    """Points where an actor's markers are: about the origin, 0.1 to 1.8 m up."""
    return np.column_stack([RNG.uniform(-0.6, 0.6, n), RNG.uniform(0.1, 1.8, n), RNG.uniform(-0.6, 0.6, n)])


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, axis=-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


# -- camera model -----------------------------------------------------------------------------------------------
def test_projection_is_opencvs_and_rays_invert_it():
    cam = make_rig(3)[2]
    pts = actor_points(200)
    ref = cv2.projectPoints(pts, cam.rvec, cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
    uv = cam.project(pts)
    assert np.abs(uv - ref).max() < 1e-9
    assert cam.project(pts.reshape(10, 20, 3)).shape == (10, 20, 2)  # any batch shape
    depth = cam.depth(pts)
    back = cam.centre + cam.rays(uv) * (depth / (cam.rays(uv) @ cam.R[2]))[:, None]
    assert np.abs(back - pts).max() < 1e-7
    assert np.allclose(cam.to_camera(cam.centre), 0, atol=1e-12)
    behind = cam.centre - 1.0 * cam.R[2]
    assert np.isnan(cam.project(behind)).all()


def test_look_at_is_level_and_aims():
    R = look_at((3, 1.9, 1), (0, 0.9, 0))
    assert abs(R[0, 1]) < 1e-12  # the image's x axis is horizontal
    assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) > 0
    assert angle_deg(R[2], np.array([-3, -1.0, -1])) < 1e-9
    assert R[1, 1] < 0  # image down is world down


def test_fake_rig_is_as_designed():
    cams = make_rig()
    c0, c1 = (c.centre for c in cams)
    assert np.allclose(c0, [0, 1.9, 3.0])  # camera 0 on +Z: the world's X is its right
    assert np.allclose(cams[0].R[0], [1, 0, 0])
    assert abs(angle_deg(c0 * [1, 0, 1], c1 * [1, 0, 1]) - 70) < 1e-9
    assert abs(np.linalg.norm(c1 * [1, 0, 1]) - 3.0) < 1e-12
    for c in cams:  # the actor's middle is in the middle of the frame
        assert np.linalg.norm(c.project(np.array([0, 0.9, 0])) - c.K[:2, 2]) < 1e-6
        fov = np.degrees(2 * np.arctan(c.width / 2 / c.K[0, 0]))
        assert 55 < fov < 62


# -- triangulation ------------------------------------------------------------------------------------------------
def test_points_triangulate_exactly_and_stand_noise():
    cams = make_rig(3)
    pts = actor_points(500)
    uv = np.stack([c.project(pts) for c in cams])
    assert np.abs(triangulate_points(cams, uv) - pts).max() < 1e-9
    assert np.abs(triangulate_points(cams[:2], uv[:2]) - pts).max() < 1e-9
    noisy = uv + RNG.normal(0, 0.5, uv.shape)
    err = np.linalg.norm(triangulate_points(cams, noisy) - pts, axis=-1)
    assert err.mean() < 0.004 and np.percentile(err, 95) < 0.008  # half a pixel at 3 m: a few millimetres
    uv[2, :100] = np.nan  # the third camera missed a hundred; two views still give them
    uv[1, :50] = np.nan  # ... and fifty were seen by one camera only
    out = triangulate_points(cams, uv)
    assert np.isnan(out[:50]).all()
    assert np.abs(out[50:] - pts[50:]).max() < 1e-9


def segments(cams: list[Camera], a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Each view sees a different stretch of the marker a -> b (folds, occlusion), as real views do."""
    out = []
    for i, c in enumerate(cams):
        s, e = 0.05 * i, 1 - 0.1 * i
        out.append(np.stack([c.project(a + (b - a) * s), c.project(a + (b - a) * e)], axis=-2))
    return np.stack(out)


def test_marker_axis_from_its_segments():
    cams = make_rig(3)
    a = actor_points(300)
    d = RNG.normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    b = a + 0.3 * d  # a fabric 30 cm long, any direction
    axis = triangulate_axis(cams, segments(cams, a, b))
    assert axis.direction.shape == (300, 3)
    assert angle_deg(axis.direction, d).max() < 1e-5  # oriented as the segments run
    off = np.linalg.norm(np.cross(axis.point - a, d), axis=1)  # distance of the found point from the true axis
    assert off.max() < 1e-7
    assert np.nanmax(axis.residual_deg) < 1e-4
    noisy = segments(cams, a, b) + RNG.normal(0, 0.5, (3, 300, 2, 2))
    well = triangulate_axis(cams, noisy)
    err = angle_deg(well.direction, d)
    good = well.separation_deg > 20  # a marker in an epipolar plane is not determined by any noise level
    assert good.mean() > 0.6
    assert np.median(err[good]) < 1.0 and np.percentile(err[good], 95) < 3.0
    assert np.nanmedian(well.residual_deg) > 0.01  # the noise shows


def test_marker_axis_with_views_missing_and_in_an_epipolar_plane():
    cams = make_rig(3)
    a, b = np.array([0.1, 1.2, 0.0]), np.array([0.3, 1.0, 0.2])
    seg = segments(cams, a, b)
    seg[1] = np.nan
    axis = triangulate_axis(cams, seg)
    assert angle_deg(axis.direction, b - a) < 1e-5
    seg[2] = np.nan
    assert np.isnan(triangulate_axis(cams, seg).direction).all()  # one view: no axis
    # a marker parallel to the two first cameras' baseline lies in one of the pair's epipolar planes
    c0, c1 = cams[0].centre, cams[1].centre
    m = np.array([0.0, 1.0, 0.0])
    along = triangulate_axis(cams[:2], segments(cams[:2], m, m + 0.3 * (c1 - c0) / np.linalg.norm(c1 - c0)))
    across = triangulate_axis(cams[:2], segments(cams[:2], m, m + np.array([0, 0.3, 0])))
    assert along.separation_deg < 0.5 < 20 < across.separation_deg


# -- cameras.yaml -------------------------------------------------------------------------------------------------
def test_cameras_file_round_trip(tmp_path):
    cams = make_rig(3)
    path = tmp_path / "cameras.yaml"
    save_cameras(path, cams, {"cam0": 0.12, "cam1": 0.2, "cam2": 0.3}, header="test rig")
    assert path.read_text().startswith("# test rig\ncameras:")
    back = load_cameras(path, ["cam0", "cam1"])
    assert list(back) == ["cam0", "cam1", "cam2"]
    for c in cams:
        b = back[c.name]
        for key in ("K", "dist", "R", "t"):
            assert np.abs(getattr(b, key) - getattr(c, key)).max() < 1e-9
        assert (b.width, b.height) == (640, 480)
    assert load_rms(path) == {"cam0": 0.12, "cam1": 0.2, "cam2": 0.3}
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file went


GOOD = """cameras:
- name: cam0
  width: 640
  height: 480
  K: [[550, 0, 320], [0, 550, 240], [0, 0, 1]]
  dist: [0, 0, 0, 0, 0]
  R: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
  t: [0, 0, 3]
"""


@pytest.mark.parametrize(("text", "says"), [
    (GOOD.replace("[0, 0, 3]", "[0, 0]"), "cameras.0.t: must be three finite numbers"),
    (GOOD.replace("[0, 0, 0, 0, 0]", "[0, 0, 0, 0]"), "cameras.0.dist: must be five finite numbers"),
    (GOOD.replace("[0, 0, 1]]\n  dist", "[0, 1, 0]]\n  dist"), "K must be"),
    (GOOD.replace("[[1, 0, 0], [0, 1, 0]", "[[1, 0.1, 0], [0, 1, 0]"), "R is not a rotation"),
    (GOOD.replace("[[1, 0, 0], [0, 1, 0], [0, 0, 1]]", "[[1, 0, 0], [0, 1, 0], [0, 0, -1]]"), "R is not a rotation"),
    (GOOD.replace("width: 640", "width: -640"), "cameras.0.width"),
    (GOOD + GOOD.split("\n", 1)[1], "camera names must be unique (cam0 twice)"),
    (GOOD.replace("  t:", "  focal: 3\n  t:"), "cameras.0.focal: Extra inputs"),
    ("cameras: [", "YAML syntax error"),
    ("cameras: []", "cameras: List should have at least 1 item"),
])
def test_bad_cameras_file_says_what_in_one_line(tmp_path, text, says):
    path = tmp_path / "cameras.yaml"
    path.write_text(text)
    with pytest.raises(RigError) as exc:
        load_cameras(path)
    msg = str(exc.value)
    assert msg.startswith(str(path)) and says in msg and "\n" not in msg


def test_missing_or_mismatched_cameras_file(tmp_path):
    with pytest.raises(RigError, match=r"nope.yaml: no such camera file \(make one with python -m cameras.calibrate"):
        load_cameras(tmp_path / "nope.yaml")
    (tmp_path / "c.yaml").write_text(GOOD)
    with pytest.raises(RigError, match=r"c.yaml: no camera 'cam1' \(the file has cam0\)"):
        load_cameras(tmp_path / "c.yaml", ["cam0", "cam1"])
    cam = load_cameras(tmp_path / "c.yaml")["cam0"]
    cam.check_frame(640, 480)
    with pytest.raises(RigError, match=r"camera 'cam0' gives 1280x720 frames but was calibrated at 640x480"):
        cam.check_frame(1280, 720, "/cam0/camera/image")


# -- the board ----------------------------------------------------------------------------------------------------
def test_printed_board_reads_back_at_its_millimetres():
    spec = BoardSpec()
    page = parse_page("A4")
    assert (page.width_px, page.height_px) == (3508, 2480)  # landscape A4 at 300 dpi
    img = page_image(spec, page)
    det = detect(spec, img)
    assert len(det) == (spec.squares[0] - 1) * (spec.squares[1] - 1)
    # 38 mm at 300 dpi: 448.8 px a square, wherever the board sits on the page
    steps = np.diff(det.image_points[: spec.squares[0] - 1, 0])
    assert np.allclose(steps, round(38 * 300 / 25.4), atol=0.05)
    png = png_with_dpi(img, 300)
    at = png.index(b"pHYs")
    assert struct.unpack(">IIB", png[at + 4:at + 13]) == (11811, 11811, 1)
    assert cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE).shape == img.shape


def test_board_command_and_its_errors(tmp_path, capsys):
    out = tmp_path / "board.png"
    assert main(["board", "--out", str(out), "--size", "A3", "--squares", "5x4"]) == 0
    assert "5x4 squares of 69.0 mm" in capsys.readouterr().out  # (297 - 20) / 4, whole millimetres
    assert len(detect(BoardSpec((5, 4), 0.069), cv2.imread(str(out), cv2.IMREAD_GRAYSCALE))) == 12
    for args, says in ((["--size", "B7"], "--size 'B7': give a paper"),
                       (["--size", "A4", "--square-mm", "80"], "do not fit the page"),
                       (["--size", "100x80px"], "too small for a 7x5 board")):
        assert main(["board", "--out", str(out), *args]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and says in err and err.count("\n") == 1


# -- calibration on the fake rig ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def session():
    """The fake rig and a user's calibration session of it: three floor views, eight held, twenty per camera."""
    cams = make_rig()
    poses = board_poses(cams, RIG_BOARD, floor=3, held=8, solo=20, seed=0)
    return cams, board_views(cams, poses, RIG_BOARD, seed=0)


def test_calibration_meets_the_rigs_truth(session):
    cams, views = session
    dets = {c.name: {k: d for k, img in views[c.name].items() if (d := detect(RIG_BOARD, img)) is not None}
            for c in cams}
    assert all(len(d) >= 22 for d in dets.values())
    result = calibrate_rig(RIG_BOARD, dets, {c.name: (c.width, c.height) for c in cams})
    assert result.floor_count >= 2 and result.shared_views >= 8
    for truth, got in zip(cams, result.cameras, strict=True):
        assert got.name == truth.name
        assert result.rms_px[truth.name] <= 0.5
        assert np.linalg.norm(got.centre - truth.centre) <= 0.01
        assert rotation_error_deg(got.R, truth.R) <= 0.5
        assert abs(got.K[0, 0] - truth.K[0, 0]) < 2.0 and np.abs(got.K[:2, 2] - truth.K[:2, 2]).max() < 2.0
    # what the 3-D solver will do with it: a point seen by both cameras lands where it is
    pts = actor_points(100)
    uv = np.stack([c.project(pts) for c in cams])
    assert np.linalg.norm(triangulate_points(result.cameras, uv) - pts, axis=1).max() < 0.02


def test_calibration_refuses_a_session_without_shared_views(session):
    cams, views = session
    dets = {c.name: {k: d for k, img in views[c.name].items() if "solo" in k and (d := detect(RIG_BOARD, img))}
            for c in cams}
    with pytest.raises(CalibrationError, match="the board was never seen by two cameras at once"):
        calibrate_rig(RIG_BOARD, dets, {c.name: (640, 480) for c in cams})


def test_calibration_command_writes_cameras_yaml(session, tmp_path, capsys):
    cams, views = session
    write_views(views, tmp_path)
    out = tmp_path / "cameras.yaml"
    board = ["--squares", "5x4", "--square-mm", "140"]
    assert main(["cameras", "--views", f"cam0={tmp_path / 'cam0'}", f"cam1={tmp_path / 'cam1'}", *board,
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "cam0: board found in" in printed and f"wrote {out}" in printed
    got = load_cameras(out, ["cam0", "cam1"])
    assert np.linalg.norm(got["cam1"].centre - cams[1].centre) <= 0.01
    assert all(0 < r <= 0.5 for r in load_rms(out).values())

    def fails(*args: str) -> str:
        assert main(["cameras", *args]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1, err
        return err

    two = tmp_path / "two"
    two.mkdir()
    for name in sorted(views["cam0"])[:2]:
        cv2.imwrite(str(two / f"{name}.png"), views["cam0"][name])
    cam0, cam1 = f"cam0={tmp_path / 'cam0'}", f"cam1={tmp_path / 'cam1'}"
    assert "cam0: the board was found in 2 frames, at least 6 are needed" in fails(
        "--views", f"cam0={two}", cam1, *board, "--out", str(out))
    assert "reprojection RMS" in fails("--views", cam0, cam1, *board, "--max-rms", "0.01", "--out", str(out))
    assert "no such folder or video" in fails("--views", f"cam0={tmp_path / 'none'}", cam1, "--out", str(out))
    assert "give NAME=FOLDER or NAME=VIDEO" in fails("--views", str(tmp_path / "cam0"), "--out", str(out))
    assert "camera 'cam0' given twice" in fails("--views", cam0, cam0, "--out", str(out))
    (tmp_path / "junk.txt").write_text("not a video")
    assert "not a folder of frames nor a video" in fails("--views", f"cam0={tmp_path / 'junk.txt'}", "--out", str(out))
    assert load_cameras(out, ["cam0", "cam1"])  # a failed run left the good file alone


def test_calibration_help_answers_how_to_film(capsys):
    with pytest.raises(SystemExit):
        main(["cameras", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for words in ("flat on the floor", "same file name in every folder", "--square-mm", "--max-rms", "exit 2"):
        assert words in text, words
