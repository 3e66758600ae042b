"""The message log format: images compressed per message, and logs of the earlier encoding still read."""

import json

import numpy as np
from mcap.writer import CompressionType, Writer

from messages import Header, Image, encode
from messages.codec import pack
from nodes.record.mcap_io import FRAMES_ENCODING, FRAMES_ZSTD_ENCODING, LogWriter, read_all


def _image(seq: int) -> Image:
    rng = np.random.default_rng(seq)
    return Image(header=Header(seq=seq, stamp_ns=seq * 33_000_000), fps=30.0,
                 data=rng.integers(0, 8, (120, 160, 3), dtype=np.uint8))


def test_images_round_trip_bit_exact_and_compressed(tmp_path):
    path = tmp_path / "log.mcap"
    w = LogWriter(path)
    for i in range(5):
        w.write("/camera/image", _image(i))
    w.close()
    got, error = read_all(path)
    assert error is None and len(got) == 5
    assert all(np.array_equal(m.message.data, _image(i).data) for i, m in enumerate(got))
    assert path.stat().st_size < 5 * 120 * 160 * 3 * 0.6  # 3 bits of noise per byte: zstd must gain
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        channels = make_reader(fh).get_summary().channels
    assert {c.message_encoding for c in channels.values()} == {FRAMES_ZSTD_ENCODING}


def test_a_log_in_the_earlier_plain_encoding_still_reads(tmp_path):
    path = tmp_path / "old.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start()
        sid = w.register_schema("easymocap.Image", "jsonschema", json.dumps(Image.model_json_schema()).encode())
        cid = w.register_channel("/camera/image", FRAMES_ENCODING, sid)
        w.add_message(cid, log_time=1, publish_time=1, sequence=0, data=pack(encode("/camera/image", _image(0))))
        w.finish()
    got, error = read_all(path)
    assert error is None and len(got) == 1 and np.array_equal(got[0].message.data, _image(0).data)
