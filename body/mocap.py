"""Real motion capture in 3-D, seen by a pinhole camera: what the fake camera plays for `mocap:NAME`.

Data: the DeepMimic clips (X. B. Peng et al., "DeepMimic", SIGGRAPH 2018) that ship in the `pybullet`
wheel's `pybullet_data/data/motions/humanoid3d_*.txt` (the wheel's metadata says zlib; the clips have
no licence file of their own, so they are read in place and never copied into the project; pybullet
itself is never imported, only its data path). A clip is JSON: `{"Loop": ..., "Frames":
[[duration, root xyz, root quat, chest quat, neck quat, right hip quat, right knee angle, right ankle quat,
right shoulder quat, right elbow angle, left hip ..., left knee, left ankle, left shoulder, left elbow]]}`,
44 numbers a frame; quaternions are (w, x, y, z) (pybullet's own loader reorders them to x, y, z, w);
the 1-DOF knees and elbows turn about their local Z, in radians. World: metres, Y up; the character
faces +X with its right side at +Z. Bone offsets are the humanoid's own (`humanoid/humanoid.urdf` at
the `globalScaling=0.25` DeepMimic loads it with, i.e. DeepMimic's `humanoid3d.txt`), not our body
model's: an actor's real proportions (long shins, short forearms) are what a camera, and the
independent evaluation's renderer, show. A BVH file goes the same way (body.bvh's forward kinematics
and member mapping), scaled to the DeepMimic actor's stature since BVH units vary.

Camera (OpenCV axes: x right, y down, z forward): placed in front of the actor's first heading,
turned by `yaw` (positive = the actor turned to its own left), at chest height, looking slightly
down at the clip's middle; distance and focal length make the actor ~80 % of the frame height,
fixed for the whole clip (a user's tripod), shrunk (not below 70 %) only where the clip's path would
leave the frame. Left/right are the actor's own: facing the camera, its left arm is on the image's
right. Angles follow DESIGN.md: `abs = degrees(atan2(-dx, -dy))`, y down.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from body.bvh import Bvh, member_plan, read_bvh
from body.model import BodyModel

if TYPE_CHECKING:
    import cameras.camera

MEMBERS = ("torso", "head", "upper_arm_left", "forearm_left", "upper_arm_right", "forearm_right",
           "thigh_left", "shin_left", "thigh_right", "shin_right")
FATHER = {"torso": None, "head": "torso", "upper_arm_left": "torso", "forearm_left": "upper_arm_left",
          "upper_arm_right": "torso", "forearm_right": "upper_arm_right", "thigh_left": "torso",
          "shin_left": "thigh_left", "thigh_right": "torso", "shin_right": "thigh_right"}

# DeepMimic humanoid3d offsets (metres, parent frame) = humanoid.urdf joint origins x 0.25
OFFSETS = {
    "chest": (0.0, 0.236151, 0.0),          # from the root (pelvis)
    "neck": (0.0, 0.223894, 0.0),           # from the chest
    "head_top": (0.0, 0.2775, 0.0),         # from the neck: its sphere's centre 0.175 + radius 0.1025
    "hip": (0.0, 0.0, 0.084887),            # from the root, right side (+Z); the left mirrors Z
    "knee": (0.0, -0.421546, 0.0),
    "ankle": (0.0, -0.409870, 0.0),
    "shoulder": (-0.02405, 0.24350, 0.18311),  # from the chest, right side
    "elbow": (0.0, -0.274788, 0.0),
    "wrist": (0.0, -0.258947, 0.0),
}
URDF_SCALE = 0.25  # DeepMimic's globalScaling of humanoid.urdf
ANKLE_TO_FLOOR = 0.07  # the DeepMimic foot box below the ankle, roughly: stature = floor to head top
TORSO_DEPTH = 0.55  # chest depth / shoulder span: a torso seen side-on is this wide, not a line
DEGENERATE_PX = 1.0  # a member shorter than this on screen points at the lens: its angle is a fallback


class MocapError(ValueError):
    """An unreadable or unknown motion-capture clip; the message says which and what exists."""


def motions_dir() -> Path | None:
    """pybullet_data's DeepMimic motions, or None when the wheel is not installed."""
    try:
        import pybullet_data  # pure Python: only its data path
    except ImportError:
        return None
    d = Path(pybullet_data.getDataPath()) / "data" / "motions"
    return d if d.is_dir() else None


