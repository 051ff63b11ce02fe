"""RefreshClock: missed refreshes from swap intervals, and headless pacing, on a fake clock."""

import pytest

from display.timing import RefreshClock

P = 10_000_000  # 100 Hz: 10 ms in ns


class FakeTime:
    """A clock that only moves when told to, and a sleep that moves it."""

    def __init__(self, t=1_000_000_000):
        self.t = t
        self.sleeps = []

    def clock(self):
        return self.t

    def sleep(self, seconds):
        self.sleeps.append(seconds)
        self.t += int(round(seconds * 1e9))


@pytest.mark.parametrize(
    "interval, missed",
    [(P, 0), (int(1.5 * P), 0), (int(1.51 * P), 1), (2 * P, 1), (int(3.4 * P), 2), (10 * P, 9), (int(0.4 * P), 0)],
)
def test_missed_in_one_interval(interval, missed):
    assert RefreshClock(100.0).missed_in(interval) == missed


def test_on_swap_counts_refreshes_and_misses():
    rc = RefreshClock(100.0)
    t = 5 * P
    swaps = [t, t + P, t + 2 * P, t + 4 * P, t + 5 * P, t + 9 * P]
    missed = [rc.on_swap(s) for s in swaps]
    assert missed == [0, 0, 0, 1, 0, 3]
    assert rc.missed == 4
    assert rc.refresh == 6 + 4
    assert rc.last_interval_ns == 4 * P
    assert rc.stats() == {"refresh": 10, "missed": 4, "refresh_hz": 100.0}
    with pytest.raises(ValueError, match="backwards"):
        rc.on_swap(t)
    rc.reset()
    assert (rc.refresh, rc.missed, rc.last_interval_ns) == (0, 0, None)


def test_wait_paces_at_the_refresh_rate():
    ft = FakeTime()
    rc = RefreshClock(100.0, clock=ft.clock, sleep=ft.sleep)
    start = ft.t
    ticks = []
    for _ in range(4):
        ticks.append(rc.wait())
        ft.t += P // 4  # the frame's work takes a quarter period
    assert ticks == [start, start + P, start + 2 * P, start + 3 * P]
    assert ft.sleeps == [pytest.approx(0.75 * P / 1e9)] * 3
    assert rc.missed == 0 and rc.refresh == 4


def test_wait_counts_and_skips_missed_refreshes():
    ft = FakeTime()
    rc = RefreshClock(100.0, clock=ft.clock, sleep=ft.sleep)
    start = rc.wait()
    ft.t += int(3.2 * P)  # a slow frame: instants +1P and +2P are gone, +3P is 0.2 P late
    tick = rc.wait()
    assert tick == start + 3 * P
    assert rc.missed == 2 and rc.refresh == 4
    assert ft.sleeps == []  # late instants are used at once, never slept for
    ft.t += int(0.1 * P)
    assert rc.wait() == start + 4 * P  # back on schedule, no burst
    assert rc.missed == 2


def test_refresh_rate_must_be_positive():
    with pytest.raises(ValueError, match="refresh_hz"):
        RefreshClock(0.0)
