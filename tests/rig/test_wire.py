"""The wire format: round trips, every malformed branch, and fuzzing that only WireError escapes."""

import os
import socket

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig import wire


def frame_header(shape=(4, 6), dtype="uint8", **extra):
    return {"shape": list(shape), "dtype": dtype, "trigger": -1, "source": "test", "v": 1, "seq": 3, "frame": 7,
            "t": {"exposure": 1, "captured": 2}, **extra}


def pose_header(found=True):
    h = {"v": 1, "seq": 0, "frame": 5, "t": {"exposure": 1}, "found": found, "confidence": 0.9, "reason": ""}
    if found:
        h.update(head=[1.0, 2.0], tail=[3.0, 4.0], heading=0.5, midline=[[0.0, 0.0]] * 21, bones=[0.1] * 8,
                 length=100.0, area=900.0)
    else:
        h.update(head=None, tail=None, heading=None, midline=None, bones=None, length=None, area=None)
    return h


def stimulus_header():
    return {"v": 1, "seq": 0, "frame": 5, "t": {}, "x_mm": 1.0, "y_mm": 2.0, "depth_mm": 0.0, "heading": 0.0,
            "bends": [0.0] * 7, "behaviour": "cruise", "t_show": 10}


def test_frame_round_trip_is_zero_copy_on_send():
    pixels = np.arange(24, dtype=np.uint8).reshape(4, 6)
    parts = wire.encode("frame", frame_header(), pixels)
    assert parts[2] is pixels  # the pixel buffer itself, not a copy
    msg = wire.decode(parts)
    assert msg.topic == "frame" and msg.frame == 7 and msg.seq == 3
    np.testing.assert_array_equal(msg.pixels, pixels)


def test_a_frame_in_the_ring_carries_slot_and_gen_and_no_pixels():
    msg = wire.decode(wire.encode("frame", frame_header(slot=3, gen=8, epoch=12)))
    assert msg.pixels is None and (msg.header["slot"], msg.header["gen"], msg.epoch) == (3, 8, 12)
    assert wire.decode(wire.encode("frame", frame_header(), np.zeros((4, 6), np.uint8))).epoch == 0  # none given: 0


def test_only_tcp_endpoints_carry_pixels_inline():
    assert wire.pixels_inline("tcp://127.0.0.1:5555")
    assert not wire.pixels_inline("ipc:///run/vfish/capture.sock")


def test_uint16_frame_round_trip():
    pixels = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000
    msg = wire.decode(wire.encode("frame", frame_header((3, 4), "uint16"), pixels))
    assert msg.pixels.dtype == np.uint16
    np.testing.assert_array_equal(msg.pixels, pixels)


@pytest.mark.parametrize("topic,header", [("pose", pose_header()), ("pose", pose_header(False)), ("stimulus", stimulus_header()),
                                          ("shown", {"v": 1, "seq": 1, "frame": 2, "t": {"shown": 3}, "stimulus_seq": 4, "refresh": 5, "missed": 0}),
                                          ("stats.tracker", {"v": 1, "seq": 1, "frame": -1, "t": {}, "name": "tracker", "pid": 1, "uptime_s": 1.0,
                                                             "rates": {}, "counts": {}, "figures": {}}),
                                          ("control.behaviour", {"v": 1, "seq": 0, "frame": -1, "t": {}, "command": "behaviour", "args": {"name": "court"}})])
def test_small_messages_round_trip(topic, header):
    msg = wire.decode(wire.encode(topic, header))
    assert msg.topic == topic and msg.header == header and msg.pixels is None


def test_encode_does_not_modify_the_callers_header():
    h = pose_header()
    before = repr(h)
    wire.encode("pose", h)
    assert repr(h) == before


def test_numpy_values_are_sent_as_numbers():
    h = pose_header()
    h["bones"] = np.zeros(8)
    h["heading"] = np.float64(0.25)
    msg = wire.decode(wire.encode("pose", h))
    assert msg.header["bones"] == [0.0] * 8 and msg.header["heading"] == 0.25


def _parts(topic, header, *buffers):
    return [topic.encode(), msgpack.packb(header), *buffers]


