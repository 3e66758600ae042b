"""record_split: the recorder's log split by size or time (rosbag2's splits), each split a whole MCAP file,
and a split log read and replayed as one."""

import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

from launch.spec import parse
from messages import Header, Image, MarkerSet, encode
from messages.codec import pack
from messages.foxglove import views
from nodes.record.mcap_io import VIEW_OF, LogError, log_files, read_all
from nodes.record.split import SplitLimit, SplitLog
from tests.conftest import ROOT, launch

FRAMES = 30


def _frames():
    """A camera stream with a JSON topic beside it, each message with its Foxglove views."""
    rng = np.random.default_rng(0)
    for i in range(FRAMES):
        header = Header(seq=i, stamp_ns=i * 33_000_000)
        image = Image(header=header, data=rng.integers(0, 8, (120, 160, 3), dtype=np.uint8))
        yield "/camera/image", image
        yield "/markers", MarkerSet(header=header, width=160, height=120, boxes=[])


def _record(path, limit):
    path.parent.mkdir(exist_ok=True)
    log = SplitLog(path, limit, {"easymocap.launch": {"launch_file": "test"}})
    for topic, msg in _frames():
        log.write(topic, msg, views(topic, msg))
    log.close()
    return log.paths


def _raw(path):
    """Every message of one file through the official reader alone: (topic, seq, log_time, payload)."""
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes, f"{path.name}: no summary or index"
        return summary, [(c.topic, m.sequence, m.log_time, m.data)
                         for _, c, m in reader.iter_messages(log_time_order=False)]


def _wire(msgs):
    return [(m.topic, m.log_time, pack(encode(m.topic, m.message))) for m in msgs]


def _check_parts(parts, unsplit):
    """Each part reads alone, holds the channels it needs, keeps a message's views beside it; together
    the parts are the unsplit log, message for message."""
    together = []
    for part in parts:
        summary, msgs = _raw(part)
        assert summary.metadata_indexes, f"{part.name}: the launch metadata is in every split"
        views_of = {c.topic: c.metadata[VIEW_OF] for c in summary.channels.values() if VIEW_OF in c.metadata}
        ours = {(t, seq) for t, seq, _, _ in msgs if t not in views_of}
        assert all((views_of[t], seq) in ours for t, seq, _, _ in msgs if t in views_of), part.name
        assert read_all(part)[1] is None  # and our reader decodes it alone
        together += msgs
    assert together == _raw(unsplit)[1]


def test_split_by_size_each_part_valid_and_together_the_unsplit_log(tmp_path):
    (unsplit,) = _record(tmp_path / "one" / "session.mcap", None)
    assert unsplit.name == "session.mcap"
    parts = _record(tmp_path / "session.mcap", SplitLimit(bytes=200_000))
    assert [p.name for p in parts] == [f"session_{i}.mcap" for i in range(len(parts))] and len(parts) >= 3
    assert all(p.stat().st_size < 200_000 + 60_000 for p in parts)  # a split ends at the boundary past the size
    _check_parts(parts, unsplit)
    got, problem = read_all(parts[0])  # the first split names the set: read as one, decoded
    assert problem is None and _wire(got) == _wire(read_all(unsplit)[0]) and len(got) == 2 * FRAMES


def test_split_by_source_time(tmp_path):
    (unsplit,) = _record(tmp_path / "one" / "session.mcap", None)
    parts = _record(tmp_path / "session.mcap", SplitLimit(seconds=0.25))
    assert len(parts) == 4  # 30 frames 33 ms apart: 0.99 s of source time
    for part in parts:
        stats = _raw(part)[0].statistics
        assert stats.message_end_time - stats.message_start_time < 0.25e9
    _check_parts(parts, unsplit)


def test_a_closed_split_is_whole_while_the_next_is_written(tmp_path):
    """What a crash would leave: every closed split is a finished file, read through its summary."""
    log = SplitLog(tmp_path / "session.mcap", SplitLimit(bytes=100_000), {})
    for topic, msg in _frames():
        log.write(topic, msg, views(topic, msg))
        if len(log.paths) == 3:
            break
    assert all(_raw(p)[1] for p in log.paths[:-1])
    log.close()


