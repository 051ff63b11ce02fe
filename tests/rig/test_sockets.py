"""Publisher and newest-only subscriber over real ipc sockets."""

import contextlib
import threading
import time

import numpy as np
import pytest

from rig import wire
from tests.rig.support import wait_for


@pytest.fixture
def endpoint(tmp_path):
    return f"ipc://{tmp_path}/pub.sock"


@contextlib.contextmanager
def connected(endpoint, topic, hwm=4):
    """A publisher and a newest-only subscriber to ``topic``, connected (the subscription seen), closed after."""
    pub = wire.Publisher(endpoint, hwm=hwm)
    sub = wire.NewestSubscriber([endpoint], [topic], hwm=hwm)
    try:
        assert pub.wait_for_subscribers(topic, 1, timeout_s=10)
        yield pub, sub
    finally:
        sub.close()
        pub.close()


def _frame_fields(shape):
    return {"shape": list(shape), "dtype": "uint8", "trigger": -1, "source": "test"}


def test_publisher_sees_subscriber_arrive_and_leave(endpoint):
    pub = wire.Publisher(endpoint)
    sub = wire.NewestSubscriber([endpoint], ["frame"])
    try:
        assert pub.wait_for_subscribers("frame", 1, timeout_s=10)
        assert pub.subscribers("pose") == 0
        sub.close()
        assert wait_for(lambda: pub.subscribers("frame") == 0)
    finally:
        pub.close()


def test_newest_subscriber_keeps_newest_and_counts_skips_exactly(endpoint):
    with connected(endpoint, "frame", hwm=1000) as (pub, sub):
        pixels = np.zeros((8, 8), np.uint8)
        for i in range(10):
            pub.publish("frame", _frame_fields(pixels.shape), frame=i, t={"captured": i}, pixels=pixels)
        got = []
        assert wait_for(lambda: (m := sub.receive_newest(10)) is not None and got.append(m) is None and m.frame == 9)
        # each receive returned the newest waiting; every one before it is counted as skipped
        c = sub.counters["frame"]
        assert (c.first_seq, c.last_seq) == (0, 9)
        assert c.received == len(got) and c.received + c.skipped == 10
        assert len(got) < 10 or c.skipped == 0
        for i in range(10, 13):
            pub.publish("frame", _frame_fields(pixels.shape), frame=i, t={}, pixels=pixels)
        assert wait_for(lambda: (m := sub.receive_newest(10)) is not None and m.frame == 12)
        assert c.received + c.skipped == c.last_seq - c.first_seq + 1 == 13

def test_receive_latest_works_through_a_short_backlog_in_order_and_counts_the_rest(endpoint):
    with connected(endpoint, "frame", hwm=1000) as (pub, sub):
        pixels = np.zeros((8, 8), np.uint8)
        for i in range(20):
            pub.publish("frame", _frame_fields(pixels.shape), frame=i, t={}, pixels=pixels)
        batches = []
        assert wait_for(lambda: (b := sub.receive_latest(10, limit=3)) and batches.append(b) is None and b[-1].frame == 19)
        frames = [m.frame for b in batches for m in b]
        assert all(1 <= len(b) <= 3 for b in batches)
        assert frames == sorted(frames) and len(set(frames)) == len(frames)
        c = sub.counters["frame"]
        assert c.received == len(frames) and c.received + c.skipped == 20
        # a limit that holds the whole backlog skips nothing
        for i in range(20, 25):
            pub.publish("frame", _frame_fields(pixels.shape), frame=i, t={}, pixels=pixels)
        more = []
        assert wait_for(lambda: more.extend(m.frame for m in sub.receive_latest(10, limit=100)) is None and more[-1:] == [24])
        assert more == [20, 21, 22, 23, 24]
        assert c.received + c.skipped == 25

