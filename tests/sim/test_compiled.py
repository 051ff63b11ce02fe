"""Where the sim's compiled code is cached (sim.compiled)."""

import os
from pathlib import Path

import numpy as np

from sim import raster


def test_the_coverage_kernel_is_cached_on_disk():
    raster.coverage([np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 2.0]])], [1.0], (0, 0, 3, 3))  # compiled (or loaded)
    folder = Path(os.environ["NUMBA_CACHE_DIR"])  # set at import (by sim.compiled, or the tracker's same rule)
    assert any(folder.rglob("raster._coverage-*.nbi")) and any(folder.rglob("raster._coverage-*.nbc"))
