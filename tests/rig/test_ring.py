"""The frame ring: pixels out as they went in, torn reads refused, readers that leave it alone, stale
rings cleaned up."""

import os
import queue
import signal
import subprocess
import sys
import threading
import uuid

import numpy as np
import pytest

from rig import ring

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture
def name():
    n = f"vfish-test-{uuid.uuid4().hex[:12]}"
    yield n
    ring.unlink(n)


def frame(i, shape=(6, 10), dtype=np.uint8):
    return (np.arange(np.prod(shape)).reshape(shape) + i).astype(dtype)


def header(slot, gen, epoch=5, shape=(6, 10), dtype="uint8"):
    return {"slot": slot, "gen": gen, "epoch": epoch, "shape": list(shape), "dtype": dtype}


def test_a_frame_reads_back_as_written_as_a_copy_of_its_own(name):
    writer = ring.FrameRing(name, 4, (6, 10), np.uint16, epoch=5)
    reader = ring.RingReader(name)
    try:
        px = frame(1000, dtype=np.uint16)
        slot, gen = writer.write(px)
        assert (slot, gen) == (0, 2)
        got = reader.read(header(slot, gen, dtype="uint16"))
        np.testing.assert_array_equal(got, px)
        assert got.dtype == np.uint16 and not got.flags.writeable
        for i in range(4):  # the ring goes round: slot 0 is written again, gen 4
            writer.write(frame(i, dtype=np.uint16))
        np.testing.assert_array_equal(got, px)  # the copy is the reader's own
        assert reader.read(header(0, 4, dtype="uint16")) is not None
        assert (reader.dropped, reader.missing) == (0, 0)
    finally:
        reader.close()
        writer.close()


def test_a_slot_rewritten_before_the_read_is_a_dropped_frame(name):
    writer = ring.FrameRing(name, 2, (6, 10), np.uint8, epoch=5)
    reader = ring.RingReader(name)
    try:
        slot, gen = writer.write(frame(0))
        writer.write(frame(1))
        writer.write(frame(2))  # slot 0 again: the message for frame 0 is too late
        assert reader.read(header(slot, gen)) is None
        assert (reader.dropped, reader.missing) == (1, 0)
    finally:
        reader.close()
        writer.close()


def test_a_slot_rewritten_while_it_is_copied_out_is_a_dropped_frame_not_torn_pixels(name, monkeypatch):
    writer = ring.FrameRing(name, 2, (6, 10), np.uint8, epoch=5)
    reader = ring.RingReader(name)
    real_copy = ring._copy_out

    def overtaken(dst, src):
        dst[:3] = src[:3]  # half of the old frame is out
        writer.write(frame(50))
        writer.write(frame(60))  # slot 0 rewritten under the reader
        real_copy(dst[3:], src[3:])

    try:
        slot, gen = writer.write(frame(0))
        monkeypatch.setattr(ring, "_copy_out", overtaken)
        assert reader.read(header(slot, gen)) is None
        assert reader.dropped == 1
        monkeypatch.setattr(ring, "_copy_out", real_copy)
        np.testing.assert_array_equal(reader.read(header(0, 4)), frame(60))  # the next read is whole
    finally:
        reader.close()
        writer.close()


def test_a_frame_of_another_epoch_or_shape_or_ring_is_missing_not_read(name):
    writer = ring.FrameRing(name, 2, (6, 10), np.uint8, epoch=5)
    reader = ring.RingReader(name)
    try:
        slot, gen = writer.write(frame(0))
        assert reader.read(header(slot, gen, epoch=4)) is None
        assert "holds epoch 5, the frame is of epoch 4" in reader.last_error
        assert reader.read(header(slot, gen, shape=(6, 11))) is None
        assert reader.read(header(7, gen)) is None
        assert reader.missing == 3 and reader.dropped == 0
        assert ring.RingReader(name + "-none").read(header(0, 2)) is None
    finally:
        reader.close()
        writer.close()