def test_split_forms_and_the_launch_arguments_pattern_agree():
    pattern = parse("full_body.yaml").args["record_split"].pattern
    good = {"off": None, "OFF": None, "256MB": SplitLimit(bytes=256_000_000), "60s": SplitLimit(seconds=60),
            "1.5GB,10min": SplitLimit(bytes=1_500_000_000, seconds=600), "2h": SplitLimit(seconds=7200),
            "512kb": SplitLimit(bytes=512_000)}
    for text, limit in good.items():
        assert SplitLimit.parse(text) == limit and re.search(pattern, text), text
    for text in ("banana", "60", "5 MB", "-1s", "10m", "1e3MB", ""):
        with pytest.raises(ValueError, match="256MB"):
            SplitLimit.parse(text)
        assert not re.search(pattern, text), text
    for text in ("0MB", "5s,6s"):  # the pattern's shape, yet no limit: the recorder's params refuse them
        with pytest.raises(ValueError, match="accepted forms"):
            SplitLimit.parse(text)


def test_the_accepted_forms_of_a_split_log_and_a_missing_split(tmp_path):
    parts = _record(tmp_path / "session.mcap", SplitLimit(bytes=200_000))
    assert len(parts) >= 4
    for form in (parts[0], tmp_path, tmp_path / "session.mcap", str(tmp_path / "session_*.mcap"), parts):
        assert log_files(form) == parts, form
    assert log_files(parts[2]) == [parts[2]]  # a later split alone is that split
    parts[1].unlink()
    for form in (parts[0], tmp_path, str(tmp_path / "session_*.mcap")):
        with pytest.raises(LogError, match=r"session_1\.mcap is missing"):
            log_files(form)
    r = subprocess.run([sys.executable, "-m", "launch.replay", "info", str(parts[0])], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stdout == "" and len(r.stderr.strip().splitlines()) == 1
    assert "session_1.mcap is missing" in r.stderr
    shutil.copy(parts[0], tmp_path / "other.mcap")
    with pytest.raises(LogError, match="several logs"):
        log_files(tmp_path)


def test_a_bad_record_split_is_one_line_and_nothing_starts(tmp_path):
    r = launch("full_body.yaml", "record:=true", "record_split:=banana", f"out:={tmp_path / 'out'}")
    assert r.returncode == 2 and r.stdout == "", r.stdout
    assert len(r.stderr.strip().splitlines()) == 1
    assert "record_split:=banana" in r.stderr and "256MB" in r.stderr and "60s" in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same lossless run of the fake camera recorded whole and split by a small size."""
    out = {}
    for name, split in (("whole", "off"), ("split", "400KB")):
        out[name] = tmp_path_factory.mktemp(name)
        r = launch("full_body.yaml", f"out:={out[name]}", f"frames:={FRAMES}", "record:=true", "render:=false",
                   f"record_split:={split}", timeout=120)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr
    return out


@pytest.mark.slow
def test_a_recorded_run_split_holds_the_messages_of_the_whole_log(runs):
    parts = log_files(runs["split"])
    assert len(parts) >= 3 and not (runs["split"] / "session.mcap").exists()
    assert [p.name for p in sorted((runs["whole"]).glob("*.mcap"))] == ["session.mcap"]

    def by_topic(msgs):  # /stats carries wall-clock timings: the one topic two runs differ in
        out = {}
        for t, seq, stamp, data in msgs:
            if "stats" not in t:
                out.setdefault(t, []).append((seq, stamp, data))
        return out
    together = [m for p in parts for m in _raw(p)[1]]
    assert by_topic(together) == by_topic(_raw(runs["whole"] / "session.mcap")[1])
    r = subprocess.run([sys.executable, "-m", "launch.replay", "info", str(parts[0])], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and f"({len(parts)} splits" in r.stdout
    assert re.search(rf"/camera/image\s+{FRAMES}\s", r.stdout)


@pytest.mark.slow
@pytest.mark.parametrize("source", ["split", "split/session_0.mcap", "whole/session.mcap"])
def test_replaying_a_split_log_gives_the_motion_csv_of_the_whole_log(runs, tmp_path, source):
    """The split log, named by its folder or its first file, replays as the whole log does."""
    folder, _, name = source.partition("/")
    r = launch("full_body.yaml", f"source:={runs[folder] / name}", f"out:={tmp_path}", "render:=false", timeout=120)
    assert r.returncode == 0, r.stdout[-2000:]
    assert (tmp_path / "motion.csv").read_bytes() == (runs["whole"] / "motion.csv").read_bytes()
