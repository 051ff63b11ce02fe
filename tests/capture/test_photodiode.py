"""The capture node's photodiode link: display flips into the sim box, the box's edges into stats."""

import collections

from capture.photodiode import KEPT, PhotodiodeLink
from capture.trigger import Edge
from rig.config import load_config
from rig.wire import Message

MS = 1_000_000


class FakeSub:
    def __init__(self):
        self.waiting = []

    def receive_latest(self, timeout_ms, limit):
        out, self.waiting = self.waiting[-limit:], []
        return out


class FakeRuntime:
    def __init__(self):
        self.figures = {}
        self.subscribed = []

    def subscribe(self, nodes, topics, hwm=None):
        self.subscribed.append((list(nodes), list(topics)))
        self.sub = FakeSub()
        return self.sub


class FakeSimBox:
    def __init__(self):
        self.seen = []

    def photodiode(self, level, t_shown_ns, panel_lag_ns=0):
        self.seen.append((level, t_shown_ns, panel_lag_ns))


class FakeSource:
    def __init__(self):
        self.box = type("Box", (), {"edges": collections.deque(maxlen=10000)})()
        self.sim_box = FakeSimBox()


def shown(display, marker, t):
    return Message(f"shown.{display}", {"marker": marker, "t": {"shown": t}, "seq": 0, "frame": 0})


def config(**display):
    return load_config(None, {"rig": {"displays": ["left", "right"]}, "sim": {"panel_lag_ms": 6.5},
                              "display": {"right": {"marker": True}, **display}})


def test_flips_of_the_marked_display_reach_the_sim_box_with_the_panel_lag():
    rt, src = FakeRuntime(), FakeSource()
    link = PhotodiodeLink(rt, src, config())
    assert rt.subscribed == [(["display.right"], ["shown."])]  # only the display with the marker
    rt.sub.waiting = [shown("right", 0, 1 * MS), shown("right", 1, 2 * MS), shown("right", 1, 3 * MS)]
    link.step()
    rt.sub.waiting = [shown("right", 0, 4 * MS)]
    link.step()
    assert src.sim_box.seen == [(1, 2 * MS, 6_500_000), (0, 4 * MS, 6_500_000)]


def test_new_edges_go_into_the_stats_figure():
    rt, src = FakeRuntime(), FakeSource()
    link = PhotodiodeLink(rt, src, config())
    link.step()
    assert "photodiode_edges" not in rt.figures
    src.box.edges.extend([Edge(0, 1, 100, 3, 5 * MS), Edge(1, 1, 120, 3, 6 * MS), Edge(0, 0, 140, 3, 7 * MS)])
    link.step()
    assert rt.figures["photodiode_edges"] == [[1, 5 * MS, 100, 3], [0, 7 * MS, 140, 3]]  # channel 0 only
    src.box.edges.extend(Edge(0, i % 2, 200 + i, 3, 8 * MS + i) for i in range(KEPT + 10))
    link.step()
    assert len(rt.figures["photodiode_edges"]) == KEPT and rt.figures["photodiode_edges"][-1][2] == 200 + KEPT + 9


def test_no_trigger_box_no_link():
    rt = FakeRuntime()
    link = PhotodiodeLink(rt, object(), config())
    link.step()
    assert rt.subscribed == [] and rt.figures == {}


def test_the_sim_box_reports_a_flip_its_panel_lag_after_t_shown():
    import time

    from capture.trigger import TriggerBox
    from sim.triggerbox import SimTriggerBox

    sim = SimTriggerBox(rate_hz=100.0, seed=3).start()
    box = TriggerBox(sim.port, ping_interval_s=0.02)
    try:
        box.open()
        box.start(100.0)
        t_shown = time.monotonic_ns()
        box_us = sim.photodiode(1, t_shown, 8 * MS)
        deadline = time.monotonic() + 5
        while not box.edges and time.monotonic() < deadline:  # waiting on the report, not a fixed time
            time.sleep(0.005)
        assert [(e.channel, e.level, e.box_us) for e in box.edges] == [(0, 1, box_us)]
        assert abs(sim.host_ns(box_us) - (t_shown + 8 * MS)) <= 1_000  # the box's µs clock
    finally:
        box.close()
        sim.close()
