"""The fake camera's room (`hard` preset): deterministic, and hard the way a user's room is: real photos,
marker-coloured things, shop fabric shades that leave the seed filters, JPEG; members drawn in depth order."""

import math

import cv2
import numpy as np
import pytest

from body.model import load_body
from nodes.capture import scene
from nodes.capture.motions import Motion, Pose
from nodes.capture.sources import SyntheticSource
from nodes.capture.synthetic import FABRIC_BGR, MARKER_SPAN, PRESETS, ActorRenderer, Realism, _quad
from nodes.segment.core import label_counts, load_table, method2, seed_hsv

BODY = load_body("full_body")
SEED_TABLE = load_table("seed")
needs_photos = pytest.mark.skipif(not scene.photos(), reason="scikit-image's photos are not installed "
                                  "(pip install --no-deps -r requirements-data.txt)")


def frames(realism: Realism, seed: int, n: int, motion: str = "wave") -> list[np.ndarray]:
    src = SyntheticSource(BODY, motion, 30, 640, 480, realism, seed)
    return [src.read().image for _ in range(n)]


@needs_photos
def test_hard_preset_is_a_room_and_is_deterministic_per_seed_and_seeds_differ():
    room = PRESETS["hard"]
    assert room.fabrics == "shop" and room.distractors and room.moving and room.light and room.motion_blur
    assert room.sensor_noise and room.jpeg and room.background.startswith("photo:")
    a, b = frames(room, 4, 4), frames(room, 4, 4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[3], frames(room, 5, 4)[3])
    assert not np.array_equal(a[2], a[3])


def test_new_knobs_are_off_by_default():
    r = Realism()
    assert (r.fabrics, r.folds, r.distractors, r.moving, r.light, r.motion_blur, r.sensor_noise, r.jpeg) == \
        ("seed", 0, 0, 0, 0, 0, 0, 0)


@needs_photos
def test_photo_backgrounds_load_and_a_wrong_name_lists_the_choices():
    names = scene.photos()
    assert {"astronaut", "chelsea", "coffee", "hubble_deep_field"} <= set(names)
    for name in names:
        img = scene.photo_background(name, 320, 240, 1)
        assert img.shape == (240, 320, 3) and img.dtype == np.uint8 and img.std() > 5, name
    a, b = scene.photo_background("chelsea", 320, 240, 1), scene.photo_background("chelsea", 320, 240, 2)
    assert np.array_equal(a, scene.photo_background("chelsea", 320, 240, 1)) and not np.array_equal(a, b)
    assert ActorRenderer(BODY, 320, 240, Realism(background="photo:any"), 3).background.std() > 5
    with pytest.raises(ValueError, match=r"photo:nope: no such photo; choices: any, .*chelsea"):
        ActorRenderer(BODY, 320, 240, Realism(background="photo:nope"), 0)


def _inside(colour: str, bgr: tuple[int, int, int], gain: float = 1.0) -> bool:
    px = np.clip(np.array([[bgr]], np.float32) * gain, 0, 255).astype(np.uint8)
    h, s, v = (int(x[0, 0]) for x in seed_hsv(px))
    return next(f for f in SEED_TABLE.filters if f.colour == colour).matches(h, s, v)


def test_shop_shades_are_not_fitted_to_the_seed_filters():
    inside = {c: [_inside(c, bgr) for bgr in shades.values()] for c, shades in scene.SHOP_SHADES.items()}
    assert any(any(v) for v in inside.values()) and any(not all(v) for v in inside.values())
    # red and blue: some shades a shop sells fall inside their seed filter, some outside
    for colour in ("red", "blue"):
        assert any(inside[colour]) and not all(inside[colour]), (colour, inside[colour])
    assert not any(inside["pink"])  # shops' pinks are brighter than the seed's V <= 200
    assert any(_inside("pink", bgr, 0.7) for bgr in scene.SHOP_SHADES["pink"].values())  # ...until the room dims them
    r = ActorRenderer(BODY, 320, 240, Realism(fabrics="shop"), 7)
    assert all(r.fabric_bgr[c] == scene.SHOP_SHADES[c][r.fabric_names[c]] for c in FABRIC_BGR)


def test_marker_coloured_things_fall_in_the_labels_of_an_empty_room():
    pose = Motion("wave", BODY).pose(0.5)
    empty = ActorRenderer(BODY, 640, 480, Realism(), 2).draw(pose, 0, actor=False)[0]
    assert sum(label_counts(method2(empty, SEED_TABLE), SEED_TABLE).values()) == 0
    r = ActorRenderer(BODY, 640, 480, Realism(distractors=8, moving=3), 2)
    counts = label_counts(method2(r.draw(pose, 10, actor=False)[0], SEED_TABLE), SEED_TABLE)
    assert sum(n >= 150 for n in counts.values()) >= 3, counts  # several filters take things that are no fabric
    assert sorted(r.still_things) == sorted(scene.STILL_KINDS) and [m.kind for m in r.movers] == \
        ["passer-by", "ball", "swinging lamp"]
    moved = [r.draw(pose, i, actor=False)[0] for i in (10, 20)]
    assert not np.array_equal(*moved)  # the movers move


