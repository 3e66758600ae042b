"""3-D rotations on the rig (body.rig), the 3-D motion.bvh read back, and the character in 3-D (real OpenGL
through EGL): over the fake rig's projected truth in every camera's view, turning with the actor, and the
3-D skeleton projected back into each camera."""

from __future__ import annotations

import math

import numpy as np
import pytest

from body.accuracy import angle_deg
from body.bvh import BvhWriter, read_bvh
from body.model import load_body
from body.rig import Rig, Take3d
from cameras.fake import make_rig
from nodes.capture.sources import SyntheticSource
from nodes.capture.synthetic import PRESETS
from nodes.render.view3d import Pose3d, Renderer3d, draw_skeleton3d, orbit_camera, pinhole

BODY = load_body("full_body")
RIG = make_rig(2)
# member -> (rig joint at its joint, where its free end is: "end" = that joint's End Site, else the joint named)
ENDS = {
    "members": {m: (m, "end") for m in ("head", "forearm_left", "forearm_right", "shin_left", "shin_right")}
    | {"torso": ("torso", "head"), "upper_arm_left": ("upper_arm_left", "forearm_left"),
       "upper_arm_right": ("upper_arm_right", "forearm_right"), "thigh_left": ("thigh_left", "shin_left"),
       "thigh_right": ("thigh_right", "shin_right")},
    "mixamo": {"torso": ("Hips", "Neck"), "head": ("Head", "end"), "upper_arm_left": ("LeftArm", "LeftForeArm"),
               "forearm_left": ("LeftForeArm", "LeftHand"), "upper_arm_right": ("RightArm", "RightForeArm"),
               "forearm_right": ("RightForeArm", "RightHand"), "thigh_left": ("LeftUpLeg", "LeftLeg"),
               "shin_left": ("LeftLeg", "LeftFoot"), "thigh_right": ("RightUpLeg", "RightLeg"),
               "shin_right": ("RightLeg", "RightFoot")},
}


def member_directions(names: list[str], pos: np.ndarray, ends: np.ndarray, naming: str) -> dict[str, np.ndarray]:
    out = {}
    for member, (joint, end) in ENDS[naming].items():
        a = pos[names.index(joint)]
        b = ends[names.index(joint)] if end == "end" else pos[names.index(end)]
        out[member] = (b - a) / np.linalg.norm(b - a)
    return out


@pytest.fixture(scope="module")
def spin():
    """The fake rig's truth for a spin (the actor turns a full circle twice): every member's joint and end."""
    src = SyntheticSource(BODY, "mocap:spin", 30.0, 640, 480, PRESETS["plain"], 0, view=RIG[0])
    return [src.read().world for _ in range(60)]


def truth_pose(world: dict, take: Take3d) -> Pose3d:
    dirs = {m: np.subtract(e, j) / np.linalg.norm(np.subtract(e, j)) for m, (j, e) in world.items()}
    root, rot = take.frame(world["torso"][0], dirs, {m: j for m, (j, _) in world.items()})
    return Pose3d(root, rot, set(dirs))


@pytest.mark.parametrize("naming", ["members", "mixamo"])
def test_3d_rotations_written_to_bvh_read_back_as_the_directions(tmp_path, naming):
    """Any directions (random, all three axes) through Rig.world_3d -> local rotations -> motion.bvh's three
    Euler channels -> forward kinematics of the file as read back: the same directions, the hips in place."""
    rig = Rig.build(BODY, naming, 1.75)
    rng = np.random.default_rng(7)
    frames = [{m: (v := rng.normal(size=3)) / np.linalg.norm(v) for m in BODY.members} for _ in range(25)]
    roots = rng.normal(size=(25, 3))
    w = BvhWriter(tmp_path / "m.bvh", BODY, 1 / 30, 0.0, rig)
    take = Take3d(rig)
    for dirs, root in zip(frames, roots, strict=True):
        r, world = take.frame(root, dirs)
        w.write_pose(r, rig.local_rotations(world))
    w.close()
    bvh = read_bvh(tmp_path / "m.bvh")
    names = [j.name for j in bvh.joints]
    assert names == [j.name for j in rig.joints] and bvh.motion.shape == (25, 3 + 3 * len(names))
    assert np.abs(bvh.motion[:, 4:6]).max() > 10  # X and Y channels turn: real 3-D rotations
    worst = 0.0
    for f, dirs in enumerate(frames):
        pos, ends = bvh.positions(f)
        got = member_directions(names, pos, ends, naming)
        worst = max(worst, *(angle_deg(got[m], dirs[m]) for m in BODY.members))
        assert pos[0] == pytest.approx(roots[f], abs=1e-5)
    assert worst < 0.01, worst


