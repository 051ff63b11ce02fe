"""Overload detection on hand-built stats: which stage skips more than 1 % of its input over 5 s."""

import pytest

from rig.overload import HINTS, OverloadWatch, stage_input


def feed(watch, stage, per_s, skipped_per_s, seconds, t0=0.0, base=(0, 0)):
    """Stats once a second: ``per_s`` inputs a second of which ``skipped_per_s`` were skipped."""
    n, s = base
    for i in range(seconds + 1):
        watch.update(stage, t0 + i, n + i * per_s, s + i * skipped_per_s)
    return n + seconds * per_s, s + seconds * skipped_per_s


def test_a_stage_that_skips_more_than_1_percent_over_5_s_is_named_with_what_to_lower():
    watch = OverloadWatch()
    feed(watch, "tracker", 200, 3, 6)  # 1.5 %
    feed(watch, "animator", 200, 1, 6)  # 0.5 %: fine
    (o,) = watch.overloaded()
    assert (o.stage, o.skipped, o.input, o.seconds) == ("tracker", 15, 1000, 5.0)
    assert str(o) == ("tracker is overloaded: it skipped 1.5 % of its input over the last 5 s (15 of 1000); "
                      "lower --fps or --size (the tracker cannot track every frame)")


def test_only_the_last_5_s_count_so_an_overload_ends():
    watch = OverloadWatch()
    base = feed(watch, "tracker", 200, 20, 6)
    assert [o.stage for o in watch.overloaded()] == ["tracker"]
    feed(watch, "tracker", 200, 0, 6, t0=6.0, base=base)  # it keeps up again
    assert watch.overloaded() == []


def test_a_short_burst_is_not_judged_before_the_window_has_passed():
    watch = OverloadWatch()
    feed(watch, "tracker", 200, 100, 3)
    assert watch.overloaded() == []


def test_a_restarted_node_starts_its_window_again():
    watch = OverloadWatch()
    feed(watch, "tracker", 200, 50, 6)
    watch.update("tracker", 7.0, 10, 0)  # the node restarted: its counts are from zero
    assert watch.overloaded() == []


@pytest.mark.parametrize("name, counts, figures, expected", [
    ("capture", {"processed": 950}, {"camera_dropped": 50}, (1000, 50)),
    ("tracker", {"received": 900, "skipped": 100}, {}, (1000, 100)),
    ("display.main", {"received": 60}, {}, (60, 0)),
])
def test_a_stages_input_is_what_reached_it_and_what_it_skipped(name, counts, figures, expected):
    assert stage_input(name, counts, figures) == expected


def test_the_camera_and_the_display_say_what_to_lower():
    watch = OverloadWatch()
    feed(watch, "capture", 200, 10, 5)
    feed(watch, "display.main", 60, 5, 5)
    hints = {o.stage: o.hint for o in watch.overloaded()}
    assert hints == {"capture": HINTS["capture"], "display.main": HINTS["display"]}
    assert "--display-size" in hints["display.main"] and "--fps" in hints["capture"]
