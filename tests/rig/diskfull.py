"""A disk that fills up, for tests: files opened for writing whose data stops reaching them after a budget.

No root needed: ``open`` (the builtin, and ``io.open`` that pathlib uses) is patched, so the code under
test gets a file that passes ``budget`` characters through to the real file, then raises
``OSError(errno)`` — what the kernel says when the disk is full (ENOSPC), the quota is spent (EDQUOT) or
the device fails (EIO). What was passed through reaches the real file, as a prefix would reach a disk.

``at="write"``: a write fails as soon as it does not fit. ``at="flush"``: writes are buffered (they never
fail) and the failure comes from ``flush`` or ``close``, as with Python's buffered files; ``close`` closes
the real file even when its last flush fails, as Python's do.
"""

import builtins
import errno as errno_mod
import io
import os

_real_open = builtins.open


class FailingFile:
    """A writable file whose data stops going through once ``state['budget']`` characters have."""

    def __init__(self, real, state: dict):
        self._real = real
        self._state = state
        self._pending = []

    def _push(self, data):
        budget = self._state["budget"]
        if len(data) <= budget:
            self._state["budget"] = budget - len(data)
            self._real.write(data)
            return
        if budget > 0:
            self._real.write(data[:budget])
        self._state["budget"] = 0
        self._state["failed"] += 1
        code = self._state["errno"]
        raise OSError(code, os.strerror(code))

    def write(self, data):
        if self._state["at"] == "write":
            self._push(data)
        else:
            self._pending.append(data)
        return len(data)

    def flush(self):
        if self._pending:
            data, self._pending = "".join(self._pending) if isinstance(self._pending[0], str) else b"".join(self._pending), []
            self._push(data)
        self._real.flush()

    def close(self):
        if self._real.closed:
            return
        try:
            self.flush()
        finally:
            self._real.close()

    @property
    def closed(self):
        return self._real.closed

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __getattr__(self, name):
        return getattr(self._real, name)


def fail_writes(monkeypatch, names, budget: int = 0, errno: int = errno_mod.ENOSPC, at: str = "write") -> dict:
    """Files whose path contains one of ``names`` (a str or a tuple), opened for writing from now on, fail.

    They pass ``budget`` characters in all (shared), then raise ``OSError(errno)`` at ``at`` ("write" or
    "flush", see the module). Returns the shared state: ``budget`` (what is left; set it to a large number
    to give the disk room again, or to 0 to fill it), ``errno``, ``at`` and ``failed`` (how many calls raised).
    """
    names = (names,) if isinstance(names, str) else tuple(names)
    state = {"budget": int(budget), "errno": int(errno), "at": at, "failed": 0}

    def fake_open(file, mode="r", *args, **kwargs):
        real = _real_open(file, mode, *args, **kwargs)
        named = isinstance(file, (str, os.PathLike)) and any(n in os.fspath(file) for n in names)
        if named and any(c in mode for c in "wax+"):
            return FailingFile(real, state)
        return real

    monkeypatch.setattr(builtins, "open", fake_open)
    monkeypatch.setattr(io, "open", fake_open)
    return state