def test_2d_rotations_stay_about_z(tmp_path):
    """The 2-D path is the same code: a 2-D BVH's X and Y channels are exactly 0."""
    rig = Rig.build(BODY, "mixamo", 1.75)
    w = BvhWriter(tmp_path / "m.bvh", BODY, 1 / 30, 480, rig)
    for k in range(5):
        w.write((320.0 + k, 272.0), {"torso": 10.0 * k, "upper_arm_left": -120 + 40 * k, "thigh_right": 150.0})
    w.close()
    motion = read_bvh(tmp_path / "m.bvh").motion
    assert not motion[:, 7::3].any() and not motion[:, 8::3].any() and np.abs(motion[:, 6::3]).max() > 100


def test_the_root_turns_with_the_actor(spin):
    """The torso's twist (which a direction cannot give) from the shoulders and hips: the rig's left-right axis
    follows the truth's (right shoulder -> left shoulder) through a full turn within a few degrees."""
    take = Take3d(Rig.build(BODY, "members", 1.75))
    azimuths, errors = [], []
    for world in spin:
        pose = truth_pose(world, take)
        across = pose.world["torso"] @ np.array([1.0, 0.0, 0.0])
        up = pose.world["torso"] @ np.array([0.0, 1.0, 0.0])
        true = np.subtract(world["upper_arm_left"][0], world["upper_arm_right"][0])
        true -= up * np.dot(true, up)
        errors.append(angle_deg(across, true))
        azimuths.append(math.degrees(math.atan2(-true[2], true[0])))
    turned = np.degrees(np.abs(np.diff(np.unwrap(np.radians(azimuths)))).sum())
    assert turned > 300, turned  # the clip turns the actor most of a circle in 2 s
    assert max(errors) < 8.0, max(errors)


def _segment_points(camera, world: dict, members, lo=0.25, hi=0.85, n=8) -> list[tuple[float, float]]:
    pts = []
    for m in members:
        j, e = (np.asarray(p) for p in world[m])
        for f in np.linspace(lo, hi, n):
            pts.append(tuple(camera.project(j + f * (e - j))))
    return pts


def _near(points_uv: np.ndarray, camera, world: dict, px: float) -> np.ndarray:
    """Whether each pixel lies within `px` of a projected member (its centre line, joint to end)."""
    near = np.zeros(len(points_uv), bool)
    for j, e in world.values():
        a, b = camera.project(np.asarray(j)), camera.project(np.asarray(e))
        v = b - a
        t = np.clip(((points_uv - a) @ v) / max(v @ v, 1e-9), 0, 1)
        near |= np.linalg.norm(points_uv - a - t[:, None] * v, axis=1) <= px
    return near


@pytest.fixture(scope="module")
def renderer():
    r = Renderer3d(BODY)
    yield r
    r.release()


def silhouette(renderer: Renderer3d, pose: Pose3d) -> np.ndarray:
    """The character's pixels: where the render differs from the same view with every member hidden."""
    image = renderer.render_3d(pose)
    empty = renderer.render_3d(Pose3d(pose.root, pose.world, set()))
    return np.abs(image.astype(int) - empty.astype(int)).sum(axis=2) > 30


@pytest.mark.parametrize("frame", [10, 40])
def test_the_character_in_each_cameras_view_lies_on_the_projected_truth(renderer, spin, frame):
    """Rendered from camera 0's view (the default) and from camera 1's, 70 deg apart, with the actor turned
    differently at two moments: in both views the character covers the projected true members, and little of
    it is away from them (a 2-D character, or one turned wrongly in depth, cannot fit both views)."""
    take = Take3d(renderer.rig)
    for world in spin[:frame + 1]:
        pose = truth_pose(world, take)
    world = spin[frame]
    limbs = [m for m in BODY.members if m != "head"]
    for cam in RIG:
        view = pinhole(cam, 640, 480)
        renderer.view(view)
        mask = silhouette(renderer, pose)
        pts = np.array(_segment_points(view, world, limbs))
        inside = mask[np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)]
        assert inside.mean() >= 0.95, (cam.name, inside.mean())
        ys, xs = np.nonzero(mask)
        assert len(xs) > 3000
        near = _near(np.stack([xs, ys], axis=1).astype(float), view, world, px=22.0)
        assert near.mean() >= 0.9, (cam.name, near.mean())