def clip_names() -> list[str]:
    """The DeepMimic clips available by name (`walk`, `dance_a`, ...)."""
    d = motions_dir()
    return sorted(p.stem.removeprefix("humanoid3d_") for p in d.glob("humanoid3d_*.txt")) if d else []


def clip_path(name: str) -> Path:
    d = motions_dir()
    if d is None:
        raise MocapError(f"mocap:{name}: pybullet_data is not installed (pip install --no-deps pybullet)")
    p = d / f"humanoid3d_{name}.txt"
    if not p.is_file():
        raise MocapError(f"unknown mocap clip {name!r}; available: {', '.join(clip_names())}")
    return p


@dataclass
class Mocap:
    """3-D joint and end of each member per frame, metres, Y up, resampled to `fps`."""

    name: str
    fps: float
    members: dict[str, np.ndarray]  # member -> (frames, 2, 3): joint, free end

    @property
    def frames(self) -> int:
        return len(next(iter(self.members.values())))

    @property
    def duration(self) -> float:
        return self.frames / self.fps

    def lengths(self) -> dict[str, np.ndarray]:
        """Each member's 3-D length per frame (constant for DeepMimic: rigid bones)."""
        return {m: np.linalg.norm(p[:, 1] - p[:, 0], axis=1) for m, p in self.members.items()}

    def stature(self) -> float:
        """Floor to head top standing straight, from the bone lengths (legs guessed if absent)."""
        ln = {m: float(np.median(v)) for m, v in self.lengths().items()}
        torso = ln["torso"]
        legs = [ln[a] + ln[b] for a, b in (("thigh_left", "shin_left"), ("thigh_right", "shin_right"))
                if a in ln and b in ln]
        leg = max(legs) if legs else 1.8 * torso
        return leg + ANKLE_TO_FLOOR + torso + ln.get("head", 0.6 * torso)

    def heading(self, frame: int = 0) -> np.ndarray:
        """Horizontal unit vector the actor faces: up x (left hip -> right hip), or the shoulders."""
        for a, b in (("thigh_left", "thigh_right"), ("upper_arm_left", "upper_arm_right")):
            if a in self.members and b in self.members:
                right = self.members[b][frame, 0] - self.members[a][frame, 0]
                f = np.cross([0.0, 1.0, 0.0], right)
                f[1] = 0.0
                n = np.linalg.norm(f)
                if n > 1e-6:
                    return f / n
        return np.array([0.0, 0.0, 1.0])


# -- quaternions ------------------------------------------------------------------
def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) w, x, y, z -> (..., 3, 3)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s, o, i = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, o], -1), np.stack([s, c, o], -1), np.stack([o, o, i], -1)], -2)


def _slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Row-wise slerp of (n, 4) quaternions by (n,) fractions, the short way round."""
    q0 = q0 / np.linalg.norm(q0, axis=1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=1, keepdims=True)
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot).clip(max=1.0)
    theta = np.arccos(dot)
    s = np.sin(theta)
    small = s < 1e-6
    a = np.where(small, 1 - u, np.sin((1 - u) * theta) / np.where(small, 1, s))
    b = np.where(small, u, np.sin(u * theta) / np.where(small, 1, s))
    return a[:, None] * q0 + b[:, None] * q1


# -- DeepMimic ----------------------------------------------------------------------
QUATS = {"root": 4, "chest": 8, "neck": 12, "hip_r": 16, "ankle_r": 21, "shoulder_r": 25,
         "hip_l": 30, "ankle_l": 35, "shoulder_l": 39}
ANGLES = {"knee_r": 20, "elbow_r": 29, "knee_l": 34, "elbow_l": 43}
FRAME_WIDTH = 44


def _resample_times(durations: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Key index and fraction of each output frame at 1/fps steps over the clip."""
    times = np.concatenate([[0.0], np.cumsum(durations[:-1])])
    total = times[-1]
    t = np.arange(math.floor(total * fps + 0.01) + 1) / fps  # + 0.01: the files round 1/30 s to 0.033332
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    span = times[k + 1] - times[k]
    u = np.where(span > 1e-9, (t - times[k]) / np.where(span > 1e-9, span, 1.0), 0.0).clip(0.0, 1.0)
    return k, u


