"""Publisher/Subscriber over real ZeroMQ ipc sockets, in one process."""

import time

import numpy as np
import pytest
import zmq

from graph.transport import Publisher, Subscriber
from messages import Header, Image

DEADLINE_S = 30.0  # every wait in this file ends: a transport that hangs fails here, it does not hang CI


@pytest.fixture
def endpoints(tmp_path):
    return {"reliable": f"ipc://{tmp_path}/r", "latest": f"ipc://{tmp_path}/l"}


def img(seq: int) -> Image:
    return Image(header=Header(seq=seq, stamp_ns=seq), data=np.full((48, 64, 3), seq % 256, np.uint8))


def publisher(endpoints, ctx=None):
    """A publisher whose blocking sends give up (raise Stopped) once the test's deadline has passed."""
    deadline = time.monotonic() + DEADLINE_S
    return Publisher("/t", endpoints, ctx or zmq.Context.instance(), should_stop=lambda: time.monotonic() > deadline)


def pair(endpoints, delivery):
    ctx = zmq.Context.instance()
    pub = publisher(endpoints, ctx)
    sub = Subscriber("in", "/t", [endpoints[delivery]], delivery, ctx, Image)
    assert pub.wait_for_subscribers({delivery: 1}, 5.0)
    return pub, sub


def drain(sub, until_eos=True, timeout=10.0):
    got = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not (until_eos and sub.ended):
        if sub.socket.poll(50):
            got += [e.message.header.seq for e in sub.receive() if e.message is not None]
        elif not until_eos:
            break
    return got


def publish_in_background(pub, make, n):
    """`make(0..n-1)` published as fast as possible from a thread, then end of stream. The thread is a
    daemon: one stuck in a send cannot keep the test process alive."""
    import threading

    def produce():
        for i in range(n):
            pub.publish(make(i))
        pub.end_of_stream()

    t = threading.Thread(target=produce, daemon=True)
    t.start()
    return t


def join(t, timeout=DEADLINE_S):
    t.join(timeout)
    assert not t.is_alive(), f"thread {t.name} still running after {timeout:.0f} s"


def produce_and_read_slowly(pub, sub, make, n, delay_s, slow_for=None):
    """`n` messages published as fast as possible from a thread; read here, sleeping `delay_s` after each of
    the first `slow_for` (all by default). Returns the messages read."""
    t = publish_in_background(pub, make, n)
    got = []
    deadline = time.monotonic() + DEADLINE_S
    while not sub.ended:
        assert time.monotonic() < deadline, f"no end of stream after {DEADLINE_S:.0f} s ({len(got)} of {n} read)"
        if sub.socket.poll(100):
            for e in sub.receive():
                if e.message is not None:
                    got.append(e.message)
                    if slow_for is None or len(got) < slow_for:
                        time.sleep(delay_s)
    join(t)
    return got


def test_reliable_delivers_everything_in_order_to_a_slow_subscriber(endpoints):
    pub, sub = pair(endpoints, "reliable")
    got = produce_and_read_slowly(pub, sub, img, 300, 0.005, slow_for=40)  # slow at first: the publisher
    assert [m.header.seq for m in got] == list(range(300))  # must wait, not drop
    assert pub.waited_s > 0  # back-pressure happened
    pub.close(), sub.close()


def test_a_sample_counts_as_published_once_sent(endpoints):
    """The heartbeat reads `last_seq` from another thread to tell the watchdog what readers have yet to take: a
    sample still being sent (a node frozen mid-send, as SIGSTOP does) must not count, or its reader reads as
    stalled with an input waiting that never comes (the watchdog test named components beside a stopped
    segment)."""
    pub, sub = pair(endpoints, "reliable")
    seen_during_send = []
    send = pub._send

    def watched(*args, **kwargs):
        seen_during_send.append(pub.last_seq)
        send(*args, **kwargs)

    pub._send = watched
    pub.publish(img(7))
    pub.publish(img(8))
    assert seen_during_send == [-1, 7] and pub.last_seq == 8
    assert drain(sub, until_eos=False, timeout=2.0) == [7, 8]
    pub.close(), sub.close()


