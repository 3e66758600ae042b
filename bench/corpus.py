"""The accuracy corpus: clips as hard as a user's room, made from seeds (`bench/corpus.yaml`).

    python -m bench.corpus build [--out runs/corpus] [--clips a,b]   # clip.avi|mp4, truth.csv, frame0.png,
                                                                     # calibration.png (standing, same room)
    python -m bench.corpus list

Each clip is the fake camera (a real node's core) playing real motion capture over a real photograph,
written as real compressed video, so that what the accuracy bench reads is decoded video, as a user's
would be. `truth.csv` holds, per frame, each member's true angle and the share of its length on screen.
A built clip is kept while its spec and the fake camera's code are unchanged (a hash of both is stored
beside it).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from body.model import BodyModel, load_body
from graph.yamlfile import load_model
from nodes.capture.sources import SourceError, SyntheticSource, Truth
from nodes.capture.synthetic import FABRIC_BGR, PRESETS, Realism

CORPUS_FILE = Path(__file__).with_name("corpus.yaml")
DEFAULT_OUT = Path("runs/corpus")
CODECS = {"mjpg": ("MJPG", ".avi"), "mp4v": ("mp4v", ".mp4")}
_ROOT = Path(__file__).resolve().parent.parent
DRAWING_CODE = [_ROOT / f for f in ("nodes/capture/synthetic.py", "nodes/capture/scene.py", "nodes/capture/motions.py",
                                    "body/mocap.py", "body/model.py", "body/full_body.yaml")]


class ClipSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=r"^[a-z0-9_]+$")
    motion: str
    background: str
    seed: int
    fabrics: Literal["seed", "shop"]
    preset: str = "hard"
    codec: Literal["mjpg", "mp4v"] = "mjpg"
    quality: int = Field(80, ge=10, le=100)
    frames: int = Field(0, ge=0, description="0 = the whole motion")

    def key(self) -> str:
        """The spec and the drawing code: a clip drawn by an older fake camera is drawn again."""
        code = b"".join(p.read_bytes() for p in DRAWING_CODE)
        return hashlib.sha256(self.model_dump_json().encode() + code).hexdigest()[:16]


class Corpus(BaseModel):
    model_config = ConfigDict(extra="forbid")
    defaults: dict[str, object] = {}
    clips: list[dict[str, object]]

    def specs(self) -> list[ClipSpec]:
        return [ClipSpec(**{**self.defaults, **c}) for c in self.clips]


class CorpusError(ValueError):
    pass


def load_corpus(path: Path = CORPUS_FILE) -> list[ClipSpec]:
    return load_model(path, Corpus, CorpusError).specs()


def clip_source(spec: ClipSpec, body: BodyModel, width: int = 640, height: int = 480) -> SyntheticSource:
    if spec.preset not in PRESETS:
        raise CorpusError(f"clip {spec.name}: unknown preset {spec.preset!r} (choose from {', '.join(PRESETS)})")
    realism = PRESETS[spec.preset].model_copy(update={"background": spec.background, "fabrics": spec.fabrics,
                                                      "jpeg": 0})  # the video codec compresses
    try:
        return SyntheticSource(body, spec.motion, 30.0, width, height, realism, spec.seed)
    except SourceError as exc:
        raise CorpusError(f"clip {spec.name}: {exc}") from None


def plain_source(body: BodyModel, motion: str, seed: int, preset: str = "hard") -> SyntheticSource:
    """The poses a clip of this motion and seed draws, drawn plain: the fake camera's flat fabric colours and
    nothing else (no room, light, shades or noise), so each colour's fabric is found by its value."""
    p = PRESETS[preset]
    return SyntheticSource(body, motion, 30, 640, 480, Realism(foreshorten=p.foreshorten, occlusion=p.occlusion), seed)


def plain_fabrics(plain: SyntheticSource, i: int) -> dict[str, np.ndarray]:
    """Frame i's fabric pixels per colour (`plain_source`): the truth of where each colour's fabrics are."""
    flat = plain.renderer.draw(plain.motion.pose(i / plain.fps), i)[0]
    return {c: cv2.inRange(flat, np.clip(np.array(bgr) - 39, 0, 255), np.clip(np.array(bgr) + 39, 0, 255)) > 0
            for c, bgr in FABRIC_BGR.items()}  # every channel within 39 of the fabric's