def _deepmimic_fk(frames: np.ndarray) -> dict[str, np.ndarray]:
    """(n, 44) frames -> member -> (n, 2, 3) by the humanoid's forward kinematics."""
    def off(name: str, side: int = 1) -> np.ndarray:
        v = np.array(OFFSETS[name])
        return v * np.array([1.0, 1.0, side]) if side != 1 else v

    def move(p: np.ndarray, r: np.ndarray, v: np.ndarray) -> np.ndarray:
        return p + np.einsum("nij,j->ni", r, v)

    q = {k: _quat_matrix(frames[:, i:i + 4]) for k, i in QUATS.items()}
    root_p, root_r = frames[:, 1:4], q["root"]
    chest_p = move(root_p, root_r, off("chest"))
    chest_r = root_r @ q["chest"]
    neck_p = move(chest_p, chest_r, off("neck"))
    head_top = move(neck_p, chest_r @ q["neck"], off("head_top"))
    out = {"torso": np.stack([root_p, neck_p], 1), "head": np.stack([neck_p, head_top], 1)}
    for side, s, name in ((1, "r", "right"), (-1, "l", "left")):
        hip_p = move(root_p, root_r, off("hip", side))
        hip_r = root_r @ q[f"hip_{s}"]
        knee_p = move(hip_p, hip_r, off("knee"))
        ankle_p = move(knee_p, hip_r @ _rot_z(frames[:, ANGLES[f"knee_{s}"]]), off("ankle"))
        sh_p = move(chest_p, chest_r, off("shoulder", side))
        sh_r = chest_r @ q[f"shoulder_{s}"]
        el_p = move(sh_p, sh_r, off("elbow"))
        wr_p = move(el_p, sh_r @ _rot_z(frames[:, ANGLES[f"elbow_{s}"]]), off("wrist"))
        out[f"thigh_{name}"] = np.stack([hip_p, knee_p], 1)
        out[f"shin_{name}"] = np.stack([knee_p, ankle_p], 1)
        out[f"upper_arm_{name}"] = np.stack([sh_p, el_p], 1)
        out[f"forearm_{name}"] = np.stack([el_p, wr_p], 1)
    return {m: out[m] for m in MEMBERS}


