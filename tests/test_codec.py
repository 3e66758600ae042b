import json

import numpy as np
import pytest

from messages import (
    BodyPose,
    CodecError,
    Header,
    Image,
    LabelImage,
    MarkerSet,
    MemberPose,
    decode,
    encode,
    encode_eos,
)


def frame(seq: int = 3) -> Image:
    data = np.arange(480 * 640 * 3, dtype=np.uint32).astype(np.uint8).reshape(480, 640, 3)
    return Image(header=Header(seq=seq, stamp_ns=123), data=data)


def test_image_round_trip_is_zero_copy_and_exact():
    msg = frame()
    frames = encode("/camera/image", msg, origin_ns=99)
    assert len(frames) == 3  # topic, envelope, one buffer
    env = json.loads(frames[1])
    assert "data" not in env["m"] and env["a"][0][2] == [480, 640, 3]
    wire = np.frombuffer(frames[2], np.uint8)
    assert np.shares_memory(wire, msg.data)  # the buffer sent is the image's own memory, not a copy of it
    out = decode(frames, Image)
    assert out.topic == "/camera/image" and out.origin_ns == 99
    assert out.message.header == msg.header
    assert np.array_equal(out.message.data, msg.data)
    assert np.shares_memory(out.message.data, wire)  # a view over the received buffer, not a copy of it
    received = [bytes(f) for f in frames]  # what a socket hands over: buffers of its own
    view = decode(received, Image).message.data
    assert np.shares_memory(view, np.frombuffer(received[2], np.uint8)) and not np.shares_memory(view, msg.data)


def test_structured_messages_round_trip():
    pose = BodyPose(header=Header(seq=1, stamp_ns=2), root=(1.5, 2.5),
                    members=[MemberPose(name="torso", abs_deg=3.0, rel_deg=3.0, conf=0.5)])
    assert decode(encode("/body/pose", pose)).message == pose
    ms = MarkerSet(header=Header(seq=1, stamp_ns=2), width=640, height=480, boxes=[])
    assert decode(encode("/markers", ms)).message == ms


def test_non_finite_numbers_keep_their_value_and_live_marks_the_stream():
    pose = BodyPose(header=Header(seq=1, stamp_ns=2), root=(float("inf"), -float("inf")),
                    members=[MemberPose(name="torso", abs_deg=float("nan"), rel_deg=None, conf=0.5)])
    env = decode(encode("/body/pose", pose, origin_ns=7, live=True), BodyPose)
    assert env.message.root == (float("inf"), -float("inf")) and env.live and env.origin_ns == 7
    assert np.isnan(env.message.members[0].abs_deg) and env.message.members[0].rel_deg is None


def test_end_of_stream_marker():
    env = decode(encode_eos("/markers"))
    assert env.eos and env.topic == "/markers"


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda f: f[:1], "at least 2 frames"),
        (lambda f: [f[0], b"{not json", *f[2:]], "unreadable envelope"),
        (lambda f: [f[0], json.dumps({"t": "Nope", "v": 1, "m": {}, "a": []}).encode()], "unknown message type"),
        (lambda f: [f[0], f[1], b"short"], "needs"),
        (lambda f: [f[0], f[1].replace(b'"v":1', b'"v":7'), *f[2:]], "schema version"),
        (lambda f: [f[0], f[1].replace(b'"seq":3', b'"seq":-3'), *f[2:]], "invalid Image"),
    ],
)
def test_malformed_messages_are_rejected_with_a_reason(mutate, reason):
    frames = [bytes(f) for f in encode("/camera/image", frame())]
    with pytest.raises(CodecError, match=reason):
        decode(mutate(frames), Image)


def test_type_mismatch_and_wrong_dtype_rejected():
    frames = encode("/segment/labels", LabelImage(header=Header(seq=0, stamp_ns=0), colours=["red"],
                                                  data=np.zeros((4, 4), np.uint8)))
    with pytest.raises(CodecError, match="expected Image"):
        decode(frames, Image)
    bad = [frames[0], frames[1].replace(b'"|u1"', b'"<f4"', 1), bytes(16 * 4), *frames[3:]]
    with pytest.raises(CodecError, match="LabelImage"):
        decode(bad, LabelImage)


def test_oversized_message_rejected(monkeypatch):
    import messages.codec as codec

    monkeypatch.setattr(codec, "MAX_MESSAGE_BYTES", 1000)
    with pytest.raises(CodecError, match="exceeds"):
        decode(encode("/camera/image", frame()), Image)
