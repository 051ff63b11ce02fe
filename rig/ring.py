"""Frame pixels through a shared-memory ring: written once by capture, read by whoever needs them.

A camera frame is 1.3 MB; sent through a socket it is copied on both sides and keeps ZeroMQ's I/O
thread busy. On one machine the capture node writes each frame once into a slot of a POSIX
shared-memory segment instead, and the ``frame`` message carries ``slot`` and ``gen`` (ARCHITECTURE.md,
"Frame pixels travel through a shared-memory ring"). A ``tcp://`` endpoint carries the pixels inline.

The segment (``/dev/shm/<name>``, :func:`ring_name`: one per runtime directory)
----------------------------------------------------------------------------------
- a header page: magic ``VFRING1``, the slot count, the layout version, the bytes of a slot, the
  ``epoch`` of the capture start that made it, the writer's pid; then one 64-bit generation counter
  per slot, and one 64-bit progress counter per slot (the chunks of the frame written so far);
- the slots, each a page-aligned run of ``slot_bytes`` (height x width x itemsize of the camera frame).

Generations (a sequence lock per slot): the writer makes a slot's ``gen`` odd before it writes the
pixels and the next even value after, and that even value goes in the message. A reader checks the
slot's ``gen`` against the message's before and after it copies the pixels out: a slot rewritten
meanwhile (the reader was too late, or was overtaken while copying) is a *dropped* frame, counted,
never tracked. The slots outnumber the frames the sockets can hold (:func:`slots_for`), so a reader
that takes the newest message finds its slot intact unless it stalls for a whole ring.

Filled in place: a camera source that can draw into a buffer of its own choosing (the sim camera)
draws the frame straight into the slot (:meth:`FrameRing.slot_to_fill`, then :meth:`FrameRing.filled`),
and the message goes out once it is there: no copy at all.

Announced frames: capture may send the ``frame`` message as soon as the slot is odd, before the pixels
are in (:meth:`FrameRing.write` with ``announce``), so the message travels while the frame is copied.
The writer copies in chunks of about :data:`CHUNK_BYTES` and counts them in the slot's progress
counter; a reader that finds the slot still odd (its gen - 1) copies each chunk once it is written,
right behind the writer, and waits at most :data:`WAIT_S` for the rest (a stalled writer is a dropped
frame). The closing ``gen`` check is the same, so a torn frame is still never returned.

In place: a reader that only reads the pixels once and keeps nothing of them (the tracker) takes
:meth:`RingReader.view`, the slot itself once it is written, instead of a copy, and asks
:meth:`RingReader.held` when it is done: a slot rewritten meanwhile makes what it computed a dropped
frame, counted and never used.

Ownership: the capture node creates the segment at each start (unlinking one of the same name that a
SIGKILLed capture left) and unlinks it on a clean exit; the launcher unlinks what is left after a
rig stops. Readers map the segment read-only and do not register it with Python's resource tracker
(on Python 3.11 ``multiprocessing.shared_memory`` registers every attach, and the tracker unlinks the
segment when that reader exits): :mod:`_posixshmem`, the module under ``multiprocessing.shared_memory``,
opens it, and mmap maps it. A restarted capture makes a new segment under the same name, with a new
epoch: a reader whose mapping holds another epoch than the message maps the name again.

Stores are ordered as the CPU makes them (x86-64: total store order), which the generation check
relies on.
"""

from __future__ import annotations

import hashlib
import math
import mmap
import os
import struct
import time
from pathlib import Path

import _posixshmem
import numpy as np

from rig.errors import VfishError

MAGIC = b"VFRING1\0"
PAGE = 4096
_HEADER = struct.Struct("<8sIIqqq")  # magic, slots, version, slot_bytes, epoch, writer pid
LAYOUT = 2  # 2: a progress counter per slot after the generations
_GENS_AT = 64
MAX_SLOTS = (PAGE - _GENS_AT) // 16
_PROGRESS_AT = _GENS_AT + 8 * MAX_SLOTS
CHUNK_BYTES = 1 << 17  # a chunk stays in the cache between the writer's copy and the reader's
WAIT_S = 0.02  # the longest a reader waits for an announced frame's pixels
# mapped with its pages in place: else the first lap of the ring takes a page fault per 4 kB written
# (about 320 a 1280x1024 frame, on the writer's clock) and the reader's first reads take some too
_POPULATED = mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0)


