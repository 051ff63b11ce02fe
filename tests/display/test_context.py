"""The one context factory: headless EGL surfaces, and the one-line DisplayError without display or GL."""

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from display import context
from display.context import DisplayError, create_surface


@pytest.mark.gl
def test_read_rgb_is_in_image_coordinates(gl_surface):
    w, h = gl_surface.size
    fbo = gl_surface.fbo
    fbo.use()
    fbo.clear(0.0, 0.0, 1.0, 1.0)
    fbo.clear(1.0, 0.0, 0.0, 1.0, viewport=(0, 0, w, h // 2))  # GL's origin: the bottom-left corner
    before = time.monotonic_ns()
    shown = gl_surface.swap()
    assert before <= shown <= time.monotonic_ns()
    img = gl_surface.read_rgb()
    assert img.shape == (h, w, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(img[0, 0], [0, 0, 255])  # row 0 is the top
    np.testing.assert_array_equal(img[-1, -1], [255, 0, 0])
    assert not gl_surface.should_close


@pytest.mark.parametrize(
    "kwargs, match",
    [(dict(mode="vr"), "mode"), (dict(size=(0, 10)), "size"), (dict(size="big"), "size"), (dict(monitor=-1), "monitor")],
)
def test_create_surface_checks_its_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        create_surface(**kwargs)


def test_no_display_is_one_line(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(DisplayError, match="^no display: ") as err:
        create_surface("window")
    assert "\n" not in str(err.value)


def test_no_egl_is_one_line(monkeypatch):
    import moderngl

    def fail(**kwargs):
        raise Exception("eglInitialize failed (0x3001)\nmore detail on a second line")

    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    with pytest.raises(DisplayError, match=r"^no GL: .*eglInitialize failed \(0x3001\)\)$") as err:
        create_surface("headless")
    assert "\n" not in str(err.value)


def test_too_old_gl_is_refused():
    class Ctx:
        version_code = 330
        info = {"GL_RENDERER": "old card"}
        released = False

        def release(self):
            self.released = True

    ctx = Ctx()
    with pytest.raises(DisplayError, match="OpenGL 3.3 on old card; the display needs 4.2"):
        context._check_version(ctx)
    assert ctx.released


def test_cli_without_gl_prints_one_line_and_exits_2(tmp_path):
    # no EGL vendor library: what a machine without GL looks like to libglvnd
    env = dict(os.environ, __EGL_VENDOR_LIBRARY_FILENAMES=str(tmp_path / "none.json"), LP_NUM_THREADS="1")
    env.pop("DISPLAY", None)
    proc = subprocess.run(
        [sys.executable, "-m", "rig.cli", "render", "builtin", "-o", str(tmp_path / "c.mp4"), "--size", "64x36", "--seconds", "0.1"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines == [lines[-1]] and lines[-1].startswith("vfish render: no GL: "), proc.stderr
    assert "Traceback" not in proc.stderr
