"""The animator node in a thread: one stimulus.NAME per announced refresh of display NAME, predicted."""

import threading

import numpy as np
import pytest

from animator.node import AnimatorNode
from rig import wire
from rig.config import load_config
from tests.rig.support import wait_for as _wait_for


def wait_for(predicate, timeout=30.0, every=0.01):
    """A generous deadline: the shared machine can hold a node's thread up for seconds."""
    return _wait_for(predicate, timeout=timeout, every=every)

MS = 1_000_000
N_BONES = 8


def pose_fields(x, y, heading=0.0):
    mid = [[x + 10.0 * i * np.cos(heading + np.pi), y + 10.0 * i * np.sin(heading + np.pi)] for i in range(21)]
    return {"found": True, "confidence": 1.0, "head": [x, y], "tail": mid[-1], "heading": heading, "midline": mid,
            "bones": [heading + np.pi] * N_BONES, "length": 200.0, "area": 4000.0, "contour": mid}


@pytest.fixture
def rig(tmp_path):
    made = []

    def start(displays=("main",)):
        config = load_config(None, {"rig": {"runtime_dir": str(tmp_path), "nodes": ["tracker", "animator", "display"],
                                            "displays": list(displays), "stats_interval_s": 0.2}})
        tracker = wire.Publisher(config.rig.endpoint("tracker"), hwm=100)
        screens = {d: wire.Publisher(config.rig.endpoint(f"display.{d}"), hwm=100) for d in displays}
        node = AnimatorNode(config, install_signals=False)
        sub = wire.Collector([config.rig.endpoint("animator")], ["stimulus.", "stats."])
        thread = threading.Thread(target=node.run)
        thread.start()
        made.append((node, thread, tracker, screens, sub))
        assert wait_for(lambda: tracker.subscribers("pose") >= 1 and all(s.subscribers("shown.") >= 1 for s in screens.values()))
        return node, tracker, screens, sub

    yield start
    for node, thread, tracker, screens, sub in made:
        node.runtime.stop.set()
        thread.join(5)
        node.close()
        for s in (tracker, *screens.values(), sub):
            s.close()


def announce(screen, display, lead_ms=20.0, latch_ms=4.0):
    """A display's shown.NAME: its next refresh ``lead_ms`` from now, latched ``latch_ms`` before it."""
    t_next = wire.now_ns() + int(lead_ms * MS)
    screen.publish(f"shown.{display}", {"stimulus_seq": -1, "refresh": 1, "missed": 0, "t_next": t_next,
                                        "t_latch": t_next - int(latch_ms * MS)}, frame=-1, t={"shown": wire.now_ns()})
    return t_next, t_next - int(latch_ms * MS)


def stimuli(sub, got, topic):
    got.extend(sub.receive_waiting(20))
    return [m for m in got if m.topic == topic]


def test_one_stimulus_per_refresh_just_before_its_latch_with_the_fish_predicted(rig):
    node, tracker, screens, sub = rig()
    # a fish swimming +x at 1000 px/s, seen at 200 fps
    t0 = wire.now_ns() - 95 * MS
    for i in range(20):
        t_exp = t0 + i * 5 * MS
        tracker.publish("pose", pose_fields(100.0 + 5.0 * i, 300.0), frame=i, t={"exposure": t_exp, "tracked": t_exp + MS})
        assert wait_for(lambda: node._frame == i)  # newest first: one at a time, or it takes only the last
    got = []
    t_next, t_latch = announce(screens["main"], "main", lead_ms=60.0)
    period = node.links["main"].period_ns
    # the display says nothing more: the refreshes after it are paced at its rate, none repeated
    assert wait_for(lambda: sum(m.header["t_show"] > t_next for m in stimuli(sub, got, "stimulus.main")) >= 3)
    shows = [m.header["t_show"] for m in stimuli(sub, got, "stimulus.main")]
    assert all(b > a for a, b in zip(shows, shows[1:]))  # one per refresh
    # the announced refresh (or, where this machine held the animator up past its latch, a later one)
    m = next(m for m in stimuli(sub, got, "stimulus.main") if m.header["t_show"] >= t_next and (m.header["t_show"] - t_next) % period == 0)
    assert m.frame == 19 and m.t["exposure"] == t0 + 95 * MS and m.t["received"] <= m.t["animated"]
    # published just before its latch (4 ms before it): not earlier than the lead (0.8 ms) and some slack
    assert m.header["t_show"] - 4 * MS - 3 * MS <= m.t["animated"]
    t_next = m.header["t_show"]
    live = m.header["live"]
    assert live["head"] == [195.0, 300.0]
    horizon_s = (t_next - (t0 + 95 * MS)) / 1e9
    assert live["horizon_ms"] == pytest.approx(horizon_s * 1e3, abs=1e-3)
    np.testing.assert_allclose(live["predicted"], [195.0 + 1000.0 * min(horizon_s, 0.1), 300.0], atol=1e-3)  # capped at 0.1 s
    assert live["speed_px_s"] == pytest.approx(1000.0, rel=1e-6)


