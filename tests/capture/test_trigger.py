"""The trigger box host side: protocol, clock fit, pulse log, pairing, and the whole path through the sim box."""

import logging
import threading
import time

import numpy as np
import pytest

from capture.source import CapturedFrame, FrameSource, SourceError
from capture.trigger import ClockFit, PulseLog, PulsePairer, TriggerBox, TriggerError, fit_clock, format_rate, parse_line
from capture.triggered import TriggeredSource, index_ranges
from sim.triggerbox import SimTriggerBox

# ---------------------------------------------------------------------------------------------- protocol


@pytest.mark.parametrize(
    "line, kind, fields",
    [
        ("P 12 3456789", "P", ("12", "3456789")),
        ("E 0 1 42\r", "E", ("0", "1", "42")),
        ("PONG 7 100", "PONG", ("7", "100")),
        ("OK START 5", "OK", ("START", "5")),
        ("VFT 1 1.0.0", "VFT", ("1", "1.0.0")),
        ("L 3", "L", ("3",)),
    ],
)
def test_parse_line(line, kind, fields):
    msg = parse_line(line)
    assert (msg.kind, msg.fields) == (kind, fields)


@pytest.mark.parametrize(
    "line, match",
    [("", "empty"), ("P 12", "P followed by 2 integers"), ("P a 1", "P followed by 2"), ("XYZ 1", "unknown message")],
)
def test_parse_line_rejects(line, match):
    with pytest.raises(ValueError, match=match):
        parse_line(line)


def test_format_rate():
    assert format_rate(200.0) == "RATE 200000"
    assert format_rate(29.97) == "RATE 29970"
    with pytest.raises(ValueError, match="rate_hz"):
        format_rate(0.0)


# ---------------------------------------------------------------------------------------------- clock fit


def test_fit_clock_exact_line():
    # box runs 1000 ppm fast: 1001 box µs per 1000 host µs; offset 5 s
    box = np.array([0, 1001, 2002, 3003], dtype=float)
    host = 5e9 + box * 1000.0 / 1.001
    fit = fit_clock(np.column_stack([box, host, np.full(4, 500.0)]), prior_ppm=0)
    assert fit
    assert fit.drift_ppm == pytest.approx(1000.0, abs=1e-6)
    assert fit.offset_ns == 5_000_000_000
    assert fit.to_ns(2002) == int(round(5e9 + 2002 * 1000.0 / 1.001))
    assert fit.residual_ns == pytest.approx(0.0, abs=1e-3)
    assert fit.bound_ns == pytest.approx(500.0, abs=1e-3)
    assert fit.bound_at(1500) == fit.bound_ns and fit.bound_at(2 * 3003) == pytest.approx(1500.0)


def test_fit_clock_slope_prior_rules_short_spans_and_data_rule_long_ones():
    def samples(span_us, n, noise):
        box = np.linspace(0, span_us, n)
        host = 1e9 + box * 1000.0 / 1.002 + noise  # the box runs 2000 ppm fast
        return np.column_stack([box, host, np.full(n, 300_000.0)])

    # 35 ms after connecting, round trips late by up to 0.3 ms, the later ones more: a free slope is 1.7 % off
    trend = np.linspace(-300_000, 300_000, 8)
    free = fit_clock(samples(35_000, 8, trend), prior_ppm=0).drift_ppm
    assert free == pytest.approx(2000 - 16_800, abs=300)
    held = fit_clock(samples(35_000, 8, trend)).drift_ppm  # the prior (nominal clock, ±3000 ppm) holds it
    assert abs(held) < 3000 and abs(held - 2000) < abs(free - 2000) / 4
    noise = np.random.default_rng(2).uniform(-300_000, 300_000, 400)
    assert fit_clock(samples(20_000_000, 400, noise)).drift_ppm == pytest.approx(2000.0, abs=100.0)  # 20 s: data rule
    with pytest.raises(ValueError, match="prior_ppm"):
        fit_clock(samples(1000, 3, 0.0), prior_ppm=-1)


def test_fit_clock_says_why():
    assert not fit_clock(np.zeros((1, 3)))
    assert "need 2" in fit_clock(np.zeros((1, 3))).reason
    same = fit_clock(np.array([[5.0, 1.0, 0.0], [5.0, 2.0, 0.0]]))
    assert not same and "same box time" in same.reason


