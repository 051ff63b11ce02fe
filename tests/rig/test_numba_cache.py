"""Where numba keeps the rig's compiled code (rig.numba_cache: the tracker's geometry, the sim's kernels)."""

from rig.numba_cache import cache_dir


def test_the_compiled_code_is_cached_where_a_systemd_unit_can_write(monkeypatch, tmp_path):
    for key in ("NUMBA_CACHE_DIR", "CACHE_DIRECTORY", "XDG_CACHE_HOME"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "vfish" / "numba"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "vfish" / "numba"
    monkeypatch.setenv("CACHE_DIRECTORY", f"{tmp_path / 'unit'}:{tmp_path / 'other'}")  # systemd's CacheDirectory=vfish
    assert cache_dir() == tmp_path / "unit" / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert cache_dir() == tmp_path / "numba"