def test_each_display_gets_its_own_fish_on_its_own_refreshes(rig):
    node, tracker, screens, sub = rig(("left", "right"))
    assert node.switch_behaviour("static", display="right") == "static on right"
    assert node.links["left"].animator.behaviour == "cruise" and node.links["right"].animator.behaviour == "static"
    with pytest.raises(ValueError, match="no display 'middle'"):
        node.switch_behaviour("static", display="middle")
    got = []
    left, _ = announce(screens["left"], "left", lead_ms=150.0)
    right, _ = announce(screens["right"], "right", lead_ms=250.0)
    period = node.links["left"].period_ns

    def on_its_refreshes(topic, t_next):
        # the announced refresh, or (where this machine held the animator up past the latch) a later one
        return [m for m in got if m.topic == topic and m.header["t_show"] >= t_next and (m.header["t_show"] - t_next) % period == 0]

    def both():
        got.extend(sub.receive_waiting(20))
        return on_its_refreshes("stimulus.left", left) and on_its_refreshes("stimulus.right", right)

    assert wait_for(both)
    assert on_its_refreshes("stimulus.right", right)[0].header["behaviour"] == "static"
    assert on_its_refreshes("stimulus.left", left)[0].header["behaviour"] == "cruise"
    assert wait_for(lambda: any(m.topic == "stats.animator" and m.header["figures"].get("behaviour.right") == "static"
                                for m in got + sub.receive_waiting(20)))


def test_a_silent_display_is_paced_at_its_refresh_rate(rig):
    node, tracker, screens, sub = rig()
    got = []
    # no shown.main at all: stimuli still go out, about 60 a second, each for a later refresh
    assert wait_for(lambda: len(stimuli(sub, got, "stimulus.main")) >= 6)
    shows = [m.header["t_show"] for m in stimuli(sub, got, "stimulus.main")]
    assert all(b > a for a, b in zip(shows, shows[1:]))
    assert all(m.header["live"] is None for m in got if m.kind == "stimulus")  # no live fish seen


def test_a_latch_already_past_is_published_for_the_refresh_after(rig):
    node, tracker, screens, sub = rig()
    got = []
    period = node.links["main"].period_ns
    # the display latched 5 ms ago for its refresh in 10 ms (its render takes most of a period)
    t_next, t_latch = announce(screens["main"], "main", lead_ms=10.0, latch_ms=15.0)
    assert wait_for(lambda: any(m.header["t_show"] >= t_next for m in stimuli(sub, got, "stimulus.main")))
    first = next(m for m in stimuli(sub, got, "stimulus.main") if m.header["t_show"] >= t_next)
    # a later refresh of the display's (the next, unless this machine held the animator up), published
    # for its latch (15 ms before it), not after
    k, rest = divmod(first.header["t_show"] - t_next, period)
    assert k >= 1 and rest == 0
    assert t_latch < first.t["animated"] < first.header["t_show"] - 10 * MS