def test_clockfit_keeps_the_better_half_by_round_trip():
    cf = ClockFit(window=10)
    for k in range(10):
        # every odd sample had a slow reply (large round trip, midpoint 400 µs late)
        slow = k % 2
        cf.add(k * 1000, k * 1_000_000 - 100 + slow * 0, k * 1_000_000 + 100 + slow * 800_000)
    fit = cf.result
    assert fit.n == 5
    assert fit.drift_ppm == pytest.approx(0.0, abs=1e-6)
    assert fit.to_ns(3000) == 3_000_000


def test_clockfit_validates():
    with pytest.raises(ValueError, match="window"):
        ClockFit(window=1)
    with pytest.raises(ValueError, match="t_recv_ns"):
        ClockFit().add(0, 10, 5)


# ---------------------------------------------------------------------------------------------- pulse log


def test_pulselog_fills_missed_reports_and_flags_intervals():
    log = PulseLog(period_us=1000)
    log.new_epoch()
    assert log.add(0, 10_000, 1) == []
    assert log.add(3, 13_000, 2) == [1, 2]  # reports 1 and 2 lost
    log.add(4, 15_000, 3)  # a 2000 µs interval: twice the period
    assert log.missed == [1, 2]
    assert [(p.index, p.box_us, p.reported) for p in log.snapshot()] == [
        (0, 10_000, True), (1, 11_000, False), (2, 12_000, False), (3, 13_000, True), (4, 15_000, True)]
    assert log.bad_intervals == [(4, 2000.0)]
    # a new epoch continues the global count
    log.new_epoch()
    log.add(0, 50, 4)
    assert log.snapshot(4)[0].index == 5


# ---------------------------------------------------------------------------------------------- pairing


def _pulses(indices, period=1_000_000, t0=0):
    return [(i, t0 + i * period, True) for i in indices]


def test_pairer_by_sequence_and_interval():
    p = PulsePairer(period_ns=1_000_000)
    pulses = _pulses(range(20))
    lat = 3_200_000  # frames stamped 3.2 ms after exposure (a driver timestamp)
    first = p.pair(0, lat, pulses)
    assert (first.trigger, first.t_exposure_ns) == (0, 0)
    assert p.pair(1, 1_000_000 + lat, pulses).trigger == 1
    r = p.pair(3, 3_000_000 + lat, pulses)  # camera frame 2 lost in the driver: the index jumps by 2
    assert (r.trigger, list(r.skipped)) == (3, [2])
    for k in range(4, 10):
        assert p.pair(k, k * 1_000_000 + lat, pulses).trigger == k
    r = p.pair(10, 11_000_000 + lat, pulses)  # camera index +1 but its pulse is 11: the camera missed 10
    assert (r.trigger, list(r.skipped)) == (11, [10])


def test_pairer_does_not_jump_before_it_knows_the_stamps_are_steady():
    p = PulsePairer(period_ns=1_000_000)
    pulses = _pulses(range(10))
    assert p.pair(0, 3_200_000, pulses).trigger == 0
    r = p.pair(1, 2_000_000 + 3_200_000, pulses)  # a missed trigger, or a frame one period late?
    assert not r and "too few pairs yet (1)" in r.reason


def test_pairer_does_not_jump_with_unsteady_stamps():
    p = PulsePairer(period_ns=1_000_000)
    pulses = _pulses(range(30))
    jitter = [0, 300_000, -200_000, 250_000, -100_000, 200_000, 0, -250_000, 100_000, 50_000]  # 0.55 ms range
    for k, j in enumerate(jitter):
        assert p.pair(k, k * 1_000_000 + 3_200_000 + j, pulses).trigger == k
    r = p.pair(10, 11_000_000 + 3_200_000, pulses)
    assert not r and "stamps too unsteady (0.550 ms spread)" in r.reason


def test_pairer_leaves_a_frame_unpaired_rather_than_guess():
    p = PulsePairer(period_ns=1_000_000)
    pulses = _pulses(range(3))
    assert p.pair(0, 200_000, pulses).trigger == 0
    r = p.pair(1, 50_000_000, pulses)  # no pulse anywhere near its expected exposure
    assert not r and r.trigger == -1
    assert r.reason == "no pulse within 0.450 ms of the expected exposure (nearest: pulse 2 at -47.800 ms); latency 0.200 ms"
    assert r.t_exposure_ns == 50_000_000
    assert not PulsePairer(1_000_000).pair(0, 5, _pulses([1]))  # first frame before any pulse


