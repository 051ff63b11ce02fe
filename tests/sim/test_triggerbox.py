"""The simulated trigger box speaks the protocol of capture/firmware/PROTOCOL.md on a pty, with its faults."""

import os
import time

import numpy as np
import pytest
import serial

from capture.trigger import parse_line
from sim.triggerbox import SimTriggerBox


class Host:
    """A bare protocol client on the sim's port (pyserial, as the real host)."""

    def __init__(self, port):
        self.s = serial.Serial(port, 115200, timeout=0.05)
        self.buf = b""

    def send(self, line):
        self.s.write((line + "\n").encode())

    def lines(self, until, timeout=5.0):
        """Read lines until ``until(list_of_lines)`` is true."""
        got, deadline = [], time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.buf += self.s.read(max(1, self.s.in_waiting))
            *done, self.buf = self.buf.split(b"\n")
            got += [d.decode() for d in done]
            if until(got):
                return got
        raise AssertionError(f"timed out; got {got}")

    def ask(self, line, prefix):
        self.send(line)
        return next(x for x in self.lines(lambda g: any(x.startswith(prefix) for x in g)) if x.startswith(prefix))

    def close(self):
        self.s.close()


@pytest.fixture
def box_and_host():
    made = []

    def make(**kw):
        kw.setdefault("seed", 0)
        box = SimTriggerBox(**kw).start()
        host = Host(box.port)
        made.append((box, host))
        return box, host

    yield make
    for box, host in made:
        host.close()
        box.close()


def test_commands_and_replies(box_and_host):
    box, host = box_and_host(rate_hz=100.0)
    assert host.ask("HELLO", "VFT") == "VFT 1 sim-1.0"
    assert host.ask("RATE 250000", "OK RATE") == "OK RATE 250000 4000"
    assert host.ask("RATE 0", "ERR").startswith("ERR bad command")
    pong = parse_line(host.ask("PING 42", "PONG"))
    assert pong.fields[0] == "42" and int(pong.fields[1]) > 0
    assert host.ask("STATUS", "STATUS").startswith("STATUS 0 250000 0 ")
    assert host.ask("FOO", "ERR") == "ERR bad command FOO"


def test_pulses_with_index_and_box_time_follow_the_drifting_clock(box_and_host):
    box, host = box_and_host(rate_hz=250.0, drift_ppm=5000.0)
    start = int(host.ask("START", "OK START").split()[2])
    lines = host.lines(lambda g: sum(x.startswith("P ") for x in g) >= 50)
    pulses = [parse_line(x) for x in lines if x.startswith("P ")][:50]
    assert [int(p.fields[0]) for p in pulses] == list(range(50))
    box_us = np.array([int(p.fields[1]) for p in pulses])
    assert box_us[0] >= start + 4000
    assert host.ask("STOP", "OK STOP").startswith("OK STOP ")
    truth = box.fired[:50]
    assert [t.box_us for t in truth] == list(box_us)
    # the box clock runs 5000 ppm fast against the true (host) instants of its pulses
    slope = np.polyfit([t.t_ns for t in truth], box_us, 1)[0] * 1000
    assert slope == pytest.approx(1.005, abs=2e-4)
    assert all(t.seen and t.reported and t.connected for t in truth)


def test_faults_drop_reports_miss_frames_and_feed_the_camera(box_and_host):
    box, host = box_and_host(rate_hz=200.0, drop_pulses=[3, 4], miss_frames=[6])
    host.ask("START", "OK START")
    lines = host.lines(lambda g: sum(x.startswith("P ") for x in g) >= 8)
    indices = [int(parse_line(x).fields[0]) for x in lines if x.startswith("P ")]
    assert indices[:6] == [0, 1, 2, 5, 6, 7]  # the reports of 3 and 4 were lost; the pulses fired
    seen = [box.next_exposure(5.0).serial for _ in range(7)]
    assert seen == [0, 1, 2, 3, 4, 5, 7]  # the camera missed pulse 6
    truth = {t.serial: t for t in box.fired}
    assert not truth[3].reported and truth[3].seen and not truth[6].seen


def test_disconnect_replaces_the_pty_behind_the_same_link(box_and_host):
    box, host = box_and_host(rate_hz=200.0, disconnect_at=[5], disconnect_s=0.2)
    first_target = os.readlink(box.port)
    host.ask("START", "OK START")
    with pytest.raises(serial.SerialException):
        host.lines(lambda g: False, timeout=5.0)
    deadline = time.monotonic() + 5
    while not os.path.lexists(box.port) and time.monotonic() < deadline:
        time.sleep(0.01)
    host2 = Host(box.port)
    try:
        assert host2.ask("STATUS", "STATUS").startswith("STATUS 0 200000 0 ")  # reset: stopped, index 0
        assert host2.ask("HELLO", "VFT") == "VFT 1 sim-1.0"
    finally:
        host2.close()
    assert len(box.disconnects) == 1 and box.disconnects[0][0] == 5
    assert first_target  # a pty path: /dev/pts/N
    assert [t.serial for t in box.fired] == [0, 1, 2, 3, 4]


def test_edges_report_box_time(box_and_host):
    box, host = box_and_host(rate_hz=100.0)
    t = time.monotonic_ns()
    reported = box.edge(1, 0, t_ns=t)
    line = host.lines(lambda g: any(x.startswith("E ") for x in g))[-1]
    assert line == f"E 1 0 {reported}" and reported == box.box_us(t)


@pytest.mark.parametrize(
    "kw, match",
    [(dict(rate_hz=0), "rate_hz"), (dict(jitter_us=-1), "jitter_us"), (dict(drift_ppm=2e5), "drift_ppm"),
     (dict(disconnect_s=-1), "disconnect_s")],
)
def test_validates(kw, match):
    with pytest.raises(ValueError, match=match):
        SimTriggerBox(**({"rate_hz": 100.0} | kw))


def test_clock_inverse():
    box = SimTriggerBox(rate_hz=100.0, drift_ppm=-300.0, boot_offset_us=7)
    try:
        t = box.host_ns(123_456_789)
        assert abs(box.box_us(t) - 123_456_789) <= 1
    finally:
        box.close()