def test_due_follows_the_displays_announcements_on_its_grid():
    from animator.node import DisplayLink

    P = int(round(1e9 / 60.0))
    link = DisplayLink("main", animator=None, refresh_hz=60.0)
    now = 10**12
    assert link.due(now, MS) == (now, now)  # nothing heard, nothing published: at once
    t_next = now + 10 * MS
    link.on_shown({"t_next": t_next, "t_latch": t_next - 4 * MS}, now)
    assert link.due(now, MS) == (t_next - 5 * MS, t_next)  # 1 ms before its latch
    link.done_for = t_next  # published for it; its next shown.main not heard yet
    assert link.due(now + 7 * MS, MS) == (t_next + P - 5 * MS, t_next + P)  # the refresh after, at the same lead
    # the latch announced has passed already (a render of most of a period): the refresh after it
    link.done_for = None
    link.on_shown({"t_next": t_next, "t_latch": t_next - 15 * MS}, now)
    assert link.due(now, MS) == (t_next + P - 16 * MS, t_next + P)
    # silent for longer than QUIET_S: paced at refresh_hz, half a period before
    link.done_for = t_next
    later = now + int(0.6e9)
    assert link.due(later, MS) == (later - P // 2, later)


def test_every_waiting_pose_goes_into_the_prediction(tmp_path):
    config = load_config(None, {"rig": {"runtime_dir": str(tmp_path), "nodes": ["tracker", "animator", "display"]}})
    tracker = wire.Publisher(config.rig.endpoint("tracker"), hwm=100)
    node = AnimatorNode(config, install_signals=False)
    try:
        assert wait_for(lambda: tracker.subscribers("pose") >= 1)
        t0 = wire.now_ns() - 50 * MS
        for i in range(10):  # ten poses 5 ms apart, all sent before the animator looks
            tracker.publish("pose", pose_fields(100.0 + 5.0 * i, 300.0), frame=i, t={"exposure": t0 + i * 5 * MS})
        assert wait_for(lambda: node.receive_poses(10) >= 0 and node._frame == 9)
        # none taken as the newest only: all ten are fitted (the window is 45 ms), each counted once
        assert len(node.predictor) == 10 and node.runtime.counts["processed"] == 10
        assert node.pose.found and list(node.pose.head) == [145.0, 300.0]
    finally:
        node.close()
        tracker.close()


def test_a_stimulus_answers_the_pose_that_came_while_it_waited_for_its_moment(tmp_path, monkeypatch):
    import time as real_time
    from types import SimpleNamespace

    import animator.node as animator_node

    config = load_config(None, {"rig": {"runtime_dir": str(tmp_path), "nodes": ["tracker", "animator", "display"]}})
    tracker = wire.Publisher(config.rig.endpoint("tracker"), hwm=100)
    node = AnimatorNode(config, install_signals=False)
    try:
        assert wait_for(lambda: tracker.subscribers("pose") >= 1)
        t0 = wire.now_ns()
        tracker.publish("pose", pose_fields(100.0, 300.0), frame=1, t={"exposure": t0})
        assert wait_for(lambda: node.receive_poses(10) >= 0 and node._frame == 1)
        clock = [wire.now_ns()]  # the node's clock, moved only by its sleep: the test does not race it
        monkeypatch.setattr(animator_node, "now_ns", lambda: clock[0])

        def sleep(seconds):  # frame 2's pose comes while the node sleeps its last millisecond
            tracker.publish("pose", pose_fields(105.0, 300.0), frame=2, t={"exposure": t0 + 5 * MS})
            real_time.sleep(0.3)
            clock[0] += int(seconds * 1e9)

        monkeypatch.setattr(animator_node, "time", SimpleNamespace(sleep=sleep))
        # due 1 ms from now: the latch 1.8 ms ahead, less the 0.8 ms publish lead
        node.links["main"].on_shown({"t_next": clock[0] + 6 * MS, "t_latch": clock[0] + 18 * MS // 10}, clock[0])
        frames = []
        publish = node.publish_stimulus
        monkeypatch.setattr(node, "publish_stimulus", lambda link, t_show: (frames.append(node._frame), publish(link, t_show)))
        node.step()
        assert frames == [2]
    finally:
        node.close()
        tracker.close()