def test_pairer_validates():
    with pytest.raises(ValueError, match="period_ns"):
        PulsePairer(0)
    with pytest.raises(ValueError, match="tolerance"):
        PulsePairer(1e6, tolerance=0.8)


def test_index_ranges():
    assert index_ranges([7, 1, 2, 3, 3]) == [[1, 3], [7, 7]]
    assert index_ranges([]) == []


# ---------------------------------------------------------------------------------------------- end to end


class PulsedCamera(FrameSource):
    """A camera exposing on the sim box's pulses; the frame's stamp is exposure + a fixed latency (a driver stamp).

    The pixels hold the true pulse's serial number, so a test can tell which pulse a frame came from.
    ``driver_drops``: camera indices that the camera takes but never delivers.
    """

    name = "pulsed"

    def __init__(self, sim, latency_ns=3_000_000, driver_drops=(), late=(), timeout_s=5.0):
        self.sim, self.latency_ns, self.driver_drops, self.timeout_s = sim, latency_ns, set(driver_drops), timeout_s
        self.late = dict(late)  # camera index -> extra stamp delay (ns)
        self.shape, self.dtype, self.fps = (2, 2), np.uint32, 0.0
        self.index = 0

    def open(self):
        self.index = 0

    def read(self):
        while True:
            truth = self.sim.next_exposure(self.timeout_s)
            if truth is None:
                raise TimeoutError("no exposure")
            index = self.index
            self.index += 1
            if index not in self.driver_drops:
                break
        stamp = truth.t_ns + self.latency_ns + self.late.get(index, 0)
        while time.monotonic_ns() < stamp:
            time.sleep(max(0.0, (stamp - time.monotonic_ns()) / 1e9))
        return CapturedFrame(np.full((2, 2), truth.serial, np.uint32), index, stamp, time.monotonic_ns())


def run_triggered(sim, n_frames, **camera):
    """Open box + camera through TriggeredSource, read n_frames; returns (frames, stats, source, fit bounds)."""
    box = TriggerBox(sim.port, ping_interval_s=0.02, backoff_s=(0.02, 0.2))
    src = TriggeredSource(PulsedCamera(sim, **camera), box, rate_hz=sim.rate_mhz / 1000)
    frames, bounds = [], []
    src.open()
    try:
        for _ in range(n_frames):
            frames.append(src.read())
            bounds.append(src.last_pairing.bound_ns)
    finally:
        stats = src.stats()
        src.close()
    return frames, stats, box, bounds


def truth_of(sim, frame):
    return sim.fired[int(frame.pixels[0, 0])]


def expected_trigger(box, truth):
    return box.epoch_starts[truth.run] + truth.index


def check_paired_exactly(sim, box, frames, bounds, skip_time=()):
    for f, bound in zip(frames, bounds):
        if f.trigger < 0:
            continue
        truth = truth_of(sim, f)
        assert f.trigger == expected_trigger(box, truth), f"frame {f.index} labelled with the wrong pulse"
        if truth.serial not in skip_time:
            assert abs(f.t_exposure_ns - truth.t_ns) <= bound + 2_000, f"frame {f.index} exposure off"


@pytest.fixture
def simbox(request):
    boxes = []

    def make(**kw):
        kw.setdefault("seed", 3)
        b = SimTriggerBox(**kw).start()
        boxes.append(b)
        return b

    yield make
    for b in boxes:
        b.close()


def test_frames_paired_with_pulses_within_the_fit_bound(simbox):
    sim = simbox(rate_hz=200.0, jitter_us=20.0)
    frames, stats, box, bounds = run_triggered(sim, 200)
    assert [f.trigger for f in frames] == list(range(200))
    check_paired_exactly(sim, box, frames, bounds)
    assert stats["paired"] == 200
    assert (stats["dropped_frames"], stats["camera_gaps"], stats["missed_pulses"], stats["unpaired_frames"]) == (0, 0, 0, 0)
    assert stats["clock"]["ok"] and stats["clock"]["residual_ns"] <= stats["clock"]["bound_ns"]
    assert sim.commands[:2] == ["HELLO", "STOP"]