def test_latest_keeps_only_the_newest(endpoints):
    pub, sub = pair(endpoints, "latest")
    for i in range(50):
        pub.publish(img(i))
    time.sleep(0.2)
    got = drain(sub, until_eos=False, timeout=0.3)
    assert got == [49]  # the newest, not a backlog
    assert sub.dropped == 49
    pub.end_of_stream()
    drain(sub)
    assert sub.ended  # EOS is never dropped, even on the lossy socket
    pub.close(), sub.close()


def test_malformed_message_is_counted_not_raised(endpoints):
    pub, sub = pair(endpoints, "reliable")
    raw = pub.sockets["reliable"]
    raw.send_multipart([b"/t"])
    raw.send_multipart([b"/t", b"garbage"])
    pub.publish(img(7))
    pub.end_of_stream()
    got = drain(sub)
    assert got == [7] and sub.rejected == 2 and "unreadable" in sub.last_error
    pub.close(), sub.close()


def test_readiness_barrier_times_out_without_subscribers(endpoints):
    pub = publisher(endpoints)
    t0 = time.monotonic()
    assert not pub.wait_for_subscribers({"reliable": 1}, 0.3)
    assert time.monotonic() - t0 >= 0.3
    pub.close()


def test_subscriber_leaving_is_seen_by_publisher(endpoints):
    pub, sub = pair(endpoints, "reliable")
    sub.close()
    deadline = time.monotonic() + 5.0
    assert pub.wait_for_unsubscribed(lambda: time.monotonic() > deadline), "the leaving was not seen within 5 s"
    pub.close()


def vga(seq: int) -> Image:
    data = np.zeros((480, 640, 3), np.uint8)
    data[0, 0] = seq % 256
    return Image(header=Header(seq=seq, stamp_ns=seq), data=data)


def test_big_frames_through_shared_memory_reach_a_slow_lossless_reader_intact(endpoints):
    from graph import shm

    pub, sub = pair(endpoints, "reliable")
    assert pub.ring is not None  # ipc on this machine: big buffers go through /dev/shm
    got = produce_and_read_slowly(pub, sub, vga, 400, 0.001)  # the queues fill: the ring must not lap us
    assert all(int(m.data[0, 0, 0]) == m.header.seq % 256 for m in got)
    assert [m.header.seq for m in got] == list(range(400)) and sub.dropped == 0
    ring = pub.ring.path
    assert ring is not None and ring.exists()
    pub.close(), sub.close()
    assert not ring.exists() and not list(shm.SHM_DIR.glob(ring.name.rsplit(".", 1)[0] + ".*"))


def test_a_lapped_shared_memory_slot_reads_as_stale_not_torn():
    from graph import shm
    from messages import encode

    ring, reader = shm.Ring(), shm.Reader()
    try:
        first = ring.put(encode("/t", vga(0)))
        assert shm.Reader.carries(first) and reader.take(first) is not None
        for i in range(1, shm.SLOTS + 1):  # the writer comes round to the same slot
            last = ring.put(encode("/t", vga(i)))
        assert reader.take(first) is None
        assert reader.take(last) is not None
    finally:
        ring.close(), reader.close()