def test_a_restarted_capture_makes_a_new_ring_and_readers_follow_its_epoch(name):
    first = ring.FrameRing(name, 2, (6, 10), np.uint8, epoch=5)
    reader = ring.RingReader(name)
    slot, gen = first.write(frame(0))
    assert reader.read(header(slot, gen)) is not None
    first.close()
    second = ring.FrameRing(name, 2, (6, 10), np.uint8, epoch=9)
    try:
        slot, gen = second.write(frame(7))
        np.testing.assert_array_equal(reader.read(header(slot, gen, epoch=9)), frame(7))
    finally:
        reader.close()
        second.close()


def test_an_announced_frame_is_copied_right_behind_the_writer(name, monkeypatch):
    """The frame message goes out once the slot is marked, before the pixels; a reader that gets it
    early copies each chunk as the writer finishes it, and ends with the whole frame."""
    monkeypatch.setattr(ring, "CHUNK_BYTES", 16)  # a 6x10 uint8 frame in 4 chunks
    writer = ring.FrameRing(name, 2, (6, 10), np.uint8, epoch=5)
    reader = ring.RingReader(name)
    announced, reader_waits = queue.Queue(), threading.Event()
    real_pause, real_copy = ring._pause, ring._copy_out
    copies = []

    def pause(idle):
        reader_waits.set()
        real_pause(idle)

    def copy(dst, src):
        copies.append(dst.size)
        real_copy(dst, src)

    def announce(slot, gen):
        announced.put((slot, gen))
        assert reader_waits.wait(10)  # the reader has the message and waits for the pixels

    monkeypatch.setattr(ring, "_pause", pause)
    monkeypatch.setattr(ring, "_copy_out", copy)
    try:
        writer.write(frame(0))  # slot 0, gen 2
        # the slot's generation is 3 (being written) when the second lap's message arrives
        written = threading.Thread(target=writer.write, args=(frame(0),), kwargs={"announce": announce})
        written.start()
        slot, gen = announced.get(timeout=10)
        assert (slot, gen) == (1, 2)
        got = reader.read(header(slot, gen))
        written.join(10)
        np.testing.assert_array_equal(got, frame(0))
        assert sum(copies) == 60 and (reader.dropped, reader.missing) == (0, 0)
    finally:
        reader.close()
        writer.close()


def test_an_announced_frame_whose_writer_stalls_is_a_dropped_frame(name, monkeypatch):
    monkeypatch.setattr(ring, "WAIT_S", 0.01)
    writer = ring.FrameRing(name, 2, (6, 10), np.uint8, epoch=5)
    reader = ring.RingReader(name)
    got = []
    try:  # the reader runs inside the announce: the writer cannot go on until it gives up
        slot, gen = writer.write(frame(0), announce=lambda slot, gen: got.append(reader.read(header(slot, gen))))
        assert got == [None] and (reader.dropped, reader.missing) == (1, 0)
        np.testing.assert_array_equal(reader.read(header(slot, gen)), frame(0))  # once written, it reads whole
    finally:
        reader.close()
        writer.close()


def test_a_frame_in_place_is_its_slot_until_the_writer_laps_it(name):
    """view() gives the slot itself, read-only, no copy; held() says whether the frame is still there
    after its use, and counts a dropped frame when capture rewrote it meanwhile."""
    writer = ring.FrameRing(name, 2, (6, 10), np.uint8, epoch=5)
    reader = ring.RingReader(name)
    try:
        slot, gen = writer.write(frame(0))
        got = reader.view(header(slot, gen))
        np.testing.assert_array_equal(got, frame(0))
        assert not got.flags.writeable and not got.flags.owndata
        assert reader.held(header(slot, gen)) and reader.dropped == 0
        writer.write(frame(1))
        assert reader.held(header(slot, gen))  # the other slot: frame 0 is still there
        writer.write(frame(2))  # slot 0 again, under the reader's view
        np.testing.assert_array_equal(got, frame(2))  # the view is the slot: it changed with it
        assert not reader.held(header(slot, gen)) and reader.dropped == 1
        assert reader.view(header(slot, gen)) is None and reader.dropped == 2  # too late for it at all
        assert reader.view(header(slot, gen, epoch=4)) is None and reader.missing == 1
        assert not reader.held(header(0, 6, epoch=4))  # a view of another ring is never held
    finally:
        del got
        reader.close()
        writer.close()