def test_clock_drift_is_measured(simbox):
    sim = simbox(rate_hz=200.0, drift_ppm=3000.0, boot_offset_us=123_456_789)
    frames, stats, box, bounds = run_triggered(sim, 300)
    assert stats["clock"]["drift_ppm"] == pytest.approx(3000.0, abs=150.0)
    check_paired_exactly(sim, box, frames, bounds)


def test_missed_pulse_reports_are_counted_and_the_frames_still_paired(simbox):
    sim = simbox(rate_hz=200.0, drop_pulses=[20, 21, 50])
    frames, stats, box, bounds = run_triggered(sim, 100)
    assert stats["missed_pulse_indices"] == [[20, 21], [50, 50]]
    assert stats["missed_pulses"] == 3 and stats["inferred"] == 3
    assert [f.trigger for f in frames] == list(range(100))
    # an interpolated time is only as good as the box's regularity: within the pairing tolerance
    check_paired_exactly(sim, box, frames, bounds, skip_time={20, 21, 50})
    for f in frames[20:22] + frames[50:51]:
        assert abs(f.t_exposure_ns - truth_of(sim, f).t_ns) < 0.45 * 5_000_000


def test_pulses_the_camera_missed_are_dropped_frames(simbox):
    sim = simbox(rate_hz=200.0, miss_frames=[30, 31, 77])
    frames, stats, box, bounds = run_triggered(sim, 100)
    assert stats["dropped_frame_pulses"] == [[30, 31], [77, 77]]
    assert stats["dropped_frames"] == 3 and stats["camera_gaps"] == 0
    assert len(frames) == 100 and frames[-1].trigger == 102
    check_paired_exactly(sim, box, frames, bounds)


def test_frames_the_driver_dropped_are_camera_gaps(simbox):
    sim = simbox(rate_hz=200.0)
    frames, stats, box, bounds = run_triggered(sim, 100, driver_drops=[40, 41, 60])
    assert stats["camera_gap_frames"] == [[40, 41], [60, 60]]
    assert stats["dropped_frame_pulses"] == [[40, 41], [60, 60]]
    assert 40 not in [f.trigger for f in frames]
    check_paired_exactly(sim, box, frames, bounds)


def test_reconnect_after_box_reset_labels_no_frame_wrongly(simbox):
    sim = simbox(rate_hz=200.0, disconnect_at=[60], disconnect_s=0.2)
    frames, stats, box, bounds = run_triggered(sim, 150)
    assert stats["reconnects"] == 1 and len(sim.disconnects) == 1
    check_paired_exactly(sim, box, frames, bounds)
    triggers = [f.trigger for f in frames if f.trigger >= 0]
    assert triggers == sorted(set(triggers))  # unique and increasing across the reconnect
    assert triggers[:60] == list(range(60))
    assert stats["unpaired_frames"] == 0
    # after the reset the box restarts at index 0; global indices continue after the first run's
    assert len(box.epoch_starts) == 2 and box.epoch_starts[1] >= 60


def test_reconnect_while_box_keeps_pulsing_leaves_outage_frames_unpaired(simbox):
    sim = simbox(rate_hz=200.0, disconnect_at=[60], disconnect_s=0.2, reset_on_disconnect=False)
    frames, stats, box, bounds = run_triggered(sim, 200)
    assert stats["reconnects"] == 1
    check_paired_exactly(sim, box, frames, bounds)
    t_down, t_restart = sim.disconnects[0][1], sim.starts[1]
    starts = box.epoch_starts
    heard = set()  # (run, box index) of every pulse report the host received
    for p in box.pulses.snapshot(limit=10**6):
        if p.reported:
            run = max(r for r, base in enumerate(starts) if base <= p.index)
            heard.add((run, p.index - starts[run]))
    unheard = [f.index for f in frames if (truth_of(sim, f).run, truth_of(sim, f).index) not in heard]
    assert len(unheard) >= 30  # the box pulsed on through the outage and the camera took frames
    # lost are the reports of the outage, and at most a line in flight when the port went (a busy machine)
    assert all(t_down - 2 * 5_000_000 <= truth_of(sim, frames[i]).t_ns < t_restart for i in unheard)
    assert [f.index for f in frames if f.trigger < 0] == unheard
    assert stats["unpaired_frames"] == len(unheard)


