"""Where numba keeps the rig's compiled code (the tracker's geometry, the sim camera's kernels).

``$NUMBA_CACHE_DIR`` when set, else ``$CACHE_DIRECTORY/numba`` (systemd's ``CacheDirectory=vfish``, which
the rig's units set), else ``$XDG_CACHE_HOME/vfish/numba``, else ``~/.cache/vfish/numba``; when that
folder cannot be written, a private folder under the system's temporary directory. A module with
``numba.njit(cache=True)`` kernels calls :func:`set_cache_dir` before it imports numba, which reads the
folder when it is first imported.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def cache_dir() -> Path:
    """The folder numba caches compiled code in (see the module docstring)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    if os.environ.get("CACHE_DIRECTORY"):
        return Path(os.environ["CACHE_DIRECTORY"].split(":")[0]) / "numba"
    if os.environ.get("XDG_CACHE_HOME"):
        return Path(os.environ["XDG_CACHE_HOME"]) / "vfish" / "numba"
    return Path.home() / ".cache" / "vfish" / "numba"


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK | os.X_OK)


def set_cache_dir() -> None:
    """Set ``$NUMBA_CACHE_DIR`` to :func:`cache_dir`, or to the private fallback where it cannot be written."""
    path = cache_dir()
    if not _writable(path):
        path = Path(tempfile.gettempdir()) / f"vfish-numba-{os.getuid()}"
        path.mkdir(mode=0o700, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(path)