def test_two_lossless_readers_at_different_paces_each_get_every_frame_intact(endpoints):
    ctx = zmq.Context.instance()
    pub = publisher(endpoints, ctx)
    subs = [Subscriber(f"in{k}", "/t", [endpoints["reliable"]], "reliable", ctx, Image) for k in range(2)]
    assert pub.wait_for_subscribers({"reliable": 2}, 5.0)
    n = 200  # many times the ring's slots: the writer must wait for the slower cursor, not lap it
    t = publish_in_background(pub, vga, n)
    got: list[list[int]] = [[], []]
    deadline = time.monotonic() + DEADLINE_S
    held, last_sent, still_since = True, -1, time.monotonic()
    while not all(s.ended for s in subs):
        assert time.monotonic() < deadline, f"no end of stream after {DEADLINE_S:.0f} s ({[len(g) for g in got]})"
        if held:  # the slow reader reads nothing until the writer is stuck on its cursor (whatever the load)
            if pub.sent != last_sent:
                last_sent, still_since = pub.sent, time.monotonic()
            held = pub.sent < n and time.monotonic() - still_since < 0.3
        for k, s in enumerate(subs):
            if k == 0 and held:
                continue
            if not s.ended and s.socket.poll(10):
                for e in s.receive():
                    if e.message is not None:
                        assert int(e.message.data[0, 0, 0]) == e.message.header.seq % 256
                        got[k].append(e.message.header.seq)
                time.sleep(0.002 if k == 0 else 0.0)
    join(t)
    assert got == [list(range(n)), list(range(n))] and subs[0].dropped == subs[1].dropped == 0
    assert pub.waited_s > 0
    pub.close(), [s.close() for s in subs]


def test_a_borrowed_frame_is_a_read_only_view_and_holds_its_slot(endpoints):
    from graph import shm

    ctx = zmq.Context.instance()
    pub = publisher(endpoints, ctx)
    sub = Subscriber("in", "/t", [endpoints["reliable"]], "reliable", ctx, Image, borrow=True)
    assert pub.wait_for_subscribers({"reliable": 1}, 5.0)
    pub.publish(vga(0))
    assert sub.socket.poll(2000)
    (env,) = sub.receive()
    data = env.message.data
    assert not data.flags.writeable  # lent from the ring, not copied: a view of the reader's map of it
    assert any(np.shares_memory(data, np.frombuffer(m, np.uint8)) for m in sub._shm.maps.values())
    assert pub.ring is not None
    for i in range(1, shm.SLOTS):
        assert pub.ring.can_write(1)
        pub.publish(vga(i))
    assert not pub.ring.can_write(1)  # the next write would land on the slot we still read
    assert int(data[0, 0, 0]) == 0
    assert sub.socket.poll(2000)
    (env,) = sub.receive()  # reading the next one gives that slot back
    assert env.message.header.seq == 1 and pub.ring.can_write(1)
    pub.close(), sub.close()


def test_a_writer_out_of_credit_wakes_when_the_reader_moves_on(endpoints):
    import threading

    from graph import shm

    pub, sub = pair(endpoints, "reliable")
    ring = pub.ring
    assert ring is not None
    for i in range(shm.SLOTS):
        pub.publish(vga(i))
    assert sub.socket.poll(2000) and sub.receive()  # registers the reader's cursor: seq 0 read
    pub.publish(vga(shm.SLOTS))  # reuses slot 0, which the reader has passed
    assert not ring.wait_for_credit(1, 0.0)  # slot 1 is still unread
    reader = threading.Timer(0.2, lambda: sub.receive())
    t0 = time.monotonic()
    reader.start()
    assert ring.wait_for_credit(1, 5.0)
    waited = time.monotonic() - t0
    assert 0.15 < waited < 1.0, waited  # woken by the read, long before the timeout
    join(reader)
    pub.close(), sub.close()


def test_a_dead_lossless_reader_does_not_hold_the_writer_and_latest_readers_never_do(endpoints):
    import struct

    from graph import shm

    pub, sub = pair(endpoints, "latest")  # never reads: a lossy reader takes no credit
    ring = pub.ring
    assert ring is not None
    for i in range(3 * shm.SLOTS):
        assert ring.can_write(0)
        pub.publish(vga(i))
    dead = 2**22 + 12345  # above this machine's pid_max: no such process
    struct.pack_into("<QQ", ring._control, 0, dead, 0)  # a reader that registered, then was SIGKILLed
    ring._passed = 0
    assert not ring.can_write(1)
    deadline = time.monotonic() + 2.0
    while not ring.can_write(0) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert ring.can_write(0)  # its entry was freed
    pub.close(), sub.close()