def test_input_edges_are_reported_with_box_time(simbox):
    sim = simbox(rate_hz=100.0)
    box = TriggerBox(sim.port, ping_interval_s=0.02)
    box.open()
    try:
        box.start(100.0)
        box_us = sim.edge(channel=0, level=1)
        deadline = time.monotonic() + 5
        while not box.edges and time.monotonic() < deadline:
            time.sleep(0.005)
        assert [(e.channel, e.level, e.box_us) for e in box.edges] == [(0, 1, box_us)]
        assert abs(box.edges[0].t_ns - sim.host_ns(box_us)) <= box.fit().bound_at(box_us) + 2_000
    finally:
        box.close()


def test_open_errors_are_one_line(tmp_path):
    with pytest.raises(TriggerError, match="cannot open"):
        TriggerBox(str(tmp_path / "nope")).open()


def test_silent_port_is_an_error_not_a_hang(simbox):
    sim = simbox(rate_hz=100.0)
    sim._command = lambda line: None  # a device that answers nothing
    with pytest.raises(TriggerError, match="no answer to HELLO"):
        TriggerBox(sim.port, reply_timeout_s=0.3).open()


def test_trigger_for_config():
    from capture.config import CaptureConfig
    from capture.triggered import trigger_for

    assert trigger_for(CaptureConfig(trigger="none")) == (None, None)
    box, sim = trigger_for(CaptureConfig(trigger="serial", serial_port="/dev/ttyACM7", serial_baud=230400))
    assert (box.port, box.baud, sim) == ("/dev/ttyACM7", 230400, None)
    box, sim = trigger_for(CaptureConfig(trigger="sim", fps=100.0), {"seed": 5})
    try:
        assert box.port == sim.port and sim.rate_mhz == 100_000
        src = TriggeredSource(PulsedCamera(sim), box, rate_hz=100.0)
        src.open()
        assert [src.read().trigger for _ in range(5)] == [0, 1, 2, 3, 4]
        src.close()
    finally:
        sim.close()


def test_hello_is_repeated_for_a_board_that_reboots_on_open(simbox):
    sim = simbox(rate_hz=100.0)
    real, ignored = sim._command, []

    def booting(line):  # the first two HELLOs arrive while the board is still in its bootloader
        if line == "HELLO" and len(ignored) < 2:
            ignored.append(line)
            return
        real(line)

    sim._command = booting
    box = TriggerBox(sim.port)
    box.open()
    try:
        assert box.version == "1 sim-1.0" and len(ignored) == 2
        assert sim.commands.count("HELLO") == 3
    finally:
        box.close()


def test_missed_reports_are_placed_on_the_box_schedule_not_next_to_a_late_neighbour():
    log = PulseLog(period_us=1000)
    log.new_epoch()
    for k in range(5):
        log.add(k, 50_000 + k * 1000, k)
    log.add(5, 50_000 + 5 * 1000 + 3000, 5)  # pulse 5 fired 3 ms late
    assert log.add(7, 57_000, 6) == [6]
    inferred = [p for p in log.snapshot() if not p.reported]
    assert [(p.index, p.box_us) for p in inferred] == [(6, 56_000)]


def test_pairer_refuses_an_ambiguous_match():
    p = PulsePairer(period_ns=1_000_000)
    assert p.pair(0, 100_000, _pulses([0])).trigger == 0  # latency 0.1 ms
    # the camera index jumped (no sequence prediction to use), and two pulses lie 0.5 ms either side
    pulses = [(1, 500_000, False), (2, 1_400_000, True)]
    r = p.pair(7, 1_100_000, pulses)
    assert not r and "ambiguous" in r.reason


def test_a_stamp_one_period_late_is_reported_as_suspect(simbox):
    sim = simbox(rate_hz=200.0)
    # frame 70's stamp 5.2 ms late with steady stamps before: it looks exactly like a missed trigger
    frames, stats, box, bounds = run_triggered(sim, 100, late={70: 5_200_000})
    assert (frames[70].trigger, frames[71].trigger) == (71, -1)  # labelled with the next pulse, then a gap
    assert stats["suspect_frame_indices"] == [[70, 70]]  # ... and reported as suspect, loudly
    assert [f.trigger for f in frames[72:]] == list(range(72, 100))


