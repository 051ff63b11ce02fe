"""An exclusive lock on a file, held for as long as a descriptor stays open (``flock``).

Used for what only one process may hold at a time: an ipc endpoint (binding an ipc path replaces the
socket file of whoever bound it before) and a launcher's runtime directory. The lock file holds the
pid of its holder, for the message of the process that is refused. The kernel drops the lock when its
holder dies, so a crashed rig leaves nothing stale behind, and the file itself stays for the next one.
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat


class LockBusy(Exception):
    """The lock is held by another process: ``holder`` is its pid as written in the file ("?" if none)."""

    def __init__(self, path: str, holder: str):
        super().__init__(f"{path} is held by pid {holder}")
        self.path = path
        self.holder = holder


def claim(path) -> int:
    """Take the lock on ``path`` (created if missing) without waiting; returns the open descriptor.

    Close the descriptor (``os.close``) to give the lock up. Raises :class:`LockBusy` when another
    process holds it, OSError when the file cannot be opened or locked.
    """
    path = os.fspath(path)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    share_with_group(path, fd)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "?"
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise LockBusy(path, holder) from None
        raise
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def group_shared(path) -> bool:
    """Whether ``path``'s folder is shared with a group: setgid, as systemd makes ``/run/vfish``
    (``RuntimeDirectoryMode=2770``) for the service account and the lab users of group vfish."""
    try:
        return bool(os.stat(os.path.dirname(os.path.abspath(path))).st_mode & stat.S_ISGID)
    except OSError:
        return False


def share_with_group(path, fd: int | None = None) -> None:
    """In a group-shared folder, let the group read and write ``path`` (a lock file, an ipc socket that
    ``vfish control`` of one lab user binds and the service account's nodes connect to), whatever the
    umask of whoever made it. Elsewhere, and for a file of another owner, nothing changes."""
    if not group_shared(path):
        return
    try:
        os.chmod(fd if fd is not None else path, 0o660 if fd is not None else 0o770)
    except OSError:  # not ours: its owner made it shared already
        pass