def test_a_frame_in_place_waits_for_an_announced_frame_to_be_written(name, monkeypatch):
    """An announced frame (slot still odd) is given out only once the writer has finished it; a writer
    that stalls past WAIT_S makes it a dropped frame."""
    writer = ring.FrameRing(name, 2, (6, 10), np.uint8, epoch=5)
    reader = ring.RingReader(name)
    waits = []
    real_pause = ring._pause

    def pause(idle):
        waits.append(idle)
        if len(waits) == 3:  # the writer finishes frame 1 after the reader's third wait
            writer._gens[0] += 1
        real_pause(idle)

    try:
        writer.write(frame(0))
        writer._gens[0] += 1  # frame 1 announced into slot 0: gen 3, its message says 4
        writer._views[0][:] = frame(1)
        monkeypatch.setattr(ring, "_pause", pause)
        got = reader.view(header(0, 4))
        assert waits == [1, 2, 3]
        np.testing.assert_array_equal(got, frame(1))
        writer._gens[0] += 1  # frame 2 announced, never finished
        monkeypatch.setattr(ring, "WAIT_S", 0.01)
        assert reader.view(header(0, 6)) is None and reader.dropped == 1
        del got
    finally:
        reader.close()
        writer.close()


def test_a_slot_handed_to_the_camera_stays_its_own_until_a_frame_is_in(name):
    """A read that has no frame yet leaves the slot it was handed for the next read: the ring does not
    advance, and the slot is marked as being written (a reader of its old frame drops that one)."""
    writer = ring.FrameRing(name, 3, (4, 5), np.uint8, epoch=2)
    reader = ring.RingReader(name)
    try:
        slot, gen = writer.write(np.full((4, 5), 7, np.uint8))
        first = writer.slot_to_fill()
        assert writer.slot_to_fill() is first  # no frame came: the same slot again
        first[:] = 9
        assert writer.filled() == (1, 2)
        again = writer.slot_to_fill()  # slot 2, then round to slot 0
        again[:] = 11
        assert writer.filled() == (2, 2)
        writer.slot_to_fill()[:] = 13  # slot 0 handed out: frame 0's slot is being rewritten
        assert reader.read({"slot": slot, "gen": gen, "epoch": 2, "shape": [4, 5], "dtype": "uint8"}) is None
        assert writer.write(np.full((4, 5), 15, np.uint8)) == (0, 4)  # a copied frame takes the slot handed out
        got = reader.read({"slot": 0, "gen": 4, "epoch": 2, "shape": [4, 5], "dtype": "uint8"})
        assert got is not None and int(got[0, 0]) == 15
        assert int(reader.read({"slot": 1, "gen": 2, "epoch": 2, "shape": [4, 5], "dtype": "uint8"})[0, 0]) == 9
        with pytest.raises(ring.RingError, match="filled\\(\\) without a slot_to_fill"):
            writer.filled()
    finally:
        reader.close()
        writer.close()


def test_a_new_ring_is_mapped_with_its_pages_in_place(name):
    """The first lap of a ring takes no page fault per 4 kB written (320 a 1280x1024 frame), nor does a
    reader's first read: both mappings are populated when they are made."""
    import resource

    px = np.full((1024, 1280), 7, np.uint8)

    def faults():
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt

    writer = ring.FrameRing(name, 3, px.shape, np.uint8, epoch=5)
    reader = ring.RingReader(name)
    try:
        before = faults()
        written = [writer.write(px) for _ in range(3)]
        assert faults() - before < 30
        view = reader.view(header(*written[0], shape=px.shape))  # attaches here
        before = faults()
        assert int(view[::64, ::64].sum()) == 7 * 16 * 20
        assert faults() - before < 10
        del view
    finally:
        reader.close()
        writer.close()