def test_the_orbit_view_circles_the_actor(renderer, spin):
    """orbit: the virtual camera goes round the actor; from every angle the character is in view, on its
    projected truth, and from the side it looks other than from the front."""
    take = Take3d(renderer.rig)
    pose = truth_pose(spin[0], take)
    masks = []
    for angle in (0.0, 90.0, 200.0):
        cam = orbit_camera(angle, pose.root, 640, 480)
        renderer.view(cam)
        mask = silhouette(renderer, pose)
        ys, xs = np.nonzero(mask)
        assert len(xs) > 2000 and 40 < xs.mean() < 600 and 40 < ys.mean() < 440, angle
        pts = np.array(_segment_points(cam, spin[0], ["torso", "thigh_left", "shin_right"]))
        assert mask[np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)].mean() >= 0.9, angle
        masks.append(mask)
    overlap = (masks[0] & masks[1]).sum() / (masks[0] | masks[1]).sum()
    assert overlap < 0.6, overlap


def test_the_3d_skeleton_is_projected_into_each_camera_with_its_lens(spin):
    """draw_skeleton3d through each camera's calibration (distortion included): pixels on the projected
    members are drawn, pixels well away from them untouched; a member behind the camera is left out."""
    world = spin[20]
    members = {m: (j, e, 1.0) for m, (j, e) in world.items()}
    for cam in RIG:
        out = draw_skeleton3d(np.zeros((480, 640, 3), np.uint8), cam, members)
        pts = np.array(_segment_points(cam, world, list(world), lo=0.1, hi=0.9))
        lit = out[np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)].max(axis=1)
        assert (lit >= 200).mean() >= 0.95, cam.name
        ys, xs = np.nonzero(out.max(axis=2) > 0)
        assert _near(np.stack([xs, ys], axis=1).astype(float), cam, world, px=5.0).mean() > 0.99
        # the pinhole projection (no lens) of a limb near the image's edge differs: the lens is applied
        assert np.abs(cam.project(np.asarray(world["forearm_left"][1]))
                      - pinhole(cam, 640, 480).project(np.asarray(world["forearm_left"][1]))).max() > 0.5
    ahead, back = np.array([0, 0, 1.0]), np.array([0.2, 0, 2.0])
    behind = {"x": (tuple(RIG[0].centre + ahead), tuple(RIG[0].centre + back), 1.0)}
    assert not draw_skeleton3d(np.zeros((480, 640, 3), np.uint8), RIG[0], behind).any()


def test_the_character_and_motion_glb_take_the_actors_own_bones(spin):
    """The learned bones (as /body/pose3d's joints carry them): each member's piece of the character is
    stretched along its bone to the joint its learned length puts its child at, as thick as before, and
    motion.glb's mesh is refitted to the same rig."""
    from nodes.render.character import skin_data
    from nodes.render.node3d import refit_skin

    scale = {"upper_arm_left": 1.2, "forearm_left": 0.85, "thigh_right": 1.1, "torso": 0.95}
    model = Rig.build(BODY, "members", 1.75)
    lengths = {m: BODY.members[m].length * model.metres_per_px * scale.get(m, 1.0)
               for m in BODY.members if BODY.members[m].colour}
    r = Renderer3d(BODY)
    reach: dict[str, np.ndarray] = {}
    try:
        for learned in (False, True):
            if learned:
                r.set_lengths(lengths)
            pose = truth_pose(spin[10], Take3d(r.rig))
            bones = r.bones_3d(pose)
            pos, _ = r.rig.positions(pose.root, pose.world)
            names = r.skin.names
            for name, child in (("upper_arm_left", "forearm_left"), ("thigh_right", "shin_right"), ("torso", "head")):
                bone = np.linalg.norm(pos[r.at[child]] - pos[r.at[name]])
                assert bone == pytest.approx(lengths[name] if learned else lengths[name] / scale[name], rel=1e-9)
                # the piece's far end (where the child's piece joins it, a little off the bone in depth) is the
                # model's, stretched along the bone by the learned over the modelled length from its joint
                tip = (bones[names.index(name)] @ np.append(r.bind_at[names.index(child)], 1.0))[:3] - pos[r.at[name]]
                if learned:
                    w = pose.world[name]
                    assert tip == pytest.approx(w @ model.stretch(name, scale[name]) @ w.T @ reach[name], abs=1e-9)
                reach[name] = tip
        rig = model.with_lengths(lengths)
        skin = skin_data(r.skin, model)
        fitted = refit_skin(skin, model, rig, model.length_scales(lengths))
        arm = model.carrier["upper_arm_left"]
        only = (skin.joints[:, 0] == arm) & (skin.weights[:, 0] > 0.999)
        at, to = model.rest_positions()[0][arm], rig.rest_positions()[0][arm]
        assert only.sum() > 20
        along = (skin.positions[only] - at) @ model.stretch("upper_arm_left", 1.2).T  # stretched, not thickened
        assert fitted.positions[only] - to == pytest.approx(along, abs=5e-5)  # float32 vertices
        same = refit_skin(skin, model, model, model.length_scales({}))
        assert np.abs(same.positions - skin.positions).max() < 1e-5  # no bones learned: the mesh as it was
    finally:
        r.release()
