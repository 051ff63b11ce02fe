"""The recording's disk: a short write test, and the rate a raw recording sustained when the disk held it back.

:func:`measure_disk` writes a few MB with ``fsync`` at a start. That can overstate what the disk sustains
(the page cache; a virtual disk whose host acknowledges ``fsync`` early), so a raw recording that falls
behind keeps what it sustained, per machine and disk, in ``~/.cache/vfish/record-disk.json``
(:func:`remember_disk_mb_s`), with when and what was seen; later starts on that disk go by the lower
figure. Only a stall that was the disk's is kept (:func:`disk_stall`, from the writer thread's
scheduler counts, :func:`thread_sched`): a writer that waited for a core was held back by a busy
machine, and one CPU-starved run must not lower a good figure.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import time
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

#: a raw writer's stall is the disk's when it waited for a core under this share of the time ...
STARVED_SHARE = 0.25
#: ... and was blocked (in write or fsync: neither on a core, nor waiting for one, nor for frames) at least this share
BLOCKED_SHARE = 0.5


def measure_disk(directory, nbytes: int, chunk: int) -> float:
    """MB/s of writing ``nbytes`` in ``chunk``-byte writes to a temporary file in ``directory``, fsync
    included (the file is removed)."""
    path = os.path.join(directory, f".vfish-disk-test-{os.getpid()}")
    block = np.random.default_rng(0).integers(0, 256, max(1, chunk), np.uint8).tobytes()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        t0 = time.perf_counter()
        done = 0
        while done < nbytes:
            done += os.write(fd, block)
        os.fsync(fd)
        dt = time.perf_counter() - t0
    finally:
        os.close(fd)
        os.unlink(path)
    return done / 1e6 / max(dt, 1e-9)


def _disk_key(directory) -> str:
    return f"{socket.gethostname()}:{os.stat(directory).st_dev}"


def disk_cache_path() -> Path:
    """Where the disk rates recordings sustained are kept (``$XDG_CACHE_HOME/vfish/record-disk.json``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "vfish" / "record-disk.json"


def cached_disk(directory) -> dict | None:
    """What a raw recording on this machine and disk sustained when the disk held it back, if one did:
    ``{"mb_s", "learned", "how"}``. A bare number (kept before vfish checked whose stall it was: it may
    have been a CPU-starved machine's) is not used."""
    try:
        entry = json.loads(disk_cache_path().read_text())[_disk_key(directory)]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not isinstance(entry, dict):
        log.info("%s: the disk rate %r was kept without saying whose stall it was: not used", disk_cache_path(), entry)
        return None
    try:
        return {"mb_s": float(entry["mb_s"]), "learned": str(entry.get("learned", "")), "how": str(entry.get("how", ""))}
    except (KeyError, TypeError, ValueError):
        return None


def cached_disk_mb_s(directory) -> float | None:
    """The MB/s of :func:`cached_disk`, None without one."""
    entry = cached_disk(directory)
    return entry["mb_s"] if entry else None


def remember_disk_mb_s(directory, mb_s: float, how: str = "") -> None:
    """Keep what a raw recording sustained on this disk when the disk held it back (the short test at a
    start can overstate it: the page cache, a host that acknowledges fsync early), so the next start on
    it refuses in time. ``how`` says what was seen (kept with it, shown where the figure is used)."""
    path = disk_cache_path()
    try:
        known = json.loads(path.read_text()) if path.exists() else {}
        known[_disk_key(directory)] = {"mb_s": round(float(mb_s), 1), "learned": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                       "how": how}
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(known, indent=1))
        os.replace(tmp, path)
    except (OSError, ValueError) as exc:
        log.warning("%s: cannot keep the disk rate (%s)", path, exc)


def thread_sched(tid: int) -> tuple[int, int] | None:
    """(ns on a core, ns waiting for one) of thread ``tid`` of this process, from Linux's schedstat; None
    where the kernel does not give it."""
    try:
        with open(f"/proc/self/task/{int(tid)}/schedstat") as f:
            on_cpu, waiting = f.read().split()[:2]
        return int(on_cpu), int(waiting)
    except (OSError, ValueError):
        return None


def disk_stall(wall_s: float, cpu_s: float, wait_s: float, idle_s: float, nbytes: float) -> tuple[float | None, str]:
    """Whose stall a raw writer's fall behind was, from its thread's times over the last window: ``wall_s``
    elapsed, ``cpu_s`` on a core, ``wait_s`` runnable but waiting for a core, ``idle_s`` waiting for frames;
    the rest it was blocked (in write or fsync). Returns (the disk's MB/s, what was seen) when the disk
    held it back (waited for a core under :data:`STARVED_SHARE` of the time and blocked at least
    :data:`BLOCKED_SHARE`), else (None, why the figure says nothing about the disk)."""
    if wall_s <= 0:
        return None, "no time measured"
    blocked = max(0.0, wall_s - cpu_s - wait_s - idle_s)
    shares = (f"the writer blocked {100 * blocked / wall_s:.0f} %, on a core {100 * cpu_s / wall_s:.0f} %, "
              f"waiting for a core {100 * wait_s / wall_s:.0f} % of {wall_s:.1f} s")
    if wait_s >= STARVED_SHARE * wall_s:
        return None, f"{shares}: the machine was busy, not the disk"
    if blocked < BLOCKED_SHARE * wall_s:
        return None, f"{shares}: not held back by the disk"
    return nbytes / 1e6 / wall_s, shares


def disk_figure_note(measured: dict) -> str:
    """Which disk figure a plan used and where it came from, for ``vfish bench record`` and the log; "" if
    it used none."""
    if "disk_mb_s" not in measured:
        return ""
    return f"disk figure used: {measured['disk_mb_s']:.0f} MB/s, {measured.get('disk_from', 'measured at the start')}"