READER = """
import sys
sys.path.insert(0, {root!r})
from rig import ring
r = ring.RingReader({name!r})
px = r.read({{"slot": 0, "gen": 2, "epoch": 5, "shape": [6, 10], "dtype": "uint8"}})
print(int(px.sum()))
"""


def test_a_reader_that_exits_leaves_the_ring_alone(name):
    """A reader process (a tracker that is restarted) attaches without Python's resource tracker, which on
    Python 3.11 unlinks a shared-memory segment when any process that attached it exits."""
    writer = ring.FrameRing(name, 2, (6, 10), np.uint8, epoch=5)
    try:
        writer.write(frame(0))
        for _ in range(2):
            run = subprocess.run([sys.executable, "-c", READER.format(root=ROOT, name=name)], capture_output=True, text=True,
                                 timeout=60)
            assert run.returncode == 0 and run.stdout.strip() == str(int(frame(0).sum())), run.stderr
            assert "leaked" not in run.stderr
        assert ring.exists(name)
        slot, gen = writer.write(frame(1))
        np.testing.assert_array_equal(ring.RingReader(name).read(header(slot, gen)), frame(1))
    finally:
        writer.close()
    assert not ring.exists(name)  # a clean close unlinks it


KILLED_WRITER = """
import os, signal, sys
sys.path.insert(0, {root!r})
import numpy as np
from rig import ring
w = ring.FrameRing({name!r}, 3, (6, 10), np.uint8, epoch=1)
w.write(np.ones((6, 10), np.uint8))
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_ring_left_by_a_killed_capture_is_unlinked_by_the_next_start(name):
    run = subprocess.run([sys.executable, "-c", KILLED_WRITER.format(root=ROOT, name=name)], capture_output=True, text=True, timeout=60)
    assert run.returncode == -signal.SIGKILL, run.stderr
    assert ring.exists(name)  # nothing cleaned up after the SIGKILL
    writer = ring.FrameRing(name, 2, (4, 4), np.uint8, epoch=2)  # the next start: a ring of its own
    try:
        slot, gen = writer.write(np.full((4, 4), 3, np.uint8))
        got = ring.RingReader(name).read({"slot": slot, "gen": gen, "epoch": 2, "shape": [4, 4], "dtype": "uint8"})
        assert got is not None and got.sum() == 48
    finally:
        writer.close()
    subprocess.run([sys.executable, "-c", KILLED_WRITER.format(root=ROOT, name=name)], capture_output=True, timeout=60)
    assert ring.unlink(name) and not ring.exists(name)  # what the launcher does after a rig stops
    assert not ring.unlink(name)


def test_ring_names_are_one_per_runtime_directory(tmp_path):
    a, b = ring.ring_name(tmp_path / "a"), ring.ring_name(tmp_path / "b")
    assert a != b and a == ring.ring_name(str(tmp_path / "a")) and "/" not in a and a.startswith("vfish-")


def test_the_ring_holds_more_frames_than_the_sockets(name):
    assert ring.slots_for(4) == 12 and ring.slots_for(1) == 8
    with pytest.raises(ValueError, match="slots: expected 2 to"):
        ring.FrameRing(name, 1, (4, 4), np.uint8, epoch=1)
    writer = ring.FrameRing(name, 2, (4, 4), np.uint8, epoch=1)
    try:
        with pytest.raises(ring.RingError, match=r"a uint8 frame of \[4, 5\] does not fit slots of uint8 \[4, 4\]"):
            writer.write(np.zeros((4, 5), np.uint8))
    finally:
        writer.close()