def frames_of(spec: ClipSpec, body: BodyModel) -> Iterator[tuple[np.ndarray, Truth]]:
    """The clip's frames as the fake camera draws them (before compression) with their truth."""
    src = clip_source(spec, body)
    for i in range(spec.frames or 10**9):
        f = src.read()
        if f is None:
            return
        assert f.truth is not None
        yield f.image, f.truth
        if spec.frames and i + 1 >= spec.frames:
            return


def clip_path(folder: Path, spec: ClipSpec) -> Path:
    return folder / spec.name / ("clip" + CODECS[spec.codec][1])


def build_clip(spec: ClipSpec, folder: Path, body: BodyModel) -> Path:
    """Write the clip's video, truth.csv, frame0.png and calibration.png (the actor standing in the same room,
    every fabric in view), atomically: a half-built clip is never kept."""
    out = folder / spec.name
    video = clip_path(folder, spec)
    stamp = out / "spec.sha"
    if video.exists() and (out / "calibration.png").exists() and stamp.exists() and stamp.read_text() == spec.key():
        return video
    out.mkdir(parents=True, exist_ok=True)
    stamp.unlink(missing_ok=True)
    fourcc, suffix = CODECS[spec.codec]
    tmp = out / ("partial" + suffix)
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter.fourcc(*fourcc), 30.0, (640, 480))
    if not writer.isOpened():
        raise CorpusError(f"clip {spec.name}: OpenCV cannot write {fourcc} video here")
    writer.set(cv2.VIDEOWRITER_PROP_QUALITY, spec.quality)
    members = list(body.members)
    with open(out / "truth.csv.tmp", "w", newline="") as fh:
        rows = csv.writer(fh)
        rows.writerow(["frame", *[f"abs_{m}" for m in members], *[f"visible_{m}" for m in members]])
        for i, (image, truth) in enumerate(frames_of(spec, body)):
            if i == 0:
                cv2.imwrite(str(out / "frame0.png"), image)
            writer.write(image)
            rows.writerow([i, *[f"{truth.abs_deg[m]:.4f}" for m in members],
                           *[f"{truth.visible.get(m, 1.0):.4f}" for m in members]])
    writer.release()
    # what a user does before a take: stand in the same room, every fabric in view, for calibration
    still = clip_source(spec.model_copy(update={"motion": "still"}), body).read()
    assert still is not None
    cv2.imwrite(str(out / "calibration.png"), still.image)
    tmp.replace(video)
    (out / "truth.csv.tmp").replace(out / "truth.csv")
    stamp.write_text(spec.key())
    return video


def read_truth(path: Path) -> list[tuple[dict[str, float], dict[str, float]]]:
    """Per frame: (abs angle, visible share) of each member."""
    with open(path, newline="") as fh:
        out = []
        for row in csv.DictReader(fh):
            absd = {k[4:]: float(v) for k, v in row.items() if k.startswith("abs_")}
            vis = {k[8:]: float(v) for k, v in row.items() if k.startswith("visible_")}
            out.append((absd, vis))
        return out


def build(folder: Path, names: list[str] | None = None, log: Callable[[str], None] = print) -> list[ClipSpec]:
    specs = load_corpus()
    if names:
        unknown = sorted(set(names) - {s.name for s in specs})
        if unknown:
            raise CorpusError(f"no clip named {unknown[0]!r} in {CORPUS_FILE} (python -m bench.corpus list)")
        specs = [s for s in specs if s.name in names]
    body = load_body("full_body")
    for k, spec in enumerate(specs, 1):
        video = build_clip(spec, folder, body)
        log(f"[{k}/{len(specs)}] {spec.name}: {video}")
    return specs


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.corpus", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=["build", "list"])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="corpus folder (default runs/corpus)")
    ap.add_argument("--clips", default="", help="comma-separated clip names (default: all)")
    a = ap.parse_args(argv)
    try:
        if a.command == "list":
            for s in load_corpus():
                print(json.dumps(s.model_dump()))
            return 0
        build(a.out, [n for n in a.clips.split(",") if n] or None)
    except CorpusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