def flat(seq: int) -> Image:
    """A VGA frame whose every byte is its seq (mod 256): a torn read shows as two values."""
    return Image(header=Header(seq=seq, stamp_ns=seq), data=np.full((480, 640, 3), seq % 256, np.uint8))


def test_a_latest_borrower_reads_the_newest_in_place_and_copies_nothing_older(endpoints):
    ctx = zmq.Context.instance()
    pub = publisher(endpoints, ctx)
    sub = Subscriber("in", "/t", [endpoints["latest"]], "latest", ctx, Image, borrow=True)
    assert pub.wait_for_subscribers({"latest": 1}, 5.0)
    for i in range(5):
        pub.publish(flat(i))
    deadline = time.monotonic() + 5.0
    envs = []
    while not envs and time.monotonic() < deadline:
        time.sleep(0.05)  # all five queued before the one read
        envs = sub.receive()
    (env,) = envs
    assert env.message.header.seq == 4 and sub.dropped == 4  # the four before it never opened, counted
    data = env.message.data
    assert not data.flags.writeable and env.lease is not None and env.lease.intact()
    assert any(np.shares_memory(data, np.frombuffer(m, np.uint8)) for m in sub._shm.maps.values())
    assert int(data.min()) == int(data.max()) == 4
    pub.close(), sub.close()


class _Checksum:
    """The node under test: reads its borrowed frame in two halves, publishes what each half held."""

    @staticmethod
    def node(endpoints, out_endpoints, between=None):
        from graph.node import Node, Port

        class Halves(Node):
            inputs = {"frame": Port("/t", Image, borrowed=True)}
            outputs = {"out": Port("/o", Image)}

            def on_frame(self, msg: Image) -> None:
                top = int(msg.data[:240].min()), int(msg.data[:240].max())
                if between is not None:
                    between(msg.header.seq)
                bottom = int(msg.data[240:].min()), int(msg.data[240:].max())
                self.publish("out", Image(header=msg.header, data=np.array([[[*top, *bottom]]], np.uint8)))

        node = Halves({"name": "halves",
                       "inputs": {"frame": {"topic": "/t", "endpoints": [endpoints["latest"]], "delivery": "latest"}},
                       "outputs": {"out": {"topic": "/o", "endpoints": out_endpoints}}})
        node._open()
        return node


def close(node) -> None:
    """What the node's run() would close at the end (its context is the shared one: left open)."""
    for s in node._subs.values():
        s.close()
    for p in node._pubs.values():
        p.close()
    node._control.close(linger=0)
    node._report.close(linger=0)


def handle_next(node, deadline_s=5.0) -> bool:
    """Receive the newest input sample and run the node's handler on it, as the node's loop does."""
    sub = node._subs["frame"]
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        if sub.socket.poll(50):
            for env in sub.receive():
                if env.message is not None:
                    node._handle("frame", node.on_frame, env.message, env.origin_ns, env.live, env.lease)
                    return True
    return False


def test_a_borrowed_latest_sample_lapped_during_its_handler_is_dropped_and_counted_never_published(
        endpoints, tmp_path):
    from graph import shm

    ctx = zmq.Context.instance()
    up = publisher(endpoints, ctx)
    out_eps = {"reliable": f"ipc://{tmp_path}/or", "latest": f"ipc://{tmp_path}/ol"}
    lap = {"at": 1}

    def between(seq: int) -> None:  # the writer comes round to this very slot while the handler reads it
        if seq == lap["at"]:
            for i in range(100, 100 + shm.SLOTS):
                up.publish(flat(i))

    node = _Checksum.node(endpoints, out_eps, between)
    down = Subscriber("check", "/o", [out_eps["reliable"]], "reliable", ctx, Image)
    try:
        assert up.wait_for_subscribers({"latest": 1}, 5.0)
        assert node._pubs["out"].wait_for_subscribers({"reliable": 1}, 5.0)
        for seq in (0, 1):
            up.publish(flat(seq))
            assert handle_next(node)
        published = []
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and len(published) < 2:
            if down.socket.poll(50):
                published += [e.message for e in down.receive() if e.message is not None]
        seqs = [m.header.seq for m in published]
        assert seqs == [0], seqs  # seq 1 was lapped mid-handler: its torn halves (1 and 100) never went out
        assert published[0].data.ravel().tolist() == [0, 0, 0, 0]
        assert node._lapped == 1 and node._subs["frame"].dropped >= 1
        assert node._stats().extra["lapped"] == 1
        assert handle_next(node)  # the newest of the lap, whole, goes out
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and not down.socket.poll(50):
            pass
        (env,) = down.receive()
        n = 100 + shm.SLOTS - 1
        assert env.message.header.seq == n and env.message.data.ravel().tolist() == [n % 256] * 4
    finally:
        down.close(), up.close()
        close(node)


