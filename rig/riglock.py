"""One rig per runtime directory: the launcher's ``rig.lock``, and a check that no node outside a launcher
already publishes on this rig's ipc endpoints."""

from __future__ import annotations

import os

from rig import lockfile, wire
from rig.errors import CommandError


def claim_rig(config) -> int:
    """Create the ``[rig]`` runtime directory and take its ``rig.lock``: one rig per runtime directory.

    A second rig would bind the first one's ipc paths (each node refuses that as well, see
    :func:`rig.wire._claim_ipc`, but only once it has started). Returns the lock's descriptor; closing
    it gives the lock up.

    Raises
    ------
    CommandError
        Another rig holds the lock (its pid is named), or the directory cannot be made or locked.
    """
    runtime_dir = config.rig.resolved_runtime_dir()
    try:
        runtime_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError as exc:
        raise CommandError(f"[rig] runtime_dir {runtime_dir}: cannot create it ({exc.strerror or exc})") from None
    try:
        lock = lockfile.claim(runtime_dir / "rig.lock")
    except lockfile.LockBusy as exc:
        raise CommandError(f"another rig (pid {exc.holder}) is running with [rig] runtime_dir {runtime_dir}: stop it "
                           f"first, or give this one a runtime_dir of its own") from None
    except OSError as exc:
        raise CommandError(f"[rig] runtime_dir {runtime_dir}: cannot lock rig.lock ({exc.strerror or exc})") from None
    # nodes run without a launcher (systemd, by hand) hold their endpoints' locks but not rig.lock
    for name in config.rig.nodes:
        endpoint = config.rig.endpoint(name)
        lock_path = wire.ipc_lock_path(endpoint)
        if lock_path is None:
            continue
        try:
            os.close(lockfile.claim(lock_path))
        except lockfile.LockBusy as exc:
            os.close(lock)
            raise CommandError(f"{endpoint}: another process (pid {exc.holder}) publishes there, a {name} node outside "
                               f"this launcher (systemd?): stop it first, or give this rig a runtime_dir of its own") from None
        except OSError:
            pass  # the node says what is wrong with its endpoint when it binds it
    return lock
