"""The one OpenGL context factory of the display: a glfw window on the rig, headless EGL in tests and CI.

This is the only module that imports ``moderngl`` and ``glfw``, and it does so inside the functions,
so importing it has no GL side effects. Every failure to get a display or a GL context is a
:class:`DisplayError` with one line saying what was missing.

Images read back are in image coordinates: row 0 is the top of the picture, (0, 0) the centre of the
top-left pixel, x to the right, y down.
"""

from __future__ import annotations

import os
import time

import numpy as np

from rig.errors import VfishError

#: the OpenGL version the shaders need (``#version 420 core``: explicit uniform block bindings)
GL_REQUIRED = 420


class DisplayError(VfishError):
    """No display, no OpenGL, or a monitor that is not there: one line saying which."""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def _check_size(size) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ValueError(f"size must be (width, height) in pixels, got {size!r}") from None
    if w < 1 or h < 1 or w > 16384 or h > 16384:
        raise ValueError(f"size must be 1..16384 pixels each way, got {w}x{h}")
    return w, h


class Surface:
    """Where the display draws: a moderngl context and the framebuffer that reaches the screen.

    Attributes
    ----------
    ctx : moderngl.Context
    size : tuple of int
        (width, height) of :attr:`fbo` in pixels.
    fbo : moderngl.Framebuffer
        The framebuffer to draw into (an offscreen one headless, the window's in window mode).
    mode : str
        ``"headless"`` or ``"window"``.
    """

    def __init__(self, ctx, fbo, size, mode, window=None, glfw=None, owned=()):
        self.ctx = ctx
        self.fbo = fbo
        self.size = tuple(size)
        self.mode = mode
        self._window = window
        self._glfw = glfw
        self._owned = list(owned)
        self._readback = None
        self._closed = False
        #: what drew the picture in :attr:`fbo` last (a scene repaints only what changed where it was itself)
        self.painter = None
        #: the monitor's refresh rate from its video mode (Hz; window mode), None where unknown
        self.refresh_hz = None

    def swap(self) -> int:
        """Show what was drawn: swap buffers (window) and wait for the GL to finish.

        Returns
        -------
        int
            ``time.monotonic_ns()`` right after the swap and ``glFinish`` returned (``t.shown``).
        """
        if self._window is not None:
            self._glfw.swap_buffers(self._window)
            self.ctx.finish()
            t = time.monotonic_ns()
            self._glfw.poll_events()
            return t
        self.ctx.finish()
        return time.monotonic_ns()

    def make_current(self) -> None:
        """Make this surface's context the current one of the thread (after another was used or closed)."""
        if self._window is not None:
            self._glfw.make_context_current(self._window)
        else:
            self.ctx.__enter__()  # moderngl: make current; left current on purpose (no __exit__)

    @property
    def should_close(self) -> bool:
        """True once the window was asked to close (Escape or the window manager); always False headless."""
        if self._window is None:
            return False
        return bool(self._glfw.window_should_close(self._window))

    def read_rgb(self) -> np.ndarray:
        """The picture in :attr:`fbo` as an image.

        Returns
        -------
        ndarray, shape (h, w, 3), uint8
            RGB, row 0 at the top (image coordinates).
        """
        w, h = self.size
        source = self.fbo
        if self._window is not None:
            # the window's own framebuffer cannot be read directly (glReadBuffer of an attachment):
            # blit it into an offscreen one first
            if self._readback is None:
                color = self.ctx.renderbuffer((w, h), components=4)
                self._readback = self.ctx.framebuffer(color_attachments=[color])
                self._owned += [color, self._readback]
            self.ctx.copy_framebuffer(self._readback, self.fbo)
            source = self._readback
        data = source.read(viewport=(0, 0, w, h), components=3, alignment=1)
        return np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3)[::-1].copy()

    def close(self) -> None:
        """Release the framebuffer, the context and the window (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        for obj in reversed(self._owned):
            obj.release()
        self.ctx.release()
        if self._window is not None:
            self._glfw.destroy_window(self._window)
            self._glfw.terminate()
            self._window = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _check_version(ctx) -> None:
    if ctx.version_code < GL_REQUIRED:
        renderer = ctx.info.get("GL_RENDERER", "?")
        ctx.release()
        raise DisplayError(f"OpenGL {ctx.version_code / 100:.1f} on {renderer}; the display needs {GL_REQUIRED / 100:.1f}")


def _headless(size) -> Surface:
    try:
        import moderngl
    except ImportError as exc:
        raise DisplayError(f"no GL: moderngl is not installed ({_first_line(exc)})") from None
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as exc:  # moderngl raises plain Exception when EGL has no display or device
        raise DisplayError(f"no GL: a headless EGL context could not be made ({_first_line(exc)})") from None
    _check_version(ctx)
    color = ctx.renderbuffer(size, components=4)
    depth = ctx.depth_renderbuffer(size)
    fbo = ctx.framebuffer(color_attachments=[color], depth_attachment=depth)
    return Surface(ctx, fbo, size, "headless", owned=[color, depth, fbo])


def _glfw_error(glfw) -> str:
    """The description of glfw's last error, one line ('' if none)."""
    try:
        _, desc = glfw.get_error()
    except Exception:  # an older glfw binding without get_error
        return ""
    if isinstance(desc, bytes):
        desc = desc.decode("utf-8", "replace")
    return (desc or "").strip().splitlines()[0] if desc else ""