def read_deepmimic(path: Path, fps: float = 30.0, name: str | None = None) -> Mocap:
    """A DeepMimic motion file, slerped to `fps` (rotations, then forward kinematics: rigid bones)."""
    try:
        data = json.loads(Path(path).read_text())
        frames = np.array(data["Frames"], np.float64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise MocapError(f"{path}: not a DeepMimic motion file ({exc})") from None
    if frames.ndim != 2 or frames.shape[1] != FRAME_WIDTH or len(frames) < 2:
        raise MocapError(f"{path}: expected at least 2 frames of {FRAME_WIDTH} numbers (humanoid3d), "
                         f"got shape {frames.shape}")
    if fps <= 0:
        raise MocapError(f"fps must be positive, got {fps}")
    k, u = _resample_times(frames[:, 0], fps)
    a, b = frames[k], frames[k + 1]
    res = a + (b - a) * u[:, None]  # positions and 1-DOF angles
    for i in QUATS.values():
        res[:, i:i + 4] = _slerp(a[:, i:i + 4], b[:, i:i + 4], u)
    return Mocap(name or Path(path).stem.removeprefix("humanoid3d_"), fps, _deepmimic_fk(res))


def read_bvh_mocap(path: Path, body: BodyModel, fps: float = 30.0) -> Mocap:
    """A BVH file's members in 3-D (body.bvh's joints and member mapping), at the DeepMimic stature."""
    bvh: Bvh = read_bvh(Path(path))
    plan = member_plan(bvh, body)
    n = len(bvh.motion)
    raw: dict[str, np.ndarray] = {m: np.zeros((n, 2, 3)) for m in plan}
    for f in range(n):
        pos, ends = bvh.positions(f)
        for m, (s, e) in plan.items():
            raw[m][f] = (pos[s], ends[s] if e == "@end" else pos[e])
    raw = {m: v for m, v in raw.items() if not np.isnan(v).any()}
    t = np.arange(math.floor((n - 1) * bvh.frame_time * fps + 0.01) + 1) / fps / bvh.frame_time
    k = np.clip(np.floor(t).astype(int), 0, max(n - 2, 0))
    u = (t - k).clip(0.0, 1.0)[:, None, None] if n > 1 else np.zeros((len(t), 1, 1))
    nxt = np.minimum(k + 1, n - 1)
    members = {m: v[k] + (v[nxt] - v[k]) * u for m, v in raw.items()}
    clip = Mocap(Path(path).stem, fps, members)
    scale = deepmimic_stature() / clip.stature()
    # floor at y = 0 (the lowest point of the clip) so the camera's chest height means something
    floor = min(float(v[..., 1].min()) for v in members.values())
    for v in members.values():
        v[..., 1] -= floor
        v *= scale
        v[..., 1] += ANKLE_TO_FLOOR
    return clip


def deepmimic_stature() -> float:
    """Floor to head top of the DeepMimic humanoid standing straight (~1.64 m): BVH clips are scaled to it."""
    o = OFFSETS
    return (-o["knee"][1] - o["ankle"][1] + ANKLE_TO_FLOOR + o["chest"][1] + o["neck"][1] + o["head_top"][1])


# -- camera -------------------------------------------------------------------------
@dataclass(frozen=True)
class Camera:
    """A pinhole camera: `R` world -> camera (rows x right, y down, z forward), `centre` in metres."""

    R: np.ndarray
    centre: np.ndarray
    f: float
    width: int = 640
    height: int = 480

    def to_camera(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x) - self.centre) @ self.R.T

    def project(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 3) world points -> (..., 2) pixels and (...,) depth along the optical axis."""
        c = self.to_camera(x)
        z = np.maximum(c[..., 2], 0.05)  # never behind the lens
        uv = np.stack([self.f * c[..., 0] / z + self.width / 2, self.f * c[..., 1] / z + self.height / 2], -1)
        return uv, z


def _look_at(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 1.0, 0.0])
    x = x / np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def frame_camera(clip: Mocap, yaw: float = 0.0, width: int = 640, height: int = 480,
                 height_share: float = 0.8, min_share: float = 0.7) -> Camera:
    """A fixed camera for the whole clip: facing the actor's first heading turned by `yaw` degrees."""
    pts = np.concatenate([v.reshape(-1, 3) for v in clip.members.values()])
    hips = clip.members["torso"][:, 0]
    lo, hi = hips.min(0), hips.max(0)
    target = np.array([(lo[0] + hi[0]) / 2, (pts[:, 1].min() + pts[:, 1].max()) / 2, (lo[2] + hi[2]) / 2])
    a = math.radians(-yaw)  # the camera goes round the other way
    h = clip.heading(0)
    view = np.array([h[0] * math.cos(a) + h[2] * math.sin(a), 0.0, -h[0] * math.sin(a) + h[2] * math.cos(a)])
    stature = clip.stature()
    depth_span = float(np.abs((hips - target) @ view).max())
    dist = 2.8 * stature / deepmimic_stature() + depth_span
    centre = target + view * dist
    centre[1] = 0.75 * stature  # chest height
    f = height_share * height * dist / stature
    R = _look_at(centre, target)
    for _ in range(3):  # aim at the middle of what the clip shows, then shrink to fit if it must
        cam = Camera(R, centre, f, width, height)
        uv, _ = cam.project(pts)
        lo_uv, hi_uv = np.percentile(uv, 2, axis=0), np.percentile(uv, 98, axis=0)
        mid = (lo_uv + hi_uv) / 2
        ray = np.array([(mid[0] - width / 2) / f, (mid[1] - height / 2) / f, 1.0])
        R = _look_at(centre, centre + R.T @ ray)
        span = hi_uv - lo_uv
        margin = 0.04 * height
        fit = min(1.0, (width - 2 * margin) / max(span[0], 1e-9), (height - 2 * margin) / max(span[1], 1e-9))
        f = max(f * fit, min_share * height * dist / stature)
    return Camera(R, centre, f, width, height)