def test_frame_publish_takes_numpy_scalars_and_refuses_pixels_unlike_the_header(endpoint):
    with connected(endpoint, "frame") as (pub, sub):
        pixels = np.arange(12, dtype=np.uint16).reshape(3, 4)
        fields = {"shape": [np.int64(3), 4], "dtype": "uint16", "trigger": np.int32(-1), "source": "test"}
        pub.publish("frame", fields, frame=np.int64(5), t={"captured": 7}, pixels=pixels)
        got = []
        assert wait_for(lambda: (m := sub.receive_newest(10)) is not None and got.append(m) is None)
        m = got[0]
        assert m.frame == 5 and m.header["trigger"] == -1 and m.pixels.dtype == np.uint16
        np.testing.assert_array_equal(m.pixels, pixels)
        swapped = pixels.astype(">u2")  # same values, other byte order: not what "uint16" means on the wire
        with pytest.raises(wire.WireError, match="pixels are"):
            pub.publish("frame", fields, frame=6, t={}, pixels=swapped)
        with pytest.raises(wire.WireError, match="pixels are"):
            pub.publish("frame", {**fields, "shape": [4, 3]}, frame=6, t={}, pixels=pixels)
        assert wire.dtype_name(pixels.dtype) == "uint16" and wire.dtype_name(swapped.dtype) == ">u2"

def test_malformed_message_is_counted_and_dropped(endpoint):
    with connected(endpoint, "pose") as (pub, sub):
        pub.send_parts([b"pose", b"\xc1 not msgpack"])
        assert wait_for(lambda: sub.receive_newest(10) is None and sub.errors == 1)
        assert "not valid msgpack" in sub.last_error

def test_slowed_subscriber_has_bounded_queue_and_exact_accounting(endpoint):
    """A subscriber that is deliberately slow: the publisher never blocks, memory stays bounded by the
    high-water marks, and received + skipped equals the span of sequence numbers it saw."""
    pixels = np.zeros((256, 256), np.uint8)
    with connected(endpoint, "frame", hwm=4) as (pub, sub):
        stop = threading.Event()

        def produce():
            for i in range(300):
                pub.publish("frame", _frame_fields(pixels.shape), frame=i, t={}, pixels=pixels)
                time.sleep(0.001)
            stop.set()

        t = threading.Thread(target=produce)
        t0 = time.monotonic()
        t.start()
        processed = 0
        while not (stop.is_set() and sub.receive_newest(200) is None):
            if sub.receive_newest(20) is not None:
                processed += 1
                time.sleep(0.02)  # the slow consumer
        t.join()
        c = sub.counters["frame"]
        assert c.received + c.skipped == c.last_seq - c.first_seq + 1
        assert c.skipped > 100  # it could not have kept up
        assert pub.sent == 300  # the publisher never blocked on the slow subscriber
        assert time.monotonic() - t0 < 30

def test_control_message_reaches_subscribers(tmp_path):
    endpoint = f"ipc://{tmp_path}/control.sock"
    sub = wire.Collector([endpoint], ["control."], hwm=100)
    try:
        assert wire.send_control(endpoint, "behaviour", {"name": "court"}, wait_s=10, settle_s=0.05) == 1
        msgs = []
        assert wait_for(lambda: msgs.extend(sub.receive_waiting(10)) or msgs)
        assert msgs[0].header["command"] == "behaviour" and msgs[0].header["args"] == {"name": "court"}
    finally:
        sub.close()


def test_send_control_without_rig_reaches_nobody(tmp_path):
    assert wire.send_control(f"ipc://{tmp_path}/none.sock", "behaviour", {"name": "x"}, wait_s=0.2) == 0


def test_a_frame_in_the_ring_is_published_with_its_slot_and_gen(endpoint):
    with connected(endpoint, "frame", hwm=100) as (pub, sub):
        pub.publish("frame", {**_frame_fields((4, 6)), "slot": 3, "gen": 8}, frame=0, t={"captured": 5}, epoch=2)
        pub.publish("frame", {**_frame_fields((4, 6)), "slot": np.int64(4), "gen": np.uint64(10)}, frame=1, t={"captured": 6}, epoch=2)
        got = []
        assert wait_for(lambda: got.extend(sub.receive_latest(10, limit=2)) is None and len(got) >= 2)
        assert [(m.frame, m.header["slot"], m.header["gen"], m.epoch, m.pixels) for m in got] == [(0, 3, 8, 2, None), (1, 4, 10, 2, None)]
        assert sub.errors == 0
