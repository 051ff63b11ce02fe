"""The display node at its latch: a stimulus meant for an earlier refresh means the one for this refresh
is on its way, and the display waits for it while its render still fits (no GL, no sockets)."""

from types import SimpleNamespace

import display.node as display_node
from display.node import DisplayNode
from display.timing import LatchTimer

MS = 1_000_000
P = 20 * MS


class FakeRig:
    """A clock, and a stimulus socket that delivers given messages at given instants."""

    def __init__(self, arrivals):
        self.t = 10**12
        self.arrivals = sorted(arrivals, key=lambda a: a[0])  # (t_ns, message)
        self.waits = []

    def now(self):
        return self.t

    def receive(self, timeout_ms=0):
        """The newest message that has come by now, else wait up to timeout_ms for the next one."""
        self.waits.append(timeout_ms)
        due = [m for t, m in self.arrivals if t <= self.t]
        if not due and timeout_ms and self.arrivals and self.arrivals[0][0] <= self.t + timeout_ms * MS:
            self.t = self.arrivals[0][0]
            due = [self.arrivals[0][1]]
        elif not due:
            self.t += timeout_ms * MS
        self.arrivals = [(t, m) for t, m in self.arrivals if t > self.t]
        return due[-1] if due else None


def stimulus(seq, t_show):
    return SimpleNamespace(topic="stimulus.main", seq=seq, header={"t_show": t_show, "x_mm": 0.0})


def node_at(rig, monkeypatch, t_next, t_latch, deadline, live=True):
    monkeypatch.setattr(display_node, "now_ns", rig.now)
    node = DisplayNode.__new__(DisplayNode)
    node.stimulus_topic = "stimulus.main"
    node.runtime = SimpleNamespace(receive=rig.receive, figures={})
    node.presenter = SimpleNamespace(plan=lambda: SimpleNamespace(t_next=t_next, t_latch=t_latch), wait_deadline=lambda: deadline,
                                     clock=SimpleNamespace(period_ns=P), timer=LatchTimer(1 * MS))
    node.current = stimulus(1, t_next - P)  # on the screen: the one for the refresh before
    node._stimulus_ns = rig.t - P if live else None
    return node


def test_the_stimulus_for_this_refresh_is_waited_for_when_it_comes_after_the_latch(monkeypatch):
    rig = FakeRig([])
    t_latch, t_next = rig.t, rig.t + 5 * MS
    rig.arrivals = [(t_latch + 2 * MS, stimulus(2, t_next))]
    node = node_at(rig, monkeypatch, t_next, t_latch, deadline=t_next - 2 * MS)
    msg = node.take_stimulus()
    assert msg.seq == 2 and rig.t == t_latch + 2 * MS  # taken as it came, 1 ms before the deadline
    assert node.presenter.timer.margin_ns == 1 * MS and "stimuli_late" not in node.runtime.figures


def test_one_meant_for_an_earlier_refresh_is_drawn_once_the_deadline_has_come(monkeypatch):
    rig = FakeRig([])
    t_latch, t_next = rig.t, rig.t + 5 * MS
    rig.arrivals = [(t_latch - MS, stimulus(2, t_next - P)), (t_latch + 4 * MS, stimulus(3, t_next))]
    node = node_at(rig, monkeypatch, t_next, t_latch, deadline=t_next - 2 * MS)
    msg = node.take_stimulus()
    assert msg.seq == 2  # the newest there was: the one for this refresh came too late for its render
    assert rig.t == t_next - 2 * MS
    # counted, and the margin grows: the next latch comes earlier and waits longer after it
    assert node.runtime.figures["stimuli_late"] == 1 and node.presenter.timer.margin_ns == 1 * MS + P // 8


def test_no_wait_when_the_stimulus_for_this_refresh_is_there(monkeypatch):
    rig = FakeRig([])
    t_latch, t_next = rig.t, rig.t + 5 * MS
    rig.arrivals = [(t_latch - MS, stimulus(2, t_next))]
    node = node_at(rig, monkeypatch, t_next, t_latch, deadline=t_next - 2 * MS)
    assert node.take_stimulus().seq == 2 and rig.waits == [0] and rig.t == t_latch
    assert node.presenter.timer.margin_ns == 1 * MS


def test_no_wait_while_the_animator_is_silent(monkeypatch):
    rig = FakeRig([])
    t_latch, t_next = rig.t, rig.t + 5 * MS
    node = node_at(rig, monkeypatch, t_next, t_latch, deadline=t_next - 2 * MS, live=False)
    assert node.take_stimulus() is None and rig.waits == [0] and rig.t == t_latch