def test_after_unsteady_stamps_a_late_frame_is_left_unpaired(simbox):
    sim = simbox(rate_hz=200.0)
    frames, stats, box, bounds = run_triggered(sim, 100, late={40: 2_000_000, 70: 5_200_000})
    assert frames[40].trigger == 40  # 2 ms late: still its own pulse
    assert frames[70].trigger == -1 and stats["unpaired_frame_indices"] == [[70, 70]]
    assert [f.trigger for f in frames[71:]] == list(range(71, 100)) and stats["suspect_frames"] == 0
    check_paired_exactly(sim, box, frames, bounds)


def test_a_box_that_restarts_under_the_host_is_synced_again(simbox):
    sim = simbox(rate_hz=200.0)
    box = TriggerBox(sim.port, ping_interval_s=0.02)
    src = TriggeredSource(PulsedCamera(sim), box, rate_hz=200.0)
    src.open()
    frames, bounds = [], []
    try:
        for k in range(150):
            if k == 50:
                sim.reboot()  # no pulses until the host starts it again
            frames.append(src.read())
            bounds.append(src.last_pairing.bound_ns)
        stats = src.stats()
    finally:
        src.close()
    assert stats["box"]["reboots"] == 1 and stats["reconnects"] == 0
    assert len(sim.starts) == 2 and len(box.epoch_starts) == 2
    check_paired_exactly(sim, box, frames, bounds)
    triggers = [f.trigger for f in frames if f.trigger >= 0]
    assert triggers == sorted(set(triggers)) and stats["unpaired_frames"] == 0


# ---------------------------------------------------------------------------------------------- audit fixes


