"""Frame pixels through a shared-memory ring: written once by capture, read by whoever needs them.

A camera frame is 1.3 MB; sent through a socket it is copied on both sides and keeps ZeroMQ's I/O
thread busy. On one machine the capture node writes each frame once into a slot of a POSIX
shared-memory segment instead, and the ``frame`` message carries ``slot`` and ``gen`` (ARCHITECTURE.md,
"Frame pixels travel through a shared-memory ring"). A ``tcp://`` endpoint carries the pixels inline.

The segment (``/dev/shm/<name>``, :func:`ring_name`: one per runtime directory)
----------------------------------------------------------------------------------
- a header page: magic ``VFRING1``, the slot count, the bytes of a slot, the ``epoch`` of the capture
  start that made it, the writer's pid; then one 64-bit generation counter per slot;
- the slots, each a page-aligned run of ``slot_bytes`` (height x width x itemsize of the camera frame).

Generations (a sequence lock per slot): the writer makes a slot's ``gen`` odd before it writes the
pixels and the next even value after, and that even value goes in the message. A reader checks the
slot's ``gen`` against the message's before and after it copies the pixels out: a slot rewritten
meanwhile (the reader was too late, or was overtaken while copying) is a *dropped* frame, counted,
never tracked. The slots outnumber the frames the sockets can hold (:func:`slots_for`), so a reader
that takes the newest message finds its slot intact unless it stalls for a whole ring.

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
import mmap
import os
import struct
from pathlib import Path

import _posixshmem
import numpy as np

from rig.errors import VfishError

MAGIC = b"VFRING1\0"
PAGE = 4096
_HEADER = struct.Struct("<8sIIqqq")  # magic, slots, version, slot_bytes, epoch, writer pid
_GENS_AT = 64
MAX_SLOTS = (PAGE - _GENS_AT) // 8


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
            self._map = mmap.mmap(fd, size)
        except OSError as exc:
            unlink(name)
            raise RingError(f"frame ring /dev/shm/{name}: cannot make {size / 1e6:.1f} MB ({exc.strerror or exc})") from None
        finally:
            os.close(fd)
        _HEADER.pack_into(self._map, 0, MAGIC, self.slots, 1, self.slot_bytes, self.epoch, os.getpid())
        self._gens = np.ndarray((self.slots,), np.uint64, self._map, _GENS_AT)
        self._views = [np.ndarray(self.shape, self.dtype, self._map, PAGE + i * stride) for i in range(self.slots)]
        self._next = 0
        self.written = 0

    def write(self, pixels: np.ndarray) -> tuple[int, int]:
        """Copy ``pixels`` into the next slot; returns ``(slot, gen)`` for the frame message."""
        if pixels.shape != self.shape or pixels.dtype != self.dtype:
            raise RingError(f"frame ring: a {pixels.dtype} frame of {list(pixels.shape)} does not fit slots of "
                            f"{self.dtype} {list(self.shape)}")
        slot = self._next
        self._next = (slot + 1) % self.slots
        gen = int(self._gens[slot]) + 1
        self._gens[slot] = gen  # odd: being written
        np.copyto(self._views[slot], pixels)
        self._gens[slot] = gen + 1
        self.written += 1
        return slot, gen + 1

    def close(self, unlink_segment: bool = True) -> None:
        """Unmap the ring and (default) unlink its segment; safe to call twice."""
        if self._map is None:
            return
        self._views = []
        self._gens = None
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
            self._map = mmap.mmap(fd, size, prot=mmap.PROT_READ)
        finally:
            os.close(fd)
        magic, slots, _version, slot_bytes, epoch, _pid = _HEADER.unpack_from(self._map, 0)
        if magic != MAGIC or not 1 <= slots <= MAX_SLOTS or PAGE + slots * _stride(slot_bytes) > size:
            self._detach()
            raise RingError(f"frame ring /dev/shm/{self.name}: not a frame ring (magic {magic!r})")
        self.slots, self.slot_bytes, self._epoch = slots, slot_bytes, epoch
        self._stride = _stride(slot_bytes)
        self._gens = np.ndarray((slots,), np.uint64, self._map, _GENS_AT)

    def _detach(self) -> None:
        if self._map is not None:
            self._gens = None
            try:
                self._map.close()
            except BufferError:
                pass
            self._map = None
            self._epoch = None

    def read(self, header: dict) -> np.ndarray | None:
        """A generation-checked copy of the pixels of the frame message ``header`` (its ``epoch``,
        ``slot``, ``gen``, ``shape``, ``dtype``); None, counted, when the slot was rewritten before the
        copy was complete (:attr:`dropped`) or the ring is not there or does not match (:attr:`missing`)."""
        epoch = header.get("epoch", 0)
        try:
            if self._map is None or self._epoch != epoch:
                self._attach()
                if self._epoch != epoch:  # the message is older (or newer) than the ring there now
                    raise RingError(f"frame ring /dev/shm/{self.name}: holds epoch {self._epoch}, the frame is of epoch {epoch}")
            slot, gen = header["slot"], header["gen"]
            dtype = np.dtype(header["dtype"])
            shape = tuple(header["shape"])
            if not 0 <= slot < self.slots or int(np.prod(shape)) * dtype.itemsize != self.slot_bytes:
                raise RingError(f"frame ring /dev/shm/{self.name}: slot {slot} of a {list(shape)} {dtype} frame does not fit "
                                f"{self.slots} slots of {self.slot_bytes} bytes")
        except RingError as exc:
            self.missing += 1
            self.last_error = str(exc)
            return None
        if int(self._gens[slot]) != gen:
            self.dropped += 1
            return None
        src = np.ndarray(shape, dtype, self._map, PAGE + slot * self._stride)
        out = np.empty(shape, dtype)
        _copy_out(out, src)
        if int(self._gens[slot]) != gen:  # overtaken while copying: the copy may be torn
            self.dropped += 1
            return None
        out.flags.writeable = False
        return out

    def close(self) -> None:
        self._detach()
