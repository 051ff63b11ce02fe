"""What the page shows, from hand-built headers: node panels, end-to-end latency once per frame, the
displays' virtual fish, the trial."""

import pytest

from console.state import ConsoleState, SecondSeries, display_name


def stats(name, processed_hz=200.0, p50=1.5, p99=3.0, skipped=2, errors=1, **figures):
    return {"name": name, "pid": 42, "uptime_s": 5.0, "rates": {"processed_hz": processed_hz, "received_hz": processed_hz},
            "counts": {"skipped": skipped, "errors": errors, "errors_wire": 1},
            "figures": {"latency_ms": {"n": 10, "p50": p50, "p99": p99}, **figures}}


def shown(frame, exposure, shown_ns, epoch=0):
    return {"frame": frame, "epoch": epoch, "t": {"exposure": exposure, "shown": shown_ns}, "stimulus_seq": 1, "refresh": 1, "missed": 0}


def test_display_names_from_topics():
    assert display_name("shown.left") == "left"
    assert display_name("stimulus.main") == "main"
    assert display_name("shown") == "main"


def test_node_panel_up_then_down():
    s = ConsoleState(["capture", "tracker"], {"main": (500, 300)}, stats_interval_s=1.0)
    s.on_stats(stats("capture", behaviour="x"), now=100.0)
    panel = s.node_panel("capture", now=101.0)
    assert panel["state"] == "up" and panel["rate_hz"] == 200.0
    assert panel["skipped"] == 2 and panel["errors"] == 2
    assert panel["p50_ms"] == 1.5 and panel["p99_ms"] == 3.0
    assert panel["figures"] == {"behaviour": "x"}
    assert panel["history"] == [[-1.0, 1.5, 1.5]]
    assert s.node_panel("capture", now=103.5)["state"] == "down"  # silent for 3 intervals
    assert s.node_panel("tracker", now=101.0) == {"name": "tracker", "state": "down", "seen": False}


def test_a_node_not_in_the_list_gets_a_panel():
    s = ConsoleState(["capture"], {})
    s.on_stats(stats("trials"), now=1.0)
    assert [p["name"] for p in s.snapshot(1.0)["nodes"]] == ["capture", "trials"]


def test_end_to_end_counts_the_first_shown_of_each_frame():
    s = ConsoleState([], {"main": (500, 300)})
    assert s.on_shown("shown.main", shown(7, 1_000_000, 21_000_000), now=10.2) == 20.0
    assert s.on_shown("shown.main", shown(7, 1_000_000, 38_000_000), now=10.3) is None  # a repeat of frame 7
    assert s.on_shown("shown.main", shown(7, 5_000_000, 15_000_000, epoch=1), now=10.4) == 10.0  # a new epoch
    assert s.on_shown("shown.main", shown(8, 2_000_000, 32_000_000), now=11.5) == 30.0
    assert s.on_shown("shown.main", {"frame": 9, "t": {"shown": 5}}, now=11.6) is None  # no exposure stamp
    e2e = s.snapshot(11.6)["end_to_end"]["main"]
    assert e2e["history"] == [[-1.6, 15.0, 19.9], [-0.6, 30.0, 30.0]]
    assert e2e["recent"]["n"] == 3 and e2e["recent"]["p50"] == 20.0


def test_the_virtual_fish_of_each_display():
    s = ConsoleState([], {"left": (500, 300), "right": (400, 250)})
    s.on_stimulus("stimulus.left", {"x_mm": 10.0, "y_mm": -5.0, "depth_mm": 30.0, "heading": 1.0, "behaviour": "court",
                                    "bends": [0.0], "frame": 3}, now=5.0)
    snap = s.snapshot(5.5)["displays"]
    assert snap["right"] == {"width_mm": 400.0, "height_mm": 250.0, "fish": None}
    fish = snap["left"]["fish"]
    assert (fish["x_mm"], fish["y_mm"], fish["depth_mm"], fish["heading"], fish["behaviour"]) == (10.0, -5.0, 30.0, 1.0, "court")
    assert fish["age_s"] == 0.5 and fish["blank"] is False


def test_trial_view_from_the_trials_node():
    s = ConsoleState([], {})
    assert s.snapshot(0.0)["trial"] is None
    s.on_stats(stats("trials", phase="test", time_left_s=42.5, time_in_zone_s={"A": 3.0, "B": 1.0},
                     preference_index=0.5, internal=1), now=1.0)
    assert s.snapshot(1.0)["trial"] == {"phase": "test", "time_left_s": 42.5, "time_in_zone_s": {"A": 3.0, "B": 1.0},
                                        "preference_index": 0.5}


def test_second_series_keeps_one_minute():
    series = SecondSeries(60)
    for second in range(100):
        series.add(second + 0.5, float(second))
    points = series.points(99.5)
    assert len(points) == 60 and points[0] == [-59.5, 40.0, 40.0] and points[-1] == [-0.5, 99.0, 99.0]
    assert series.recent(99.5, seconds=2.0) == {"n": 3, "p50": 98.0, "p99": 98.98}


def test_answers_keep_the_last_twenty():
    s = ConsoleState([], {})
    for i in range(25):
        s.on_answer({"command": "mark", "ok": True, "answer": str(i)})
    answers = s.snapshot(0.0)["answers"]
    assert len(answers) == 20 and answers[-1]["answer"] == "24" and answers[0]["answer"] == "5"
