"""Calibration in a user's room (the fake camera's `hard` preset: photographs, marker-coloured things, shop
fabric shades, room light, webcam noise and JPEG): exactly the body's five colours, filters as good as one
H/S/V box can be against the fake camera's truth, a clip through the command line, the one-line error."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from bench.corpus import ClipSpec, build_clip, clip_source, load_corpus, plain_fabrics, plain_source
from body.model import load_body
from nodes.capture.sources import SyntheticSource
from nodes.capture.synthetic import PRESETS
from nodes.segment.calibrate import RECALL_WEIGHT, Blob, Frame, calibrate, find_fabrics, fit_table, main
from nodes.segment.core import ColourTable, load_table, method2, seed_hsv

BODY = load_body("full_body")
COLOURS = ["blue", "green", "pink", "red", "yellow"]
# backgrounds x seeds (the seed draws the shop shades, the distractors and the light)
ROOMS = [("astronaut", 1), ("astronaut", 2), ("astronaut", 6), ("chelsea", 1), ("chelsea", 3), ("chelsea", 6),
         ("coffee", 1), ("coffee", 5), ("coffee", 7), ("motorcycle_left", 2), ("motorcycle_left", 6), ("rocket", 2)]


def room(background: str, seed: int, motion: str = "wave", frames: int = 1, body=BODY,
         truth_at: tuple[int, ...] = (0,), jpeg: int = PRESETS["hard"].jpeg
         ) -> list[tuple[np.ndarray, dict[str, np.ndarray]]]:
    """Frames of the room, those in `truth_at` with their truth: per colour, the fabric pixels (the same pose
    drawn plain, with the seed's flat fabric colours and nothing else, so each colour is found by its value)."""
    realism = PRESETS["hard"].model_copy(update={"background": f"photo:{background}", "jpeg": jpeg})
    cam = SyntheticSource(body, motion, 30, 640, 480, realism, seed)
    plain = plain_source(body, motion, seed)
    return [(cam.read().image, plain_fabrics(plain, i) if i in truth_at else {}) for i in range(frames)]


def corpus_frames(folder: Path, clip: str) -> ClipSpec:
    """A corpus clip's first frame and calibration.png written under `folder/clip/` (its clip one frame long)."""
    spec = next(s for s in load_corpus() if s.name == clip).model_copy(update={"frames": 1})
    build_clip(spec, folder, BODY)
    return spec


def measure(img: np.ndarray, truth: dict[str, np.ndarray], table: ColourTable) -> dict[str, dict[str, float]]:
    """Per colour: recall of its fabric (edges aside), pixels taken off the fabric (a ragged edge aside), F2, and
    the share of the other fabrics it takes."""
    labels = method2(img, table)
    out = {}
    for c, m in truth.items():
        mine = labels == table.colours.index(c) + 1
        core = cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        near = cv2.dilate(m.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
        others = np.logical_or.reduce([t for o, t in truth.items() if o != c])
        tp, off = np.count_nonzero(mine & core), np.count_nonzero(mine & ~near)
        b2 = RECALL_WEIGHT**2  # the fit's own measure: a fabric pixel missed costs more than the room's taken
        out[c] = {"recall": tp / core.sum(), "off": off, "f": (1 + b2) * tp / (b2 * core.sum() + tp + off),
                  "others": np.count_nonzero(mine & others & ~near) / others.sum()}
    return out


def best_box(shots: list[tuple[np.ndarray, dict[str, np.ndarray]]]) -> ColourTable:
    """The same fit given the true fabric pixels: the best one H/S/V box per colour can do in these pictures."""
    frames = []
    for img, truth in shots:
        frame = Frame(*seed_hsv(img), [])
        for c, m in truth.items():
            idx = np.flatnonzero(m)
            frame.blobs.append(Blob(idx, len(idx), (0.0, 0.0), 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, False))
            frame.found[c] = [len(frame.blobs) - 1]
        frames.append(frame)
    return fit_table(frames, COLOURS)


def check_filters(shots: list[tuple[np.ndarray, dict[str, np.ndarray]]], table: ColourTable,
                  slack: float = 0.1) -> None:
    """Each filter about as good as the best box (a shop shade shared by a cushion or a sofa caps what any box can
    do: measured against the best one), none taking another fabric's colour, and most fabric found."""
    best_table = best_box(shots)
    got = [measure(img, truth, table) for img, truth in shots]
    best = [measure(img, truth, best_table) for img, truth in shots]
    for c in COLOURS:
        f, best_f = np.mean([g[c]["f"] for g in got]), np.mean([b[c]["f"] for b in best])
        assert f >= best_f - slack, (c, got, best)
        assert min(g[c]["recall"] for g in got) >= 0.4, (c, got)
        assert max(g[c]["others"] for g in got) < 0.02, (c, got)
    assert np.mean([g[c]["recall"] for g in got for c in COLOURS]) >= 0.8, got


@pytest.mark.parametrize(("background", "seed"), ROOMS)
def test_one_frame_of_the_actor_in_a_room_gives_exactly_the_five_colours(background, seed):
    shot = room(background, seed)
    table = calibrate(shot[0][0])
    assert sorted(table.colours) == COLOURS  # all five, named as the body model names them, nothing else
    check_filters(shot, table)


def test_a_fabric_merged_with_a_thing_of_its_colour_is_left_out_and_its_twin_gives_the_colour(tmp_path, capsys):
    """The corpus's walk_coffee_shop calibration frame (no JPEG: the corpus's video codec compresses the clip, not
    this frame): the left shin's pink fabric stands in front of a pink sofa and is one blob with it, the right
    thigh's is clean. Pink comes from the thigh, the sofa is no fabric, and the filter still takes the shin."""
    [shot] = room("coffee", 36, "still", jpeg=0)
    img, truth = shot
    analysed, colours = find_fabrics(img)
    assert analysed[0].hidden == ["shin_left"]
    assert len(analysed[0].found["pink"]) == 1 and all(len(analysed[0].found[c]) == 2 for c in ("red", "blue",
                                                                                                 "yellow"))
    table = fit_table(analysed, colours)
    assert sorted(table.colours) == COLOURS
    check_filters([shot], table)
    pink = measure(img, truth, table)["pink"]
    assert pink["recall"] >= 0.95 and pink["off"] < 300, pink  # both legs' pink, not the sofa's (~50000 px)
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), img)
    assert main([str(frame)]) == 0
    assert "the shin left fabric is merged with a pink thing of the room: pink learnt from the thigh right alone" \
        in capsys.readouterr().out