def _wait_until(predicate, timeout_s=5.0):
    """Poll ``predicate`` until it holds or ``timeout_s`` passes; returns whether it held."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


class RecordingEvent(threading.Event):
    """A threading.Event that records the timeout of every wait on it."""

    def __init__(self):
        super().__init__()
        self.waits = []

    def wait(self, timeout=None):
        self.waits.append(timeout)
        return super().wait(timeout)


class FlakyConnection:
    """A serial port that opened fine, answers one line (a HELLO reply) when told to, then fails every read (EIO)."""

    in_waiting = 0

    def __init__(self, answer):
        self.lines = [b"VFT 1 flaky\n"] if answer else []
        self.is_open = True

    def write(self, data):
        return len(data)

    def read(self, n):
        if self.lines:
            return self.lines.pop()
        raise OSError(5, "Input/output error")

    def close(self):
        self.is_open = False


def test_a_port_that_fails_every_read_is_reopened_with_growing_back_off(caplog):
    opens, enough = [], threading.Event()

    def factory(port, baud):  # the box answers on connections 1 and 5 only
        opens.append(port)
        if len(opens) >= 10:
            enough.set()
        return FlakyConnection(answer=len(opens) in (1, 5))

    box = TriggerBox("/dev/flaky", serial_factory=factory, backoff_s=(0.01, 0.02))
    box._stop_thread = waits = RecordingEvent()
    box.open()
    try:
        assert enough.wait(10.0)
    finally:
        box.close()
    # lost after an answer: reopened at once; then 0.01, 0.02, 0.02 s until the box answers (connection 5),
    # which starts the back-off again
    assert waits.waits[:7] == [0.01, 0.02, 0.02, 0.01, 0.02, 0.02, 0.02]
    assert box.reconnects == 1  # only connection 5 answered after a reopen
    warnings = [r.getMessage() for r in caplog.records if r.name == "capture.trigger" and r.levelno == logging.WARNING]
    assert sum("port lost" in m for m in warnings) == 2 and sum("reconnected" in m for m in warnings) == 1
    # one line per back-off step: the repeats at the longest wait are not logged
    steps = [m.split("reopening in ")[1] for m in warnings if "failed again" in m]
    assert steps == ["0.01 s", "0.02 s", "0.01 s", "0.02 s"]


def test_a_start_that_is_not_confirmed_closes_the_box(simbox):
    sim = simbox(rate_hz=200.0)
    real = sim._command
    sim._command = lambda line: None if line == "START" else real(line)  # the box never confirms START
    box = TriggerBox(sim.port, reply_timeout_s=0.3, ping_interval_s=0.02)
    box.open()
    try:
        # the wait used: the reply timeout and the 8 sync round trips at 0.02 s
        with pytest.raises(TriggerError, match=r"START not confirmed within 0.46 s \(START sent, no OK START\)"):
            box.start(200.0)
        assert not box._want_running  # the I/O thread will not start the box behind the caller's back
    finally:
        box.close()
    box = TriggerBox(sim.port, reply_timeout_s=0.3, ping_interval_s=0.02)
    src = TriggeredSource(PulsedCamera(sim), box, rate_hz=200.0)
    with pytest.raises(SourceError, match="START not confirmed within 0.46 s"):
        src.open()
    assert box._thread is None and not box.connected and not box._want_running  # closed, not left running


def test_close_does_not_wait_long_for_a_stop_the_box_never_confirms(simbox, caplog):
    sim = simbox(rate_hz=200.0)
    box = TriggerBox(sim.port, reply_timeout_s=2.0, ping_interval_s=0.02)
    box._stopped = stopped = RecordingEvent()
    box.open()
    box.start(200.0)
    thread = box._thread
    real = sim._command
    sim._command = lambda line: None if line == "STOP" else real(line)  # a hung box
    box.close()
    assert len(stopped.waits) == 1 and stopped.waits[0] <= 0.3  # not the 2 s reply timeout
    assert not thread.is_alive() and not box.connected
    assert any("STOP not confirmed within 0.3 s" in r.getMessage() for r in caplog.records)


def test_a_box_that_reboots_before_start_is_synced_again(simbox):
    sim = simbox(rate_hz=200.0, boot_offset_us=50_000_000)
    box = TriggerBox(sim.port, ping_interval_s=0.02)
    box.open()
    try:
        assert _wait_until(lambda: box.fit().ok and box.fit().n >= 4)  # synced, not started
        sim.reboot()  # a brown-out: its clock starts again from boot_offset_us
        assert _wait_until(lambda: box.reboots == 1), "the unasked greeting was not taken for a reboot"
        box.start(200.0)
        assert _wait_until(lambda: box.pulses.reported >= 10)
        truth = {(t.run, t.index): t.t_ns for t in sim.fired}
        for index, t_ns, reported, bound in box.pulse_times():
            assert abs(t_ns - truth[(0, index - box.epoch_starts[0])]) <= bound + 2_000
    finally:
        box.close()


P, LAT = 5_000_000, 3_000_000  # 200 Hz; frames stamped 3 ms after exposure


class ScriptedBox:
    """Stands in for a TriggerBox: pulse i at i * P, each reported by the time the frame being read was stamped
    (or by ``known_ns`` of that frame); at most the newest 1024 are handed out, as by ``TriggerBox.pulse_times``."""

    connected = True

    def __init__(self, n_pulses):
        self.all = [(i, i * P, True) for i in range(n_pulses)]
        self.known_ns = 0
        self.pulses = PulseLog()

    def open(self):
        pass

    def start(self, rate_hz):
        pass

    def close(self):
        pass

    def wait_for_pulse(self, t_ns, timeout_s):
        return True

    def pulse_times(self, after_index=-1):
        return [p for p in self.all if p[0] > after_index and p[1] <= self.known_ns][-1024:]

    def stats(self):
        return {"reconnects": 0, "clock": {}}


class ScriptedCamera(FrameSource):
    """Frames ``(camera index, pulse it was exposed on[, time the box had reported up to])``, stamped LAT after."""

    name = "scripted"

    def __init__(self, box, frames):
        self.box, self.frames = box, iter(frames)
        self.shape, self.dtype, self.fps = (2, 2), np.uint8, 0.0

    def open(self):
        pass

    def read(self):
        index, pulse, *known = next(self.frames)
        stamp = pulse * P + LAT
        self.box.known_ns = known[0] if known else stamp
        return CapturedFrame(np.zeros((2, 2), np.uint8), index, stamp, stamp)

    def close(self):
        pass


def read_scripted(frames, n_pulses=100):
    """Read every scripted frame through TriggeredSource; returns (triggers, stats)."""
    box = ScriptedBox(n_pulses)
    src = TriggeredSource(ScriptedCamera(box, frames), box, rate_hz=1e9 / P)
    src.open()
    triggers = [src.read().trigger for _ in frames]
    return triggers, src.stats()


STEADY = [(k, k) for k in range(10)]  # camera frame k on pulse k


@pytest.mark.parametrize(
    "frames, triggers, dropped, unpaired, gaps",
    [
        # frame 10's pulse report came too late (a USB stall): it is unpaired, and pulse 10 did get a frame
        (STEADY + [(10, 10, 10 * P - 1), (11, 11)], list(range(10)) + [-1, 11], [], [[10, 10]], []),
        # the camera missed pulse 10: a dropped frame, nothing unpaired
        (STEADY + [(10, 11), (11, 12)], list(range(10)) + [11, 12], [[10, 10]], [], []),
        # both in a row: frame 10 unpaired (its pulse was 10), then the camera missed pulse 12
        (STEADY + [(10, 10, 10 * P - 1), (11, 11), (12, 13)], list(range(10)) + [-1, 11, 13],
         [[12, 12]], [[10, 10]], []),
        # the driver lost frame 10: a camera gap, and its pulse got no frame
        (STEADY + [(11, 11)], list(range(10)) + [11], [[10, 10]], [], [[10, 10]]),
    ],
)
def test_an_unpaired_frame_is_not_also_a_dropped_frame(frames, triggers, dropped, unpaired, gaps):
    got, stats = read_scripted(frames)
    assert got == triggers
    assert stats["dropped_frame_pulses"] == dropped
    assert stats["unpaired_frame_indices"] == unpaired and stats["camera_gap_frames"] == gaps
    assert (stats["dropped_frames"], stats["unpaired_frames"]) == (sum(b - a + 1 for a, b in dropped), len(unpaired))


def test_dropped_frames_are_counted_exactly_after_a_long_gap():
    # the camera missed pulses 10 to 2998 (a loose trigger cable for 15 s); only the newest 1024 pulses are handed out
    p = PulsePairer(P)
    pulses = [(i, i * P, True) for i in range(3000)]
    for k in range(10):
        assert p.pair(k, k * P + LAT, pulses[: k + 1]).trigger == k
    r = p.pair(10, 2999 * P + LAT, pulses[-1024:])
    assert (r.trigger, r.skipped) == (2999, range(10, 2999))
    triggers, stats = read_scripted(STEADY + [(10, 2999)], n_pulses=3000)
    assert triggers[-1] == 2999
    assert (stats["dropped_frames"], stats["dropped_frame_pulses"]) == (2989, [[10, 2998]])


def test_relearning_the_latency_follows_the_camera_index():
    p = PulsePairer(P)
    pulses = [(i, i * P, True) for i in range(40)]
    for k in range(10):
        assert p.pair(k, k * P + LAT, pulses[: k + 1]).trigger == k
    # the reports of pulses 10 on are held up (a USB stall): 8 unpaired frames, and the latency is forgotten
    for k in range(10, 18):
        assert not p.pair(k, k * P + LAT, pulses[:10])
    assert p.latency_ns is None
    r = p.pair(18, 18 * P + LAT, pulses[:16])  # pulse 18, the camera index's, not reported yet: not guessed
    assert not r and "pulse 18 (the camera index's, from frame 9 on pulse 9) not reported yet" in r.reason
    assert [p.pair(k, k * P + LAT, pulses).trigger for k in range(19, 24)] == list(range(19, 24))
    assert p.latency_ns == LAT
    assert list(p.acquisitions) == [
        {"camera": 0, "pulse": 0, "latency_ms": 3.0, "candidates": 1, "rule": "earliest"},
        {"camera": 19, "pulse": 19, "latency_ms": 3.0, "candidates": 10, "rule": "sequence"},
    ]


@pytest.mark.parametrize(
    "frames, acquisition, warned",
    [
        # one pulse before the first stamp within max latency: no doubt
        (STEADY, {"camera": 0, "pulse": 0, "latency_ms": 3.0, "candidates": 1, "rule": "earliest"}, False),
        # the driver lost frames 0 and 1 (first index 2, on pulse 2): three pulses are plausible, the earliest is taken
        (STEADY[2:], {"camera": 2, "pulse": 0, "latency_ms": 13.0, "candidates": 3, "rule": "earliest"}, True),
    ],
)
def test_the_first_acquisition_is_recorded_and_an_ambiguous_one_warned(frames, acquisition, warned, caplog):
    triggers, stats = read_scripted(frames)
    assert triggers == list(range(len(frames)))  # the documented rule, the earliest pulse: here two early, as warned
    assert stats["acquisitions"] == [acquisition]
    first = frames[0][0]
    assert (stats["camera_gaps"], stats["camera_gap_frames"]) == (first, [[0, first - 1]] if first else [])
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any("latency of 13.000 ms, the earliest of 3 plausible pulses" in m for m in warnings) == warned
