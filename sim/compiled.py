"""Where numba keeps the sim's compiled code, and the one decorator the sim's kernels use.

The sim camera's per-frame loops (:mod:`sim.raster`, the midline in :mod:`sim.fish`) are compiled
with ``numba.njit(cache=True)`` so that a capture node does not compile them at every start. The cache
folder follows the tracker's rule (the packages do not share code): ``$NUMBA_CACHE_DIR`` when set, else
``$CACHE_DIRECTORY/numba`` (systemd's ``CacheDirectory=vfish``, which the rig's units set), else
``$XDG_CACHE_HOME/vfish/numba``, else ``~/.cache/vfish/numba``; when that folder cannot be written, a
private folder under the system's temporary directory.

The kernels are compiled without ``fastmath``: each does its arithmetic in the order of the numpy code
it replaced, so the frames are the same to the bit.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def cache_dir() -> Path:
    """The folder numba caches the sim's compiled code in (see the module docstring)."""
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


def _set_cache_dir() -> None:
    path = cache_dir()
    if not _writable(path):
        path = Path(tempfile.gettempdir()) / f"vfish-numba-{os.getuid()}"
        path.mkdir(mode=0o700, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(path)


_set_cache_dir()  # numba reads the folder when it is first imported

import numba  # noqa: E402

#: the decorator of every sim kernel: compiled once, cached on disk, releases the GIL
jit = numba.njit(cache=True, nogil=True)