@pytest.mark.parametrize("parts,match", [
    (["frame"], "at least 2 parts"),
    ([b"frame"], "at least 2 parts"),
    ([b"\xff\xfe", b"x"], "topic: not UTF-8"),
    ([b"nonsense", msgpack.packb({})], "unknown topic"),
    ([b"pose", b"\xc1\xc1"], "not valid msgpack"),
    ([b"pose", msgpack.packb([1, 2])], "header: expected a map"),
    (_parts("pose", {**pose_header(), "v": 99}), "unknown schema version"),
    (_parts("pose", {**pose_header(), "seq": -1}), "seq: expected a non-negative integer"),
    (_parts("pose", {**pose_header(), "frame": "7"}), "frame: expected an integer"),
    (_parts("pose", {**pose_header(), "t": {"exposure": 1.5}}), "t: expected integer nanoseconds"),
    (_parts("pose", {**pose_header(), "confidence": 2.0}), r"confidence: expected a number in \[0, 1\]"),
    (_parts("pose", {**pose_header(), "head": [1.0]}), "head: expected 2 values"),
    (_parts("pose", {**pose_header(False), "head": [1.0, 2.0]}), "head: expected null when found is false"),
    (_parts("pose", {**pose_header(), "bones": ["a"]}), "bones: expected finite numbers"),
    (_parts("pose", pose_header(), b"extra"), "pose: expected no buffers"),
    (_parts("stimulus", {**stimulus_header(), "t_show": 1.0}), "t_show: expected integer nanoseconds"),
    (_parts("stimulus", {**stimulus_header(), "bends": "x"}), "bends: expected a list of numbers"),
    (_parts("frame", frame_header()), r"expected 1 pixel buffer \(or slot and gen\), got 0"),
    (_parts("frame", frame_header(), b"\0" * 23), "buffer has 23 bytes, shape x dtype needs 24"),
    (_parts("frame", frame_header(slot=1, gen=3)), "gen: expected a positive even integer"),
    (_parts("frame", frame_header(slot=-1, gen=2)), "slot: expected a non-negative integer"),
    (_parts("frame", frame_header(gen=2)), "slot: expected a non-negative integer"),
    (_parts("frame", frame_header(slot=0, gen=2), b"\0" * 24), "expected no pixel buffer with slot and gen, got 1"),
    (_parts("frame", frame_header(epoch="x"), b"\0" * 24), "epoch: expected an integer"),
    (_parts("frame", frame_header(dtype="float32"), b"\0" * 96), "dtype: expected one of"),
    (_parts("frame", frame_header(shape=(0, 6)), b""), "shape: expected"),
])
def test_malformed_messages_raise_wire_error_with_reason(parts, match):
    with pytest.raises(wire.WireError, match=match):
        wire.decode(parts)


def test_encode_refuses_bad_headers():
    with pytest.raises(wire.WireError, match="unknown topic"):
        wire.encode("bogus", {})
    with pytest.raises(wire.WireError, match="found: expected true or false"):
        wire.encode("pose", {**pose_header(), "found": 1})
    with pytest.raises(wire.WireError, match="cannot be encoded"):
        wire.encode("pose", {**pose_header(), "reason": object()}, check=False)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.binary(max_size=64), max_size=5))
def test_random_bytes_only_ever_raise_wire_error(parts):
    try:
        wire.decode(parts)
    except wire.WireError:
        pass


_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=True) | st.text(max_size=8) | st.binary(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=12,
)


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(["frame", "pose", "stimulus", "shown", "stats.x", "control.y"]),
       st.sampled_from(["v", "seq", "frame", "t", "shape", "dtype", "found", "midline", "bones", "bends", "head", "name", "counts"]),
       _values, st.integers(0, 3))
def test_mutated_messages_only_ever_raise_wire_error(topic, key, value, n_buffers):
    base = {"frame": frame_header(), "pose": pose_header(), "stimulus": stimulus_header()}.get(topic.split(".")[0], pose_header())
    header = {**base, key: value}
    try:
        packed = msgpack.packb(header)
    except (TypeError, ValueError, OverflowError):
        return
    try:
        msg = wire.decode([topic.encode(), packed] + [b"\0" * 24] * n_buffers)
    except wire.WireError:
        return
    assert msg.topic == topic


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 60), st.binary(min_size=1, max_size=4))
def test_truncated_or_corrupted_header_bytes_only_raise_wire_error(cut, junk):
    packed = msgpack.packb(pose_header())
    corrupted = packed[:cut] + junk + packed[cut + len(junk):]
    try:
        wire.decode([b"pose", corrupted])
    except wire.WireError:
        pass


