"""Where numba keeps the sim's compiled code, and the one decorator the sim's kernels use.

The sim camera's per-frame loops (:mod:`sim.raster`, the midline in :mod:`sim.fish`) are compiled
with ``numba.njit(cache=True)`` so that a capture node does not compile them at every start. The cache
folder is :mod:`rig.numba_cache`'s, the tracker's too.

The kernels are compiled without ``fastmath``: each does its arithmetic in the order of the numpy code
it replaced, so the frames are the same to the bit.
"""

from __future__ import annotations

from rig.numba_cache import cache_dir, set_cache_dir  # noqa: F401 (cache_dir: where it is, for callers)

set_cache_dir()  # numba reads the folder when it is first imported

import numba  # noqa: E402

#: the decorator of every sim kernel: compiled once, cached on disk, releases the GIL
jit = numba.njit(cache=True, nogil=True)
