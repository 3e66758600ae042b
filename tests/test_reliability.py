"""Bad input through the real launcher: one clear line, exit code 2, nothing half-written."""

import json

import cv2
import numpy as np
import pytest

from launch.plan import plan
from launch.spec import parse
from tests.conftest import launch, write

pytestmark = pytest.mark.slow


def one_error_line(r) -> str:
    """The one line that names the problem: exactly one line of the run's output says `error:`."""
    text = r.stdout + r.stderr
    assert "Traceback" not in text, text[-3000:]
    errors = [line for line in text.splitlines() if "error:" in line]
    assert len(errors) == 1, text[-3000:]
    return errors[0]


def test_malformed_messages_are_counted_skipped_and_the_graph_goes_on(tmp_path):
    f = write(tmp_path / "g.yaml", f"""
        launch:
          - node: {{name: ticker, module: tests.nodes.ticker, params: {{count: 50, garbage_every: 5}}}}
          - node: {{name: relay, module: tests.nodes.relay}}
          - node: {{name: sink, module: tests.nodes.sink, params: {{result: {tmp_path}/r.json}}}}
    """)
    r = launch(str(f))
    assert r.returncode == 0, r.stdout[-2000:]
    assert json.loads((tmp_path / "r.json").read_text())["seqs"] == list(range(50))
    assert "rejected 10 malformed message(s)" in r.stdout
    relay_row = next(line for line in r.stdout.splitlines() if line.startswith("relay "))
    assert relay_row.split()[4] == "10"  # the 'rej' column of the summary


@pytest.mark.parametrize(
    "args, expected",
    [
        (["source:=/nonexistent/clip.mp4"], "no such file or folder"),
        (["source:={empty}"], "the folder has no images"),
        (["source:={mixed}"], "is not an image"),
        (["source:={corrupt}"], "not a video OpenCV can read"),
        (["filters:={badtable}"], "outside 0-360"),
        (["body:={cycle}"], "cycle"),
        (["fames:=3"], "unknown argument 'fames'"),
        (["source:=37"], "no such camera"),  # a device index no machine here has
    ],
)
def test_bad_inputs_exit_2_with_one_line(tmp_path, args, expected):
    (tmp_path / "empty").mkdir()
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    cv2.imwrite(str(mixed / "a.png"), np.zeros((8, 8, 3), np.uint8))
    (mixed / "b.doc").write_text("x")
    (tmp_path / "corrupt.mp4").write_bytes(b"\x00\x01garbage" * 100)
    (tmp_path / "bad.yaml").write_text("filters:\n  - {colour: red, draw: 9, h: [0, 400]}\n")
    (tmp_path / "cycle.yaml").write_text("name: c\nposition: [0, 0]\nmembers:\n  torso: {length: 1}\n"
                                         "  a: {father: b, length: 1}\n  b: {father: a, length: 1}\n")
    paths = {"empty": tmp_path / "empty", "mixed": mixed, "corrupt": tmp_path / "corrupt.mp4",
             "badtable": tmp_path / "bad.yaml", "cycle": tmp_path / "cycle.yaml"}
    out = tmp_path / "out"
    r = launch("full_body.yaml", f"out:={out}", "frames:=5", *[a.format(**paths) for a in args], timeout=120)
    assert r.returncode == 2
    assert expected in one_error_line(r)
    assert not (out / "motion.csv").exists() or (out / "motion.csv").read_text().count("\n") <= 1


def test_frame_size_change_mid_stream_stops_cleanly(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(8):
        size = (480, 640) if i < 5 else (240, 320)
        cv2.imwrite(str(folder / f"f{i:02d}.png"), np.full((*size, 3), 90, np.uint8))
    out = tmp_path / "out"
    r = launch("full_body.yaml", f"source:={folder}", f"out:={out}", "render:=false", timeout=120)
    assert r.returncode == 2
    assert "frame 5 is 320x240, earlier frames were 640x480" in one_error_line(r)
    rows = (out / "motion.csv").read_text().splitlines()
    assert len(rows) == 6  # header + the five good frames, complete and readable
    assert (out / "summary.json").is_file()


def test_endpoints_stay_on_this_host(tmp_path):
    for transport in ("ipc", "tcp"):
        f = write(tmp_path / f"{transport}.yaml", f"""
            network: {{transport: {transport}}}
            launch:
              - node: {{name: t, module: tests.nodes.ticker}}
              - node: {{name: s, module: tests.nodes.sink, params: {{result: /tmp/x.json, topic: /test/frames}}}}
        """)
        p = plan(parse(f), tmp_path)
        for n in p.nodes:
            for o in n.outputs.values():
                for ep in o["endpoints"].values():
                    assert ep.startswith(f"ipc://{tmp_path}") or ep.startswith("tcp://127.0.0.1:"), ep