@pytest.mark.parametrize("endpoint", ["ipc:///tmp/x.sock", "tcp://127.0.0.1:5555", "tcp://localhost:1", "tcp://[::1]:5"])
def test_local_endpoints_are_accepted(endpoint):
    assert wire.check_endpoint(endpoint) == endpoint


@pytest.mark.parametrize("endpoint", ["tcp://0.0.0.0:5555", "tcp://192.168.1.5:1", "tcp://*:1"])
def test_remote_endpoints_need_allow_remote(endpoint, caplog):
    with pytest.raises(wire.WireError, match="allow_remote"):
        wire.check_endpoint(endpoint)
    assert wire.check_endpoint(endpoint, allow_remote=True) == endpoint
    assert "reachable from other machines" in caplog.text


def test_unknown_scheme_is_refused():
    with pytest.raises(wire.WireError, match="expected ipc://PATH or tcp://HOST:PORT"):
        wire.check_endpoint("udp://1.2.3.4:5")


def test_topic_counter_counts_gaps_and_restarts():
    c = wire.TopicCounter()
    for seq in (5, 6, 9, 10, 0, 1):
        c.count(seq)
    assert (c.received, c.skipped, c.restarts, c.first_seq) == (6, 2, 1, 5)


def test_publisher_refuses_pixels_that_do_not_match_the_header(tmp_path):
    pub = wire.Publisher(f"ipc://{tmp_path}/p.sock")
    try:
        with pytest.raises(wire.WireError, match=r"header says \[4, 6\] uint8, pixels are \[4, 6\] uint16"):
            pub.publish("frame", {"shape": [4, 6], "dtype": "uint8", "trigger": -1, "source": "t"}, 0, {}, np.zeros((4, 6), np.uint16))
    finally:
        pub.close()


def test_a_second_publisher_on_an_ipc_path_is_refused_and_the_first_keeps_its_socket(tmp_path):
    endpoint = f"ipc://{tmp_path}/tracker.sock"
    first = wire.Publisher(endpoint)
    try:
        with pytest.raises(wire.WireError, match=rf"cannot bind {endpoint}: another process \(pid {os.getpid()}\) publishes there; "
                                                 r"is a second rig running with the same \[rig\] runtime_dir\?"):
            wire.Publisher(endpoint)
        # the refused one neither replaced nor removed the first one's socket: a subscriber still gets its messages
        assert (tmp_path / "tracker.sock").exists()
        sub = wire.NewestSubscriber([endpoint], ["frame"])
        try:
            assert first.wait_for_subscribers("frame", 1, timeout_s=5.0)
            first.publish("frame", {"shape": [2, 3], "dtype": "uint8", "trigger": -1, "source": "t"}, 3, {"captured": 1},
                          np.zeros((2, 3), np.uint8))
            msg = sub.receive_newest(timeout_ms=2000)
            assert msg is not None and msg.frame == 3
        finally:
            sub.close()
    finally:
        first.close()
    assert not (tmp_path / "tracker.sock").exists()
    again = wire.Publisher(endpoint)  # the lock went with the first publisher
    again.close()


def test_a_lock_file_left_by_a_dead_rig_does_not_block_the_endpoint(tmp_path):
    (tmp_path / "capture.sock.lock").write_text("999999\n")
    (tmp_path / "capture.sock").write_text("")  # a stale socket file
    pub = wire.Publisher(f"ipc://{tmp_path}/capture.sock")
    try:
        assert (tmp_path / "capture.sock.lock").read_text() == f"{os.getpid()}\n"
    finally:
        pub.close()


def test_tcp_publishers_take_no_lock():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    pub = wire.Publisher(f"tcp://127.0.0.1:{port}")
    try:
        assert pub._lock is None
    finally:
        pub.close()