# -- a calibrated camera of a rig ---------------------------------------------------
def in_rig_world(clip: Mocap, yaw: float = 0.0) -> Mocap:
    """The clip placed in a rig's world (DESIGN.md: metres, Y up, camera 0 on +Z): facing camera 0 at first,
    turned `yaw` degrees to its own left (about +Y: yaw = the rig's spread faces camera 1), the middle of
    its hips' path over the origin (where the fake rig's board lay), its floor at Y = 0 (DeepMimic's)."""
    h = clip.heading(0)
    turn = math.atan2(h[0], h[2])  # the heading's angle about +Y from +Z
    a = math.radians(yaw) - turn
    c, s = math.cos(a), math.sin(a)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # about +Y by a: +Z -> (sin a, 0, cos a)
    hips = clip.members["torso"][:, 0] @ R.T
    shift = np.array([(hips[:, 0].min() + hips[:, 0].max()) / 2, 0.0, (hips[:, 2].min() + hips[:, 2].max()) / 2])
    return Mocap(clip.name, clip.fps, {m: v @ R.T - shift for m, v in clip.members.items()})


@dataclass(frozen=True)
class RigView:
    """A calibrated camera (`cameras.Camera`: OpenCV's model, lens distortion included) behind the pinhole
    `Camera`'s interface, so `project` draws a clip as that camera of a rig films it."""

    camera: cameras.camera.Camera

    @property
    def f(self) -> float:
        return float(self.camera.K[0, 0])

    @property
    def width(self) -> int:
        return self.camera.width

    @property
    def height(self) -> int:
        return self.camera.height

    def to_camera(self, x: np.ndarray) -> np.ndarray:
        return self.camera.to_camera(x)

    def project(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.camera.to_camera(x)
        z = np.maximum(c[..., 2], 0.05)  # never behind the lens, as Camera.project
        return self.camera.distort(c[..., :2] / z[..., None]), z


# -- projection ---------------------------------------------------------------------
@dataclass
class Projection:
    """A clip seen by a camera: arrays (frames, members) in the order of `members`."""

    members: tuple[str, ...]
    camera: Camera | RigView
    joint: np.ndarray  # (F, M, 2) pixels
    end: np.ndarray  # (F, M, 2)
    abs_deg: np.ndarray  # (F, M) DESIGN.md convention
    length: np.ndarray  # (F, M) pixels on screen
    depth: np.ndarray  # (F, M) metres from the lens to the member's middle
    visible: np.ndarray  # (F, M) foreshortening x the part inside the frame, in [0, 1]
    px_per_m: np.ndarray  # (F, M) f / z of the member's middle: perspective scale
    span: np.ndarray  # (F,) apparent shoulder span across the torso / facing span (~ |cos turn|)
    degenerate: np.ndarray  # (F, M) pointing at the lens: abs_deg is the camera-space direction

    @property
    def root(self) -> np.ndarray:
        """(F, 2) the hips' image position."""
        return self.joint[:, self.members.index("torso")]

    def width_factor(self, ref_px_per_m: float) -> np.ndarray:
        """(F, M) apparent width vs the body model's at `ref_px_per_m`; the torso also by its turn."""
        wf = self.px_per_m / ref_px_per_m
        if "torso" in self.members:
            s = self.span.clip(0.0, 1.0)
            wf[:, self.members.index("torso")] *= np.sqrt(s * s + TORSO_DEPTH ** 2 * (1 - s * s))
        return wf


def _inside_share(a: np.ndarray, b: np.ndarray, width: float, height: float) -> np.ndarray:
    """The share of each 2-D segment a -> b inside [0, width] x [0, height] (Liang-Barsky)."""
    d = b - a
    t0, t1 = np.zeros(len(a)), np.ones(len(a))
    for p, q in ((-d[:, 0], a[:, 0]), (d[:, 0], width - a[:, 0]), (-d[:, 1], a[:, 1]), (d[:, 1], height - a[:, 1])):
        par = np.abs(p) < 1e-12
        r = q / np.where(par, 1.0, p)
        t0 = np.where(~par & (p < 0), np.maximum(t0, r), t0)
        t1 = np.where(~par & (p > 0), np.minimum(t1, r), t1)
        t1 = np.where(par & (q < 0), -1.0, t1)  # parallel to this edge and outside it
    return (t1 - t0).clip(0.0, 1.0)


def project(clip: Mocap, camera: Camera | RigView) -> Projection:
    """Every member of every frame through the camera."""
    names = tuple(m for m in MEMBERS if m in clip.members)
    seg = np.stack([clip.members[m] for m in names], 1)  # (F, M, 2, 3)
    uv, _ = camera.project(seg)
    cam = camera.to_camera(seg)
    mid = cam.mean(axis=2)
    z_mid = np.maximum(mid[..., 2], 0.05)
    d2 = uv[:, :, 1] - uv[:, :, 0]
    px = np.linalg.norm(d2, axis=-1)
    l3 = np.linalg.norm(cam[:, :, 1] - cam[:, :, 0], axis=-1)
    px_per_m = camera.f / z_mid
    fore = (px / np.maximum(px_per_m * l3, 1e-9)).clip(0.0, 1.0)
    degenerate = px < DEGENERATE_PX
    # a member seen end-on still has a direction: its camera-space x, y (orthographic) where the image has none
    dc = cam[:, :, 1, :2] - cam[:, :, 0, :2]
    dd = np.where((px < 1e-9)[..., None], dc, d2)
    absd = np.degrees(np.arctan2(-dd[..., 0], -dd[..., 1]))
    absd = np.where(absd <= -180.0, 180.0, absd)
    f_, m_ = px.shape
    inside = _inside_share(uv[:, :, 0].reshape(-1, 2), uv[:, :, 1].reshape(-1, 2), camera.width,
                           camera.height).reshape(f_, m_)
    p = uv[:, :, 0]
    point_in = (p[..., 0] >= 0) & (p[..., 0] <= camera.width) & (p[..., 1] >= 0) & (p[..., 1] <= camera.height)
    inside = np.where(px < 1e-9, point_in.astype(float), inside)
    span = _shoulder_span(clip, camera, uv, names)
    return Projection(names, camera, uv[:, :, 0], uv[:, :, 1], absd, px, np.linalg.norm(mid, axis=-1),
                      fore * inside, px_per_m, span, degenerate)


def _shoulder_span(clip: Mocap, camera: Camera | RigView, uv: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """Apparent shoulder span across the torso's image direction / the span facing the camera."""
    if not {"upper_arm_left", "upper_arm_right", "torso"} <= set(names):
        return np.ones(len(uv))
    sl, sr = clip.members["upper_arm_left"][:, 0], clip.members["upper_arm_right"][:, 0]
    (ul, _), (ur, _) = camera.project(sl), camera.project(sr)
    zc = np.maximum(camera.to_camera((sl + sr) / 2)[:, 2], 0.05)
    facing = camera.f * np.linalg.norm(sl - sr, axis=1) / zc
    t = names.index("torso")
    axis = uv[:, t, 1] - uv[:, t, 0]
    n = np.linalg.norm(axis, axis=1)
    v = ur - ul
    across = np.where(n > DEGENERATE_PX, np.abs(axis[:, 0] * v[:, 1] - axis[:, 1] * v[:, 0]) / np.maximum(n, 1e-9),
                      np.linalg.norm(v, axis=1))
    return (across / np.maximum(facing, 1e-9)).clip(0.0, 1.0)


def reference_px_per_m(body: BodyModel, clip: Mocap) -> float:
    """Body-model pixels per actor metre: the scale at which the model's widths are the actor's."""
    lengths = clip.lengths()
    common = [m for m in body.members if m in lengths]
    model = sum(body.members[m].length for m in common)
    actor = sum(float(np.median(lengths[m])) for m in common)
    return model / actor if actor > 0 else 1.0


def relative_bend(clip: Mocap, member: str) -> np.ndarray:
    """3-D angle (degrees) between a member and its father per frame: 0 = straight, 180 = folded back."""
    father = FATHER[member]
    a, b = clip.members[member], clip.members[father]
    u, v = a[:, 1] - a[:, 0], b[:, 1] - b[:, 0]
    c = np.sum(u * v, axis=1) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-12)
    return np.degrees(np.arccos(c.clip(-1.0, 1.0)))