def _escape_closes(window, key, scancode, action, mods):
    import glfw

    if key == glfw.KEY_ESCAPE and action == glfw.PRESS:
        glfw.set_window_should_close(window, True)


def _window(size, monitor, vsync, fullscreen) -> Surface:
    try:
        import glfw
    except ImportError as exc:
        raise DisplayError(f"no display: glfw is not installed ({_first_line(exc)})") from None
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise DisplayError("no display: neither DISPLAY nor WAYLAND_DISPLAY is set (use mode = \"headless\")")
    glfw.ERROR_REPORTING = "ignore"
    if not glfw.init():
        reason = _glfw_error(glfw) or "is an X or Wayland session running?"
        raise DisplayError(f"no display: glfw could not initialise ({reason})")
    try:
        monitors = glfw.get_monitors() or []
        if fullscreen:
            if not 0 <= monitor < len(monitors):
                raise DisplayError(f"monitor {monitor}: not connected ({len(monitors)} monitor(s) found)")
            mon = monitors[monitor]
            mode = glfw.get_video_mode(mon)
            width, height = mode.size.width, mode.size.height
            glfw.window_hint(glfw.REFRESH_RATE, mode.refresh_rate)
        else:
            mon = None
            width, height = size
            mode = glfw.get_video_mode(monitors[monitor]) if 0 <= monitor < len(monitors) else None
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 4)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 2)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
        glfw.window_hint(glfw.DEPTH_BITS, 24)
        glfw.window_hint(glfw.DOUBLEBUFFER, True)
        window = glfw.create_window(width, height, "vfish display", mon, None)
        if not window:
            reason = _glfw_error(glfw)
            raise DisplayError("no GL: glfw could not open an OpenGL 4.2 core window" + (f" ({reason})" if reason else ""))
        glfw.make_context_current(window)
        glfw.swap_interval(1 if vsync else 0)
        glfw.set_input_mode(window, glfw.CURSOR, glfw.CURSOR_HIDDEN)
        glfw.set_key_callback(window, _escape_closes)
        import moderngl

        try:
            ctx = moderngl.create_context(require=330)
        except Exception as exc:
            glfw.destroy_window(window)
            raise DisplayError(f"no GL: no context in the window ({_first_line(exc)})") from None
        _check_version(ctx)
        fb_size = tuple(glfw.get_framebuffer_size(window))
        fbo = ctx.detect_framebuffer()
        surface = Surface(ctx, fbo, fb_size, "window", window=window, glfw=glfw)
        surface.refresh_hz = float(mode.refresh_rate) if mode is not None and mode.refresh_rate > 0 else None
        return surface
    except BaseException:
        glfw.terminate()
        raise


def create_surface(mode: str = "headless", size=(1280, 720), monitor: int = 0, vsync: bool = True, fullscreen: bool = True) -> Surface:
    """Make the GL context and the surface the display draws into.

    Parameters
    ----------
    mode : {"headless", "window"}
        ``headless``: an EGL context and an offscreen framebuffer of ``size`` (tests, CI, offline render).
        ``window``: a glfw window, fullscreen on ``monitor`` at its current video mode (``size`` is used
        only when not fullscreen), swapping once per refresh when ``vsync``.
    size : (int, int)
        (width, height) in pixels.
    monitor : int
        Index into glfw's monitor list (window mode, fullscreen).
    vsync : bool
        Swap interval 1 (window mode).
    fullscreen : bool
        Fullscreen on ``monitor`` (window mode).

    Returns
    -------
    Surface

    Raises
    ------
    ValueError
        When ``mode`` or ``size`` is not valid.
    DisplayError
        When there is no display or no OpenGL (one line saying which).
    """
    if mode not in ("headless", "window"):
        raise ValueError(f"mode must be 'headless' or 'window', got {mode!r}")
    size = _check_size(size)
    if int(monitor) < 0:
        raise ValueError(f"monitor must be >= 0, got {monitor}")
    if mode == "headless":
        return _headless(size)
    return _window(size, int(monitor), bool(vsync), bool(fullscreen))


def surface_from_config(config, size=None, mode=None) -> Surface:
    """:func:`create_surface` with the mode, resolution, monitor, vsync and fullscreen of a DisplayConfig."""
    return create_surface(
        mode=mode or config.mode,
        size=size or config.size,
        monitor=config.monitor,
        vsync=config.vsync,
        fullscreen=config.fullscreen,
    )