def chunks_of(slot_bytes: int) -> int:
    """How many chunks the writer copies a slot of ``slot_bytes`` in (and counts in its progress)."""
    return max(1, -(-int(slot_bytes) // CHUNK_BYTES))


class RingError(VfishError):
    """A ring cannot be made or read (no such segment, a malformed one, a frame that does not fit)."""


def ring_name(runtime_dir) -> str:
    """The segment name of the frame ring of the rig whose runtime directory is ``runtime_dir``:
    ``vfish-<hash of the directory>-frame`` (a POSIX shm name holds no slashes)."""
    digest = hashlib.sha1(str(Path(runtime_dir).resolve()).encode()).hexdigest()[:16]
    return f"vfish-{digest}-frame"


def slots_for(hwm: int) -> int:
    """Slots of a ring whose frame messages pass through sockets of high-water mark ``hwm``: more
    than the messages the publisher's and a subscriber's queues hold, plus the one being read and
    the one being written."""
    return min(MAX_SLOTS, max(8, 2 * int(hwm) + 4))


def _stride(slot_bytes: int) -> int:
    return -(-int(slot_bytes) // PAGE) * PAGE


def unlink(name: str) -> bool:
    """Remove the segment ``name`` (a ring left by a SIGKILLed capture); False when there was none.
    Readers that have it mapped keep their mapping."""
    try:
        _posixshmem.shm_unlink("/" + name)
    except FileNotFoundError:
        return False
    return True


def exists(name: str) -> bool:
    """Whether a segment ``name`` exists."""
    try:
        fd = _posixshmem.shm_open("/" + name, os.O_RDONLY, mode=0)
    except FileNotFoundError:
        return False
    os.close(fd)
    return True


class FrameRing:
    """The writer's side: a ring of ``slots`` slots for frames of ``shape`` and ``dtype``.

    Parameters
    ----------
    name : str
        Segment name (:func:`ring_name`). A segment of that name left by a killed capture is unlinked.
    slots : int
        Number of slots (:func:`slots_for`), 2 to :data:`MAX_SLOTS`.
    shape : tuple of int
        Frame shape in numpy order, (height, width).
    dtype : numpy dtype
        ``uint8`` or ``uint16``.
    epoch : int
        The capture start this ring belongs to (written in its header).

    Raises
    ------
    RingError
        When the segment cannot be made (no /dev/shm, no space); the message says why.
    """

    def __init__(self, name: str, slots: int, shape, dtype, epoch: int):
        if not 2 <= int(slots) <= MAX_SLOTS:
            raise ValueError(f"slots: expected 2 to {MAX_SLOTS}, got {slots}")
        self.name = name
        self.slots = int(slots)
        self.shape = tuple(int(n) for n in shape)
        self.dtype = np.dtype(dtype)
        self.slot_bytes = int(np.prod(self.shape)) * self.dtype.itemsize
        self.epoch = int(epoch)
        stride = _stride(self.slot_bytes)
        size = PAGE + self.slots * stride
        unlink(name)  # a ring of this name is a killed capture's: nobody writes it any more
        try:
            fd = _posixshmem.shm_open("/" + name, os.O_CREAT | os.O_EXCL | os.O_RDWR, mode=0o640)
        except OSError as exc:
            raise RingError(f"frame ring /dev/shm/{name}: cannot create it ({exc.strerror or exc})") from None
        try:
            os.ftruncate(fd, size)
            self._map = mmap.mmap(fd, size, flags=_POPULATED)
        except OSError as exc:
            unlink(name)
            raise RingError(f"frame ring /dev/shm/{name}: cannot make {size / 1e6:.1f} MB ({exc.strerror or exc})") from None
        finally:
            os.close(fd)
        _HEADER.pack_into(self._map, 0, MAGIC, self.slots, LAYOUT, self.slot_bytes, self.epoch, os.getpid())
        self._gens = np.ndarray((self.slots,), np.uint64, self._map, _GENS_AT)
        self._progress = np.ndarray((self.slots,), np.uint64, self._map, _PROGRESS_AT)
        self._views = [np.ndarray(self.shape, self.dtype, self._map, PAGE + i * stride) for i in range(self.slots)]
        self._chunks = chunks_of(self.slot_bytes)
        self._next = 0
        self._filling = None  # the slot handed out by slot_to_fill(), until filled()
        self.written = 0

    def write(self, pixels: np.ndarray, announce=None) -> tuple[int, int]:
        """Copy ``pixels`` into the next slot; returns ``(slot, gen)`` for the frame message.

        ``announce(slot, gen)``, when given, is called once the slot is marked as being written and
        before the pixels go in: it sends the frame message, which then travels while the pixels are
        copied (readers copy right behind the writer, see the module's docstring)."""
        if pixels.shape != self.shape or pixels.dtype != self.dtype:
            raise RingError(f"frame ring: a {pixels.dtype} frame of {list(pixels.shape)} does not fit slots of "
                            f"{self.dtype} {list(self.shape)}")
        slot = self._next
        self._next = (slot + 1) % self.slots
        self._filling = None
        gen = int(self._gens[slot])
        gen += 1 - gen % 2  # odd: being written (it is already when slot_to_fill() handed it out)
        self._gens[slot] = gen
        self._progress[slot] = 0
        if announce is None:
            np.copyto(self._views[slot], pixels)
            self._gens[slot] = gen + 1
        else:
            try:
                announce(slot, gen + 1)
            finally:  # the message may be out even when announce raised: the pixels go in all the same
                dst = self._views[slot].reshape(-1).view(np.uint8)
                src = pixels.reshape(-1).view(np.uint8)
                for i in range(self._chunks):
                    np.copyto(dst[i * CHUNK_BYTES:(i + 1) * CHUNK_BYTES], src[i * CHUNK_BYTES:(i + 1) * CHUNK_BYTES])
                    self._progress[slot] = i + 1
                self._gens[slot] = gen + 1
        self.written += 1
        return slot, gen + 1

    def slot_to_fill(self) -> np.ndarray:
        """The next slot, marked as being written, for a camera source that draws its frame straight
        into it (no copy); :meth:`filled` then gives the frame out. Until then each call returns the same
        slot (a read that had no frame yet leaves it for the next)."""
        if self._filling is None:
            slot = self._next
            self._gens[slot] = int(self._gens[slot]) + 1  # odd: being written
            self._progress[slot] = 0
            self._filling = slot
        return self._views[self._filling]

    def filled(self) -> tuple[int, int]:
        """The slot of :meth:`slot_to_fill` holds its frame now: ``(slot, gen)`` for the frame message."""
        slot = self._filling
        if slot is None:
            raise RingError("frame ring: filled() without a slot_to_fill()")
        self._filling = None
        self._next = (slot + 1) % self.slots
        gen = int(self._gens[slot]) + 1
        self._gens[slot] = gen
        self.written += 1
        return slot, gen

    def close(self, unlink_segment: bool = True) -> None:
        """Unmap the ring and (default) unlink its segment; safe to call twice."""
        if self._map is None:
            return
        self._views = []
        self._gens = self._progress = None
        try:
            self._map.close()
        except BufferError:  # a view still exported (a test holding one): the mapping goes with the process
            pass
        self._map = None
        if unlink_segment:
            unlink(self.name)


def _copy_out(dst: np.ndarray, src: np.ndarray) -> None:
    """The one copy a reader makes out of a slot (a seam for the torn-read test)."""
    np.copyto(dst, src)


def _pause(idle: int) -> None:
    """A reader's wait for the writer's next chunk, its ``idle``-th in a row (a seam for tests)."""
    if idle < 50:
        os.sched_yield()  # the writer is mid-chunk: a few microseconds
    else:
        time.sleep(50e-6)  # the writer was preempted: let it have the core


class RingReader:
    """A reader's side: the pixels of ``frame`` messages that carry ``slot`` and ``gen``.

    Attaches on first use, read-only and without Python's resource tracker (a reader's exit or
    restart leaves the ring alone), and again when a message's epoch is not the mapped ring's (a
    restarted capture made a new one).

    Attributes
    ----------
    dropped : int
        Frames whose slot was rewritten before their pixels were copied out.
    missing : int
        Frames whose ring could not be found or did not match the message (counted, not tracked).
    """

    def __init__(self, name: str):
        self.name = name
        self._map = None
        self._epoch = None
        self._views = {}
        self.dropped = 0
        self.missing = 0
        self.last_error = ""

    def _attach(self) -> None:
        self._detach()
        try:
            fd = _posixshmem.shm_open("/" + self.name, os.O_RDONLY, mode=0)
        except OSError as exc:
            raise RingError(f"frame ring /dev/shm/{self.name}: {exc.strerror or exc}") from None
        try:
            size = os.fstat(fd).st_size
            if size < PAGE:
                raise RingError(f"frame ring /dev/shm/{self.name}: {size} bytes, not a frame ring")
            self._map = mmap.mmap(fd, size, flags=_POPULATED, prot=mmap.PROT_READ)
        finally:
            os.close(fd)
        magic, slots, layout, slot_bytes, epoch, _pid = _HEADER.unpack_from(self._map, 0)
        if magic != MAGIC or not 1 <= slots <= MAX_SLOTS or PAGE + slots * _stride(slot_bytes) > size:
            self._detach()
            raise RingError(f"frame ring /dev/shm/{self.name}: not a frame ring (magic {magic!r})")
        if layout != LAYOUT:
            self._detach()
            raise RingError(f"frame ring /dev/shm/{self.name}: layout {layout}, this reader knows {LAYOUT} (a capture of another version)")
        self.slots, self.slot_bytes, self._epoch = slots, slot_bytes, epoch
        self._stride = _stride(slot_bytes)
        self._chunks = chunks_of(slot_bytes)
        self._gens = np.ndarray((slots,), np.uint64, self._map, _GENS_AT)
        self._progress = np.ndarray((slots,), np.uint64, self._map, _PROGRESS_AT)
        self._views = {}

    def _detach(self) -> None:
        if self._map is not None:
            self._gens = self._progress = None
            self._views = {}
            try:
                self._map.close()
            except BufferError:
                pass
            self._map = None
            self._epoch = None

    def _source(self, header: dict) -> np.ndarray | None:
        """The slot of frame message ``header`` as an array over the mapping (attached for its epoch);
        None, counted in :attr:`missing`, when the ring is not there or does not match."""
        epoch = header.get("epoch", 0)
        try:
            if self._map is None or self._epoch != epoch:
                self._attach()
                if self._epoch != epoch:  # the message is older (or newer) than the ring there now
                    raise RingError(f"frame ring /dev/shm/{self.name}: holds epoch {self._epoch}, the frame is of epoch {epoch}")
            slot = header["slot"]
            if not 0 <= slot < self.slots:
                raise RingError(f"frame ring /dev/shm/{self.name}: slot {slot} of {self.slots}")
            return self._slot_view(slot, header["shape"], header["dtype"])
        except RingError as exc:
            self.missing += 1
            self.last_error = str(exc)
            return None

    def view(self, header: dict) -> np.ndarray | None:
        """The pixels of the frame message ``header`` in place, without a copy: a read-only array over
        its slot, once the writer has finished it (an announced frame is waited for, at most
        :data:`WAIT_S`). None, counted, as :meth:`read`.

        The slot may be rewritten at any moment: whoever uses the view calls :meth:`held` when done with
        it and trusts what it computed from the pixels only when that says True; it keeps no reference to
        them (nor to any view of them) past that."""
        src = self._source(header)
        if src is None:
            return None
        slot, gen = header["slot"], header["gen"]
        gens, idle, deadline = self._gens, 0, None
        while True:
            now = int(gens[slot])
            if now == gen:
                return src
            if now != gen - 1:  # rewritten since (or never this frame's)
                self.dropped += 1
                return None
            idle += 1  # announced, still being written
            if deadline is None:
                deadline = time.monotonic() + WAIT_S
            elif time.monotonic() > deadline:
                self.dropped += 1
                return None
            _pause(idle)

    def held(self, header: dict) -> bool:
        """Whether the slot of ``header`` (given out by :meth:`view`) still holds that frame: False, a
        dropped frame counted, when the writer has started on another frame there since."""
        if self._gens is not None and self._epoch == header.get("epoch", 0) and int(self._gens[header["slot"]]) == header["gen"]:
            return True
        self.dropped += 1
        return False

    def read(self, header: dict) -> np.ndarray | None:
        """A generation-checked copy of the pixels of the frame message ``header`` (its ``epoch``,
        ``slot``, ``gen``, ``shape``, ``dtype``); None, counted, when the slot was rewritten before the
        copy was complete (:attr:`dropped`) or the ring is not there or does not match (:attr:`missing`)."""
        src = self._source(header)
        if src is None:
            return None
        slot, gen = header["slot"], header["gen"]
        now = int(self._gens[slot])
        if now != gen and now != gen - 1:  # rewritten since (or never this frame's)
            self.dropped += 1
            return None
        out = np.empty(src.shape, src.dtype)
        if now == gen:
            _copy_out(out, src)
        elif not self._follow(slot, gen, out.reshape(-1).view(np.uint8), src.reshape(-1).view(np.uint8)):
            self.dropped += 1
            return None
        if int(self._gens[slot]) != gen:  # overtaken while copying: the copy may be torn
            self.dropped += 1
            return None
        out.flags.writeable = False
        return out

    def _slot_view(self, slot: int, shape, dtype) -> np.ndarray:
        """The pixels of ``slot`` as a ``shape`` ``dtype`` array over the mapping (made once per slot and
        frame format: a frame's header names the same format every time)."""
        key = (slot, tuple(shape), dtype)
        view = self._views.get(key)
        if view is None:
            dt = np.dtype(dtype)
            if math.prod(key[1]) * dt.itemsize != self.slot_bytes:
                raise RingError(f"frame ring /dev/shm/{self.name}: a {list(shape)} {dt} frame does not fit "
                                f"slots of {self.slot_bytes} bytes")
            if len(self._views) > 4 * self.slots:  # formats that came and went
                self._views.clear()
            view = self._views[key] = np.ndarray(key[1], dt, self._map, PAGE + slot * self._stride)
        return view

    def _follow(self, slot: int, gen: int, dst: np.ndarray, src: np.ndarray) -> bool:
        """Copy an announced frame's chunks as the writer finishes them (bytes views ``dst``, ``src``);
        False when the slot moved on to another frame or the writer took longer than :data:`WAIT_S`."""
        gens, progress, chunks = self._gens, self._progress, self._chunks
        done = 0
        idle = 0
        deadline = None
        while done < chunks:
            now = int(gens[slot])
            if now == gen:
                ready = chunks
            elif now == gen - 1:
                ready = min(int(progress[slot]), chunks)  # read after the gen: this write's count
            else:
                return False
            if ready > done:
                _copy_out(dst[done * CHUNK_BYTES:ready * CHUNK_BYTES], src[done * CHUNK_BYTES:ready * CHUNK_BYTES])
                done, idle = ready, 0
                continue
            idle += 1
            if deadline is None:
                deadline = time.monotonic() + WAIT_S
            elif time.monotonic() > deadline:
                return False
            _pause(idle)
        return True

    def close(self) -> None:
        self._detach()