def test_a_clip_of_the_actor_walking_through_the_command_line(tmp_path, capsys):
    """A video (MJPG) of a walk (real motion capture) through the room, its things still and moving: the colours
    come from the frames that agree, the filters from all their fabric pixels, the table from one write."""
    clip = room("rocket", 3, "mocap:walk@30", frames=20, truth_at=(0, 10, 19))
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    for img, _ in clip:
        writer.write(img)
    writer.release()
    out = tmp_path / "cal.yaml"
    assert main([str(path), "--frames", "20", "--analyse", "4", "--out", str(out)]) == 0
    assert "found 5 fabric colours (from 20 frames)" in capsys.readouterr().out
    table = load_table(str(out))
    assert sorted(table.colours) == COLOURS
    check_filters([clip[0], clip[10], clip[19]], table)
    assert not list(tmp_path.glob("*.tmp"))


def test_a_missing_fabric_is_named_in_one_line_and_nothing_is_written(tmp_path, capsys):
    members = {n: m.model_copy(update={"colour": None}) if m.colour == "pink" else m for n, m in BODY.members.items()}
    [(img, _)] = room("chelsea", 1, body=BODY.model_copy(update={"members": members}))
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), img)
    out = tmp_path / "cal.yaml"
    out.write_text("old: table\n")
    assert main([str(frame), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "no pink (shin left, thigh right) fabric found" in err and "calibrate clip.avi" in err
    assert yaml.safe_load(out.read_text()) == {"old": "table"}  # the old table stays whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.yaml", "frame.png"]
    assert main([str(tmp_path / "nosuch.png")]) == 2
    assert "nosuch.png" in capsys.readouterr().err
    clip = tmp_path / "clip.avi"  # from a clip, the line asks for more of its frames, not for a clip
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    for _ in range(3):
        writer.write(img)
    writer.release()
    assert main([str(clip), "--analyse", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "no pink (shin left, thigh right) fabric found" in err
    assert "search more of its frames than 3 (--analyse 6)" in err and "calibrate clip.avi" not in err
    assert yaml.safe_load(out.read_text()) == {"old": "table"}


def test_a_clip_whose_fabric_shows_in_few_frames_is_searched_again_in_twice_as_many(tmp_path, capsys):
    """A clip of 60 frames whose pink fabrics are hidden in the 6 frames searched by default (0, 12, 24, 35, 47,
    59) and show in the others: the command searches 12 and finds them; asked for 6, it says to ask for 12."""
    members = {n: m.model_copy(update={"colour": None}) if m.colour == "pink" else m for n, m in BODY.members.items()}
    realism = PRESETS["hard"].model_copy(update={"background": "photo:chelsea"})
    cams = [SyntheticSource(b, "wave", 30, 640, 480, realism, 1)
            for b in (BODY, BODY.model_copy(update={"members": members}))]
    clip = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    for i in range(60):
        images = [cam.read().image for cam in cams]
        writer.write(images[i in (0, 12, 24, 35, 47, 59)])
    writer.release()
    out = tmp_path / "cal.yaml"
    assert main([str(clip), "--analyse", "6", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no pink (shin left, thigh right) fabric found" in err and "than 6 (--analyse 12)" in err
    assert not out.exists()
    assert main([str(clip), "--out", str(out)]) == 0
    assert "searching 12" in capsys.readouterr().err
    assert sorted(load_table(str(out)).colours) == COLOURS


def test_frame_0_of_a_run_with_a_fabric_out_of_view_gives_the_colour_from_its_twin(tmp_path, capsys):
    """The corpus's run_rocket frame 0 (what a user calibrates from: the clip's first frame): the left shin runs
    behind the right leg, so one pink fabric of two is in view. The rest of the body is whole, so pink comes from
    the thigh alone, with a warning (the old calibrator refused: no pink found)."""
    spec = next(s for s in load_corpus() if s.name == "run_rocket")
    img = clip_source(spec, BODY).read().image
    analysed, colours = find_fabrics(img)
    assert len(analysed[0].unseen) == 1 and not analysed[0].hidden
    assert len(analysed[0].found["pink"]) == 1 and all(len(analysed[0].found[c]) == 2 for c in ("red", "blue",
                                                                                                 "yellow"))
    table = fit_table(analysed, colours)
    assert sorted(table.colours) == COLOURS
    check_filters([(img, plain_fabrics(plain_source(BODY, spec.motion, spec.seed), 0))], table)
    frame = tmp_path / "frame0.png"
    cv2.imwrite(str(frame), img)
    assert main([str(frame)]) == 0
    assert "one pink fabric is out of view: pink learnt from the other alone" in capsys.readouterr().out


def test_a_body_in_view_with_a_colour_missing_is_not_taken_for_fabrics_laid_out(tmp_path, capsys):
    """The corpus's crawl_astronaut frame 0: the actor crouches small behind an orange suit, a red ball, a blue
    sign; a blue fabric is lost, the rest of the body is found. The old calibrator then took the room's things
    for one fabric of each colour (as if laid out on a table: every filter on the room, none on the body); a
    body in view, the missing colour is named instead, and nothing is written."""
    spec = next(s for s in load_corpus() if s.name == "crawl_astronaut")
    frame = tmp_path / "frame0.png"
    cv2.imwrite(str(frame), clip_source(spec, BODY).read().image)
    out = tmp_path / "cal.yaml"
    assert main([str(frame), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "blue (forearm left, upper arm right)" in err
    assert not out.exists()


@pytest.mark.parametrize("name", ["dance_b_rocket", "dance_b_shop"])
def test_a_torso_an_arm_lies_across_is_found_as_one_from_its_two_pieces(name):
    """The corpus's dance_b frame 0: the right upper arm lies across the chest and cuts the green torso in two.
    Each piece alone is too small a torso for the arms' fabrics (the blue one seemed twice too big) and the old
    calibrator refused (no blue found); the two pieces taken as one torso give every colour, good filters."""
    spec = next(s for s in load_corpus() if s.name == name)
    img = clip_source(spec, BODY).read().image
    analysed, colours = find_fabrics(img)
    torso = analysed[0].blobs[analysed[0].found["green"][0]]
    assert len(torso.joins) == 2  # made of two pieces
    assert sorted(c for c, ids in analysed[0].found.items() if ids) == COLOURS
    check_filters([(img, plain_fabrics(plain_source(BODY, spec.motion, spec.seed), 0))], fit_table(analysed, colours))


@pytest.mark.parametrize("clip, colour, image", [("walk_cat", None, "calibration.png"),
                                                 ("spinkick_cat", "red", "calibration.png"),
                                                 ("spin_coffee_shop", "red", "calibration.png"),
                                                 ("punch_garage", "red", "frame0.png")])
def test_calibration_names_the_fabrics_not_a_thing_of_their_colour(tmp_path, clip, colour, image):
    """`make bench-accuracy`'s calibration table, on corpus clips' frames: what the tool took for each colour is
    that colour's fabrics (the pose drawn plain gives where they are), one torso and both fabrics of every other
    colour. On spinkick_cat a poster's red stripes, on spin_coffee_shop a saucer's rim, were taken for the red
    fabrics, thin as no fabric is (`_narrow_pen`): red was lost for the whole clip; on punch_garage's first frame
    an orange-brown box, no shade a shop sells as red (`NAME_HUE`)."""
    from bench.accuracy import NAMED_RIGHT, named

    spec = corpus_frames(tmp_path, clip)
    got = named(spec, tmp_path, BODY, image)
    assert not isinstance(got, str) and sorted(got) == COLOURS
    counts = {c: n for c, (n, _share, _cover) in got.items()}
    if image == "calibration.png":  # the actor standing, every fabric wholly in view
        assert counts == {"blue": 2, "green": 1, "pink": 2, "red": 2, "yellow": 2}
        assert all(cover >= 0.9 for _n, _share, cover in got.values()), got
    else:  # a take's first frame: a fabric merged with a thing of its colour is left out, its twin names it
        assert counts["green"] == 1 and all(n >= 1 for n in counts.values()), got
    assert all(share >= NAMED_RIGHT for _n, share, _cover in got.values()), got
    if colour:
        assert got[colour][1] >= 0.85, got


@pytest.mark.parametrize("clip, line", [("dance_a_coffee", "no red (upper arm left, forearm right) fabric found"),
                                        ("getup_up_coffee", "no green (torso) fabric with")])
def test_a_first_frame_whose_fabric_is_lost_in_a_thing_of_its_colour_says_so_rather_than_name_the_thing(
        tmp_path, clip, line):
    """dance_a_coffee's first frame: the left upper arm's red fabric lies over a red saucer (one blob with it), the
    right forearm's is hidden; the tool had named the wooden table red (hue 21-26: 44 000 px of the frame).
    getup_up_coffee's: the actor rises from the floor, its torso small behind its arms; a yellow cushion had been
    taken for the green torso (a body costing 19, its table 83 deg off on the clip). Now the line says which
    fabric is not found, and what to do."""
    from bench.accuracy import named

    spec = corpus_frames(tmp_path, clip)
    got = named(spec, tmp_path, BODY, "frame0.png")
    assert isinstance(got, str) and got.startswith(line), got


@pytest.mark.parametrize("clip, warned", [("dance_a_coffee", "blue"), ("walk_cat", None)])
def test_a_fabric_found_merged_with_a_thing_of_its_colour_is_warned_of(tmp_path, capsys, clip, warned):
    """dance_a_coffee's calibration.png: the right upper arm's blue fabric is one blob with a blue thing behind
    it, twice as long as the fabric; taken whole, its filter learns the thing's colour too. The command line
    says so (the table is still written: the fabric is in it); on walk_cat nothing is."""
    corpus_frames(tmp_path, clip)
    assert main([str(tmp_path / clip / "calibration.png"), "--out", str(tmp_path / "cal.yaml")]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if "times as long as" in line]
    assert (tmp_path / "cal.yaml").exists()
    if warned:
        assert len(lines) == 1 and lines[0].startswith(f"warning: a {warned} fabric found is 2.0 times"), lines
    else:
        assert not lines
