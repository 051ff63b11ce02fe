"""Presenter, the display's one refresh loop: late latching, t.shown, missed refreshes, validation, marker.

Real GL (the session's EGL surface) on a fake clock: the render "takes" what the test says.
"""

import threading

import numpy as np
import pytest

from display.presenter import Presenter
from tests.display.test_context import xvfb_display  # noqa: F401 (a fixture)
from display.timing import HeadlessClock
from rig.config import FishConfig

pytestmark = pytest.mark.gl

STIM = {"x_mm": 0.0, "y_mm": 0.0, "depth_mm": 0.0, "heading": 0.0, "bends": [0.0] * 7, "t_show": 0}
P = 10_000_000  # 100 Hz
MS = 1_000_000


class FakeTime:
    def __init__(self):
        self.t = 10**12
        self.render_ns = 2 * MS

    def clock(self):
        return self.t

    def sleep(self, seconds):
        self.t += int(round(seconds * 1e9))


@pytest.fixture
def presenter(gl_surface, small_config):
    ft = FakeTime()
    small_config.latch_margin_ms = 1.0
    p = Presenter(small_config, FishConfig(), surface=gl_surface, clock=HeadlessClock(100.0, clock=ft.clock), sleep=ft.sleep)
    draw = p.scene.draw

    def slow_draw(stimulus):
        draw(stimulus)
        ft.t += ft.render_ns

    p.scene.draw = slow_draw
    p.fake_time = ft
    yield p
    p.scene.release()  # the session's surface stays open


def refresh(p, stimulus=None):
    plan = p.plan()
    assert p.wait_for_latch()
    assert p.fake_time.t == plan.t_latch
    return plan, p.show(stimulus)


def test_background_until_the_first_stimulus_then_the_fish(presenter, gl_surface):
    presenter.fake_time.render_ns = MS // 2  # within the 1 ms margin
    _, first = refresh(presenter)
    assert not first.drew and first.refresh == 1
    blank = gl_surface.read_rgb()
    assert np.ptp(blank.reshape(-1, 3), axis=0).max() == 0  # only the wall
    _, shown = refresh(presenter, STIM)
    assert shown.drew and shown.refresh == 2 and shown.missed == 0
    with_fish = gl_surface.read_rgb()
    assert np.abs(with_fish.astype(int) - blank).max() > 50
    _, again = refresh(presenter)  # the last stimulus again
    assert again.drew
    np.testing.assert_array_equal(gl_surface.read_rgb(), with_fish)


def test_latches_render_p99_plus_margin_before_the_refresh_and_shows_at_it(presenter):
    ft = presenter.fake_time
    start = ft.t
    plan = presenter.plan()
    assert plan.t_next == start + P  # the grid starts one period on
    assert plan.t_latch == plan.t_next - 1 * MS  # no render measured yet: the margin alone
    _, shown = refresh(presenter, STIM)
    # ready 2 ms after the latch, 1 ms after its refresh: late, so t.shown is the finish and the
    # refresh is missed; the margin grows by what it was late by
    assert shown.t_shown_ns == plan.t_latch + 2 * MS
    assert shown.late_ms == pytest.approx(1.0) and shown.missed == 0  # nothing was on the screen before it
    assert presenter.timer.margin_ns == 2 * MS
    plan2, shown2 = refresh(presenter, STIM)
    # the late picture reached the screen at start + 2P; the next refresh is start + 3P, latched
    # render p99 (2 ms) + margin (2 ms) before it
    assert plan2.t_next == start + 3 * P and plan2.t_latch == plan2.t_next - 4 * MS
    assert shown2.t_shown_ns == plan2.t_next  # ready 2 ms early: shown at the refresh
    assert shown2.missed == 0 and shown2.missed_total == 0
    assert ft.t == plan2.t_next  # the loop slept until the refresh, as a swap blocks
    plan3, shown3 = refresh(presenter, STIM)
    assert plan3.t_next == start + 4 * P and shown3.t_shown_ns == plan3.t_next and shown3.missed == 0
    assert shown3.render_ms == pytest.approx(2.0)


def test_a_slow_refresh_counts_the_refreshes_it_missed(presenter):
    refresh(presenter, STIM)
    refresh(presenter, STIM)
    presenter.fake_time.render_ns = 37 * MS  # 3.7 periods
    plan, slow = refresh(presenter, STIM)
    assert slow.t_shown_ns == plan.t_latch + 37 * MS
    # ready 3.3 periods after its refresh: it and the next three kept the old picture
    assert slow.missed == 4 and slow.late_ms == pytest.approx(33.0, abs=0.05)  # the on-time refresh took a little margin back
    presenter.fake_time.render_ns = 2 * MS
    _, back = refresh(presenter, STIM)
    assert back.missed == 0 and back.missed_total == slow.missed_total


def test_a_blank_stimulus_empties_the_tank(presenter, gl_surface):
    presenter.fake_time.render_ns = MS // 2
    refresh(presenter)
    blank = gl_surface.read_rgb()
    refresh(presenter, STIM)
    assert np.abs(gl_surface.read_rgb().astype(int) - blank).max() > 50
    _, shown = refresh(presenter, {"blank": True, "t_show": 0})
    assert not shown.drew and presenter.last is None
    np.testing.assert_array_equal(gl_surface.read_rgb(), blank)


