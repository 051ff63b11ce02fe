"""RefreshClock and LatchTimer: refresh instants, missed refreshes and the latch lead, on a fake clock."""

import numpy as np
import pytest

from display.timing import HeadlessClock, LatchTimer, RefreshClock

P = 10_000_000  # 100 Hz: 10 ms in ns
MS = 1_000_000


class FakeTime:
    def __init__(self, t=1_000_000_000):
        self.t = t

    def clock(self):
        return self.t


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
    assert [rc.on_swap(s) for s in swaps] == [0, 0, 0, 1, 0, 3]
    assert rc.missed == 4
    assert rc.refresh == 6 + 4
    assert rc.last_interval_ns == 4 * P
    assert rc.stats() == {"refresh": 10, "missed": 4, "refresh_hz": 100.0}
    with pytest.raises(ValueError, match="backwards"):
        rc.on_swap(t)
    rc.reset()
    assert (rc.refresh, rc.missed, rc.last_interval_ns) == (0, 0, None)


def test_window_mode_measures_the_monitors_real_period():
    # the video mode says 100 Hz, the monitor really refreshes every 10.4 ms (96.15 Hz)
    rc = RefreshClock(100.0)
    real = 10_400_000
    for i in range(20):
        rc.on_swap(i * real)
    assert rc.period_ns == real
    assert rc.missed == 0
    # the next refresh follows the last swap by whole real periods
    last = 19 * real
    assert rc.next_refresh(last + 1) == last + real
    assert rc.next_refresh(last + real + 5) == last + 2 * real
    # and a miss is counted against the real period: 2 real periods later is one missed refresh
    assert rc.on_swap(last + 2 * real) == 1


def test_window_mode_before_the_first_swap_draws_at_once():
    rc = RefreshClock(60.0)
    assert rc.next_refresh(12345) == 12345


def test_headless_grid_and_missed_refreshes():
    ft = FakeTime()
    rc = HeadlessClock(100.0, clock=ft.clock)
    t0 = ft.t
    first = rc.next_refresh()
    assert first == t0 + P  # the grid starts one period from the first question
    assert rc.next_refresh(first - 1) == first and rc.next_refresh(first) == first + P
    assert rc.on_shown(first - 2 * MS) == 0  # ready before its refresh: shown at the refresh
    assert rc.on_shown(first + P - MS) == 0
    # ready 3.5 ms after refresh first + 2P: it reaches the screen at first + 3P; 2P was missed
    assert rc.on_shown(first + 2 * P + 3 * MS + 500_000) == 1
    assert rc.refresh == 4 and rc.missed == 1
    assert rc.last_interval_ns == 2 * P


def test_refresh_rate_must_be_positive():
    with pytest.raises(ValueError, match="refresh_hz"):
        RefreshClock(0.0)


def test_latch_lead_is_the_render_p99_plus_the_margin():
    lt = LatchTimer(1 * MS)
    assert lt.p99_ns == 0 and lt.lead_ns(P) == 1 * MS
    for r in (2 * MS, 3 * MS, 2 * MS):
        lt.add(r)
    assert lt.p99_ns == 3 * MS  # the maximum below 100 renders
    assert lt.lead_ns(P) == 4 * MS
    for _ in range(200):
        lt.add(2 * MS)
    lt.add(9 * MS)  # two slower renders in 204 do not move the p99
    assert lt.p99_ns == 2 * MS
    assert lt.lead_ns(2 * MS) == 2 * MS  # never more than a period


