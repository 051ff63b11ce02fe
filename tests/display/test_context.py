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


WINDOW_SCRIPT = r"""
import json, sys
import numpy as np
from display.config import DisplayConfig
from display.context import create_surface
from display.scene import FishScene
from display.timing import RefreshClock
from rig.config import FishConfig

surface = create_surface("window", size=(320, 180), monitor=0, vsync=True, fullscreen=True)
scene = FishScene(surface, DisplayConfig(width_mm=100.0, height_mm=56.25), FishConfig())
clock = RefreshClock(60.0)
stamps = []
for i in range(5):
    scene.draw({"x_mm": 0.0, "y_mm": 0.0, "depth_mm": 0.0, "heading": 0.0, "bends": [0.1 * i] * 7})
    picture = surface.read_rgb()  # the back buffer, before the swap
    stamps.append(surface.swap())
    clock.on_swap(stamps[-1])
error = surface.ctx.error
scene.release()
surface.close()
try:
    create_surface("window", monitor=5)
    other = ""
except Exception as exc:
    other = f"{type(exc).__name__}: {exc}"
print(json.dumps({"size": list(surface.size), "error": error, "stamps": stamps, "refresh": clock.refresh,
                  "fish_pixels": int((np.abs(picture.astype(int) - picture[0, 0]).max(axis=2) > 10).sum()),
                  "bad_monitor": other}))
"""


@pytest.fixture
def xvfb_display(tmp_path):
    """A virtual X server (Xvfb) for the window path; skips where there is none."""
    import shutil

    if not shutil.which("Xvfb"):
        pytest.skip("Xvfb is not installed: the window mode cannot be tried here")
    for n in range(140, 160):
        if not os.path.exists(f"/tmp/.X11-unix/X{n}") and not os.path.exists(f"/tmp/.X{n}-lock"):
            break
    proc = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "1280x720x24", "-nolisten", "tcp", "-noreset"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 20.0
        while not os.path.exists(f"/tmp/.X11-unix/X{n}"):  # wait on the server's socket, not a fixed time
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.skip("Xvfb did not start")
            time.sleep(0.05)
        yield f":{n}"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_window_mode_on_a_virtual_x_server(xvfb_display):
    import json

    env = dict(os.environ, DISPLAY=xvfb_display, LP_NUM_THREADS="1")
    env.pop("WAYLAND_DISPLAY", None)
    proc = subprocess.run([sys.executable, "-c", WINDOW_SCRIPT], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["size"] == [1280, 720]  # fullscreen takes the monitor's own mode
    assert out["error"] == "GL_NO_ERROR"
    assert out["fish_pixels"] > 1000
    assert all(b > a for a, b in zip(out["stamps"], out["stamps"][1:]))  # monotonic t.shown
    assert out["refresh"] >= 5
    assert out["bad_monitor"] == "DisplayError: monitor 5: not connected (1 monitor(s) found)"