def _flood(endpoint_dir: str, n: int, conn) -> None:
    """Another process: VGA frames to /t as fast as it can, each byte its seq."""
    ctx = zmq.Context.instance()
    pub = Publisher("/t", {"reliable": f"ipc://{endpoint_dir}/r", "latest": f"ipc://{endpoint_dir}/l"}, ctx)
    pub.wait_for_subscribers({"latest": 1}, 10.0)
    conn.send("go")
    for i in range(n):
        pub.publish(flat(i))
    pub.end_of_stream()
    conn.send(pub.sent)
    deadline = time.monotonic() + 10.0
    pub.wait_for_unsubscribed(lambda: time.monotonic() > deadline)
    pub.close()


def test_a_borrowing_latest_reader_under_a_writer_flooding_its_ring_publishes_only_whole_frames(tmp_path):
    import multiprocessing as mp

    from graph import shm

    endpoints = {"reliable": f"ipc://{tmp_path}/r", "latest": f"ipc://{tmp_path}/l"}
    out_eps = {"reliable": f"ipc://{tmp_path}/or", "latest": f"ipc://{tmp_path}/ol"}
    ctx = zmq.Context.instance()

    def slow(seq: int) -> None:  # long enough, now and then, for the writer to go round the ring
        if seq % 7 == 0:
            time.sleep(shm.SLOTS * 0.004)

    node = _Checksum.node(endpoints, out_eps, slow)
    down = Subscriber("check", "/o", [out_eps["reliable"]], "reliable", ctx, Image)
    parent, child = mp.get_context("fork").Pipe()
    writer = mp.get_context("fork").Process(target=_flood, args=(str(tmp_path), 1500, child), daemon=True)
    writer.start()
    try:
        assert node._pubs["out"].wait_for_subscribers({"reliable": 1}, 5.0)
        assert parent.poll(DEADLINE_S) and parent.recv() == "go"
        sub, handled, outputs = node._subs["frame"], 0, []
        deadline = time.monotonic() + DEADLINE_S
        while not sub.ended:
            assert time.monotonic() < deadline, f"no end of stream after {DEADLINE_S:.0f} s"
            if sub.socket.poll(50):
                for env in sub.receive():
                    if env.message is not None:
                        node._handle("frame", node.on_frame, env.message, env.origin_ns, env.live, env.lease)
                        handled += 1
            while down.socket.poll(0):
                outputs += [e.message for e in down.receive() if e.message is not None]
        t_end = time.monotonic() + 2.0
        while len(outputs) < handled - node._lapped and time.monotonic() < t_end:
            if down.socket.poll(50):
                outputs += [e.message for e in down.receive() if e.message is not None]
        assert handled > 0 and len(outputs) == handled - node._lapped  # each published or dropped, counted
        torn = [(m.header.seq, m.data.ravel().tolist()) for m in outputs
                if m.data.ravel().tolist() != [m.header.seq % 256] * 4]
        assert not torn, torn[:5]
    finally:
        writer.join(DEADLINE_S)
        down.close()
        close(node)