def test_a_bad_stimulus_raises_before_drawing(presenter):
    refresh(presenter, STIM)
    t = presenter.fake_time.t
    with pytest.raises(ValueError, match="heading"):
        presenter.show(dict(STIM, heading=None))
    assert presenter.fake_time.t == t  # nothing drawn
    assert presenter.last is STIM
    _, shown = refresh(presenter)
    assert shown.drew


def test_wait_for_latch_ends_when_asked_to_stop(presenter):
    stop = threading.Event()
    stop.set()
    assert presenter.wait_for_latch(stop) is False


def test_the_photodiode_marker_flips_with_each_new_stimulus(gl_surface, small_config):
    small_config.marker = True
    small_config.marker_px = 8
    small_config.marker_corner = "top-left"
    ft = FakeTime()
    p = Presenter(small_config, FishConfig(), surface=gl_surface, clock=HeadlessClock(100.0, clock=ft.clock), sleep=ft.sleep)
    try:
        levels, corners = [], []
        for stim in (None, STIM, None, STIM, STIM):
            p.wait_for_latch()
            levels.append(p.show(stim).marker)
            img = gl_surface.read_rgb()
            corners.append((int(img[0, 0, 0]), int(img[7, 7, 0]), int(img[8, 8, 0]) not in (0, 255)))
        assert levels == [0, 1, 1, 0, 1]
        assert [c[:2] for c in corners] == [(0, 0), (255, 255), (255, 255), (0, 0), (255, 255)]
        assert all(c[2] for c in corners)  # the square is 8 px: the wall beyond it
    finally:
        p.scene.release()


WINDOW_LOOP = r"""
import json
from display.config import DisplayConfig
from display.presenter import Presenter
from tests.display.test_context import xvfb_display  # noqa: F401 (a fixture)
from rig.config import FishConfig

config = DisplayConfig(mode="window", width_mm=100.0, height_mm=56.25, marker=True)
p = Presenter(config, FishConfig())
out = []
for i in range(12):
    plan = p.plan()
    p.wait_for_latch()
    s = p.show(dict(STIM) if i % 2 else None)
    out.append([plan.t_next, plan.t_latch, s.t_shown_ns, s.refresh, s.marker])
print(json.dumps({"refresh_hz": p.surface.refresh_hz, "period_ns": p.clock.period_ns, "out": out,
                  "error": p.surface.ctx.error}))
p.close()
""".replace("dict(STIM)", repr(STIM))


def test_window_mode_latches_on_the_monitors_refresh(xvfb_display):
    import json
    import os
    import subprocess
    import sys

    env = dict(os.environ, DISPLAY=xvfb_display, LP_NUM_THREADS="1")
    env.pop("WAYLAND_DISPLAY", None)
    proc = subprocess.run([sys.executable, "-c", WINDOW_LOOP], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    assert r["error"] == "GL_NO_ERROR"
    out = r["out"]
    assert all(b[2] > a[2] for a, b in zip(out, out[1:]))  # t.shown after each swap, increasing
    assert all(t_latch <= t_next for t_next, t_latch, *_ in out)
    assert out[0][1] == out[0][0]  # before the first swap no refresh is known: it draws at once
    assert [o[4] for o in out] == [0, 1, 1, 0, 0, 1, 1, 0, 0, 1, 1, 0]  # the marker flips with each new stimulus
    assert out[-1][3] >= 12
    if r["refresh_hz"]:  # the video mode's rate starts the measured period
        assert r["period_ns"] > 0


def test_a_late_stimulus_may_be_waited_for_until_the_render_p99_no_longer_fits(presenter):
    refresh(presenter, STIM)  # a 2 ms render, 1 ms late: the margin is 2 ms now
    plan = presenter.plan()
    assert plan.t_latch == plan.t_next - 4 * MS  # render p99 2 ms + margin 2 ms
    assert presenter.wait_deadline() == plan.t_next - 2 * MS  # the margin may be waited, not the render
    presenter.timer.add(20 * MS)  # a p99 longer than the period: the lead is the period, the wait the margin's floor
    presenter._plan = None
    plan = presenter.plan()
    assert plan.t_latch == plan.t_next - P
    assert presenter.wait_deadline() == plan.t_latch + 1 * MS


@pytest.mark.parametrize("step_us", [100, 700, 1500, 2900, 4300])
def test_the_wait_for_the_refresh_never_asks_for_a_negative_sleep(presenter, step_us):
    # the clock moves between readings (it does on a busy machine): a sleep computed from a second
    # reading can be negative, and time.sleep raises on it
    ft = presenter.fake_time
    ticking = ft.clock

    def clock():
        ft.t += step_us * 1000  # every reading is a little later than the last
        return ticking()

    def strict_sleep(seconds):
        if seconds < 0:
            raise ValueError("sleep length must be non-negative")
        ft.sleep(seconds)

    presenter._now, presenter._sleep = clock, strict_sleep
    presenter.clock._clock = clock
    for i in range(40):
        ft.render_ns = (i * 937 * step_us) % (3 * MS)  # renders of every length up to 3 ms
        plan = presenter.plan()
        presenter.wait_for_latch()
        shown = presenter.show(STIM)
        assert shown.t_shown_ns >= plan.t_next or shown.late_ms > 0
