"""Where the sim's compiled code is cached (sim.compiled)."""

import os
from pathlib import Path

import numpy as np

from sim import compiled, raster


def test_the_compiled_code_is_cached_where_a_systemd_unit_can_write(monkeypatch, tmp_path):
    for key in ("NUMBA_CACHE_DIR", "CACHE_DIRECTORY", "XDG_CACHE_HOME"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert compiled.cache_dir() == tmp_path / "home" / ".cache" / "vfish" / "numba"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compiled.cache_dir() == tmp_path / "xdg" / "vfish" / "numba"
    monkeypatch.setenv("CACHE_DIRECTORY", f"{tmp_path / 'unit'}:{tmp_path / 'other'}")  # systemd's CacheDirectory=vfish
    assert compiled.cache_dir() == tmp_path / "unit" / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert compiled.cache_dir() == tmp_path / "numba"


def test_the_coverage_kernel_is_cached_on_disk():
    raster.coverage([np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 2.0]])], [1.0], (0, 0, 3, 3))  # compiled (or loaded)
    folder = Path(os.environ["NUMBA_CACHE_DIR"])  # set at import (by sim.compiled, or the tracker's same rule)
    assert any(folder.rglob("raster._coverage-*.nbi")) and any(folder.rglob("raster._coverage-*.nbc"))
