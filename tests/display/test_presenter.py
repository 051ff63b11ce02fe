"""Presenter: one refresh per show(), newest stimulus, t.shown after the finish, missed refreshes."""

import time

import numpy as np
import pytest

from display.presenter import Presenter
from display.timing import RefreshClock
from rig.config import FishConfig

pytestmark = pytest.mark.gl

STIM = {"x_mm": 0.0, "y_mm": 0.0, "depth_mm": 0.0, "heading": 0.0, "bends": [0.0] * 7, "t_show": 0}


class FakeTime:
    def __init__(self):
        self.t = 10**12

    def clock(self):
        return self.t

    def sleep(self, seconds):
        self.t += int(round(seconds * 1e9))


@pytest.fixture
def presenter(gl_surface, small_config):
    ft = FakeTime()
    p = Presenter(small_config, FishConfig(), surface=gl_surface, clock=RefreshClock(100.0, clock=ft.clock, sleep=ft.sleep))
    p.fake_time = ft
    yield p
    p.scene.release()  # the session's surface stays open


def test_background_until_the_first_stimulus_then_the_fish(presenter, gl_surface):
    first = presenter.show(None)
    assert not first.drew and first.refresh == 1
    blank = gl_surface.read_rgb()
    assert np.ptp(blank.reshape(-1, 3), axis=0).max() == 0  # only the wall
    before = time.monotonic_ns()
    shown = presenter.show(STIM)
    assert shown.drew and shown.refresh == 2 and shown.missed == 0
    assert before <= shown.t_shown_ns <= time.monotonic_ns()
    with_fish = gl_surface.read_rgb()
    assert np.abs(with_fish.astype(int) - blank).max() > 50
    again = presenter.show(None)  # the last stimulus again
    assert again.drew
    np.testing.assert_array_equal(gl_surface.read_rgb(), with_fish)


def test_a_bad_stimulus_raises_before_drawing(presenter):
    presenter.show(STIM)
    with pytest.raises(ValueError, match="heading"):
        presenter.show(dict(STIM, heading=None))
    assert presenter.last is STIM
    assert presenter.show(None).drew


def test_headless_missed_refreshes_are_counted(presenter):
    presenter.show(STIM)
    presenter.fake_time.t += 37_000_000  # 3.7 periods at 100 Hz: instants +1, +2, +3 are gone
    shown = presenter.show(STIM)
    assert shown.missed == 3 and shown.missed_total == 3
    assert presenter.show(STIM).missed == 0