def test_latch_margin_grows_after_a_miss_and_settles_back():
    lt = LatchTimer(1 * MS, settle=10)
    lt.on_refresh(late_ns=2 * MS, period_ns=P)
    assert lt.margin_ns == 3 * MS  # the floor plus what it was late by
    lt.on_refresh(late_ns=1 * MS, period_ns=P)
    assert lt.margin_ns == 4 * MS
    lt.on_refresh(late_ns=50 * MS, period_ns=P)
    assert lt.margin_ns == 4 * MS + P // 4  # a stall adds at most a quarter period
    for _ in range(3):
        lt.on_refresh(late_ns=P, period_ns=P)
    assert lt.margin_ns == P  # at most a period
    lt.on_refresh(late_ns=-1, period_ns=P)
    assert lt.margin_ns == P - (P - 1 * MS) // 10  # each good refresh takes back a tenth of the excess
    for _ in range(9):
        lt.on_refresh(late_ns=0, period_ns=P)
    excess = (lt.margin_ns - 1 * MS) / (P - 1 * MS)
    assert 0.9**10 - 0.01 < excess < 0.9**10 + 0.01  # one time constant: about a third is left
    for _ in range(10 * 200):
        lt.on_refresh(late_ns=0, period_ns=P)
    assert 1 * MS <= lt.margin_ns < 1 * MS + 10  # back to the floor, never below it
    with pytest.raises(ValueError, match="margin_ns"):
        LatchTimer(-1)


def test_an_occasional_miss_does_not_hold_the_margin_up():
    # a miss 1 ms late every 5th refresh: the margin settles near floor + settle * 1/5 * 1 ms, it does not
    # climb to a period (as when only settle good refreshes in a row took any back)
    lt = LatchTimer(1 * MS, settle=10)
    for i in range(2000):
        lt.on_refresh(late_ns=1 * MS if i % 5 == 0 else 0, period_ns=P)
    assert 1 * MS + 1 * MS < lt.margin_ns < 1 * MS + 4 * MS


def test_after_a_burst_of_late_refreshes_the_lead_comes_back_down():
    """At 60 Hz with the defaults (300 renders, settle 120): renders of 2 ms, then 5 of 25 ms that miss
    their refreshes (a loaded machine), then 2 ms again. The lead jumps to a period, stays while the slow
    renders are in the p99's window (5 s), then falls back to 2 ms plus the floor: it never only grows."""
    period = 16_666_667
    lt = LatchTimer(1 * MS)

    def refresh(render_ns):
        lead = lt.lead_ns(period)
        lt.add(render_ns)
        lt.on_refresh(render_ns - lead, period)  # latched `lead` before the refresh, ready `render` after the latch
        return lead

    for _ in range(1200):
        refresh(2 * MS)
    assert 3 * MS <= lt.lead_ns(period) < 3 * MS + 20_000  # the render p99 and the floor
    for _ in range(5):
        refresh(25 * MS)
    assert lt.lead_ns(period) == period  # five misses: the margin and the p99 both went up
    after = [refresh(2 * MS) for _ in range(900)]
    assert after[0] == period
    assert all(b <= a for a, b in zip(after, after[1:]))  # down, never up again, while renders are quick
    assert after[290] == period  # the slow renders still in the window: their p99 holds the lead
    assert after[300] < 4.5 * MS  # out of the window: the p99 is 2 ms, the margin's excess a third of a period's
    assert after[-1] < 3 * MS + 20_000  # 15 s on: back to the render p99 plus the floor


def test_the_render_p99_is_numpys_over_the_window():
    rng = np.random.default_rng(5)
    lt = LatchTimer(0, window=300)
    renders = []
    for i in range(1000):
        r = int(rng.lognormal(15, 0.6)) if i % 7 else int(rng.uniform(0, 3e7))
        lt.add(r)
        renders.append(r)
        kept = np.array(renders[-300:])
        want = kept.max() if kept.size < 100 else np.percentile(kept, 99)
        assert abs(lt.p99_ns - want) <= 1, i


def test_a_stimulus_after_the_wait_widens_the_margin_and_good_refreshes_take_it_back():
    lt = LatchTimer(1 * MS, settle=10)
    for _ in range(5):
        lt.add(3 * MS)
    lt.on_stimulus_missed(P)
    assert lt.margin_ns == 1 * MS + P // 8  # the latch an eighth of a period earlier, the wait after it longer
    assert lt.lead_ns(P) == 3 * MS + 1 * MS + P // 8
    for _ in range(20):
        lt.on_stimulus_missed(P)
    assert lt.margin_ns == P  # never more than a period
    for _ in range(10 * 200):
        lt.on_refresh(late_ns=0, period_ns=P)
    assert 1 * MS <= lt.margin_ns < 1 * MS + 10