def test_jpeg_and_sensor_noise_change_pixels_a_little():
    pose = Motion("wave", BODY).pose(0.5)
    clean = ActorRenderer(BODY, 320, 240, Realism(), 0).draw(pose, 3)[0]
    for knobs in ({"jpeg": 60}, {"sensor_noise": 3.0}, {"light": 0.5}):
        img = ActorRenderer(BODY, 320, 240, Realism(**knobs), 0).draw(pose, 3)[0]
        diff = np.abs(img.astype(int) - clean).mean()
        assert 0.2 < diff < 25, (knobs, diff)


def test_motion_blur_needs_the_previous_frame_and_smears_a_fast_forearm():
    motion = Motion("wave", BODY)
    sharp, blurred = (ActorRenderer(BODY, 640, 480, Realism(motion_blur=b), 0) for b in (0.0, 1.0))
    poses = [motion.pose(i / 30) for i in range(40)]
    drawn = [(sharp.draw(p, i)[0], blurred.draw(p, i)[0]) for i, p in enumerate(poses)]
    assert np.array_equal(*drawn[0])  # no previous frame: sharp
    ends = [sharp.segments(p, 0)["forearm_left"].end for p in poses]
    i = max(range(1, 40), key=lambda k: math.dist(ends[k], ends[k - 1]))  # the fastest frame
    changed = np.abs(drawn[i][0].astype(int) - drawn[i][1]).max(axis=2) > 20
    ys, xs = np.nonzero(changed)
    fa = sharp.segments(poses[i], i)["forearm_left"]
    near = np.hypot(xs - (fa.joint[0] + fa.end[0]) / 2, ys - (fa.joint[1] + fa.end[1]) / 2) < fa.length
    assert changed.sum() > 100 and near.mean() > 0.5, (changed.sum(), near.mean())  # smeared where it waves
    assert np.array_equal(sharp.draw(poses[i], i)[0], blurred.draw(poses[i], i)[0])  # out of order: sharp again


def _crossed() -> tuple[Pose, tuple[int, int]]:
    """Arms crossed over the torso, and a pixel where the left forearm's fabric lies over the torso's."""
    pose = Motion("cross_arms", BODY).pose(1 / 0.3 / 2)  # fully crossed
    r = ActorRenderer(BODY, 640, 480, Realism(), 0)
    segs = r.segments(pose, 0)
    torso = _quad(segs["torso"], *MARKER_SPAN, BODY.members["torso"].width * 0.92 * 0.8).astype(np.float32)
    fa = segs["forearm_left"]
    for t in np.linspace(0.3, 0.7, 21):
        p = (fa.joint[0] + t * (fa.end[0] - fa.joint[0]), fa.joint[1] + t * (fa.end[1] - fa.joint[1]))
        if cv2.pointPolygonTest(torso, p, False) > 0:
            return pose, (round(p[0]), round(p[1]))
    raise AssertionError("the crossed forearm never lies over the torso")


def test_depth_decides_which_member_covers_the_other():
    pose, (x, y) = _crossed()
    r = ActorRenderer(BODY, 640, 480, Realism(), 0)
    default = r.draw(pose, 0)[0]
    assert tuple(default[y, x]) == FABRIC_BGR["blue"]  # the fixed order puts the forearms in front
    near = {n: 3.0 for n in BODY.members} | {"forearm_left": 2.6}
    far = {n: 3.0 for n in BODY.members} | {"forearm_left": 3.4, "torso": 3.1}
    pose.depth = near
    assert tuple(r.draw(pose, 0)[0][y, x]) == FABRIC_BGR["blue"]
    pose.depth = far
    assert tuple(r.draw(pose, 0)[0][y, x]) == FABRIC_BGR["green"]  # behind the torso: hidden


def test_width_factor_thins_the_drawn_member():
    pose = Motion("wave", BODY).pose(0.0)
    r = ActorRenderer(BODY, 640, 480, Realism(), 0)

    def green() -> int:
        return label_counts(method2(r.draw(pose, 0)[0], SEED_TABLE), SEED_TABLE)["green"]

    full = green()
    pose.width_factor = {"torso": 0.5}
    assert math.isclose(green() / full, 0.5, abs_tol=0.06)


def test_room_light_redone_only_where_drawn_is_the_whole_frame_exactly():
    """The room light and lens blur are precomputed for the background and redone per frame only around
    what was drawn: that must give the very pixels of doing the whole frame."""
    r = ActorRenderer(BODY, 640, 480, Realism(light=0.5, blur=0.7, moving=3, distractors=2, motion_blur=0.8,
                                              occlusion=0.5, ragged=2, fabrics="shop", folds=0.5, sensor_noise=2), 3)
    camera, light = r._camera, r._light
    differing = []

    def both(img, frame, rng, dirty):
        state = light.ae, light.ae_frame
        out = camera(img, frame, np.random.default_rng(0), dirty)
        light.ae, light.ae_frame = state
        if not np.array_equal(out, camera(img, frame, np.random.default_rng(0), [(0, 0, 640, 480)])):
            differing.append(frame)
        return out

    r._camera = both
    motion = Motion("jumping_jack", BODY)
    for i in range(0, 60):
        r.draw(motion.pose(i / 30), i)
    assert not differing
