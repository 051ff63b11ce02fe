"""Display test fixtures: ONE fixture makes the headless EGL context; every GL test goes through it.

``gl_surface`` is a 320x180 EGL surface shared by the session (llvmpipe contexts are slow to make);
after each test it checks ``ctx.error``. Tests skip, with the reason, where EGL is not available.
"""

from __future__ import annotations

import os

import pytest

from display.config import DisplayConfig
from rig.config import FishConfig

#: small renders keep the suite fast on llvmpipe
SIZE = (320, 180)
#: a monitor 100 mm wide at 320 px: 3.2 px/mm, so a 40 mm fish is 128 px long
SMALL_MONITOR = dict(width_mm=100.0, height_mm=56.25)


@pytest.fixture(scope="session")
def _egl_surface():
    os.environ.setdefault("LP_NUM_THREADS", "1")
    from display.context import DisplayError, create_surface

    try:
        surface = create_surface("headless", SIZE)
    except DisplayError as exc:
        pytest.skip(f"headless EGL is not available here: {exc}")
    yield surface
    surface.close()


@pytest.fixture
def gl_surface(_egl_surface):
    """The session's EGL surface (320x180); fails the test if it leaves a GL error behind."""
    _egl_surface.make_current()  # a test may have made (and closed) a context of its own
    ctx = _egl_surface.ctx
    assert ctx.error == "GL_NO_ERROR"  # reading it also clears anything left before
    yield _egl_surface
    assert ctx.error == "GL_NO_ERROR"


@pytest.fixture
def small_config():
    """A display config for the 320x180 surface: 3.2 px/mm, fish-coloured against a plain wall."""
    return DisplayConfig(mode="headless", width_px=SIZE[0], height_px=SIZE[1], **SMALL_MONITOR)


@pytest.fixture
def fish():
    return FishConfig()
