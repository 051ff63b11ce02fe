"""animator.phases: zero crossings, beat phase, outgoing/returning phases."""

import math

import numpy as np
import pytest

from animator.phases import OUTGOING, RETURNING, beat_phase, phase_kind, pooled_frequency, zero_crossings


def test_zero_crossings_of_a_sine_are_exact():
    t = np.arange(0, 1.05, 0.01)
    y = np.sin(2 * math.pi * 2 * t + 0.3)
    times, dirs = zero_crossings(t, y, 0.2)
    # up-crossings where 2*pi*2*t + 0.3 = 2*pi*k, down-crossings at pi + 2*pi*k
    expect = (np.arange(1, 5) * math.pi - 0.3) / (4 * math.pi)
    np.testing.assert_allclose(times, expect, atol=2e-4)
    np.testing.assert_array_equal(dirs, [-1, 1, -1, 1])


def test_hysteresis_ignores_jitter_around_zero():
    t = np.arange(8.0)
    y = np.array([-1.0, 0.05, -0.05, 0.05, 1.0, 0.05, -0.05, -1.0])
    times, dirs = zero_crossings(t, y, 0.5)
    np.testing.assert_array_equal(dirs, [1, -1])
    # up: the last sign change before +1 is between t=2 and t=3; down: between t=5 and t=6
    np.testing.assert_allclose(times, [2.5, 5.5])


@pytest.mark.parametrize("bad, match", [((np.zeros(3), np.zeros(4), 0.1), "same length"), ((np.zeros(3), np.zeros(3), -1), "hysteresis")])
def test_zero_crossings_checks_inputs(bad, match):
    with pytest.raises(ValueError, match=match):
        zero_crossings(*bad)


def test_beat_phase_of_a_sine_is_linear_with_extremes_at_quarters():
    f = 3.0
    t = np.arange(0, 2.0, 0.005)
    y = 0.1 * np.sin(2 * math.pi * f * t - 1.0)
    bp = beat_phase(t, y)
    assert bp
    inside = np.isfinite(bp.phase)
    # the phase equals 2*pi*f*t - 1 up to a multiple of 2*pi
    d = bp.phase[inside] - (2 * math.pi * f * t[inside] - 1.0)
    np.testing.assert_allclose(d - d[0], 0.0, atol=2e-3)
    assert abs(d[0] / (2 * math.pi) - round(d[0] / (2 * math.pi))) < 1e-3
    assert abs(pooled_frequency([bp]) - f) < 1e-4


def test_beat_phase_fails_with_a_reason():
    t = np.linspace(0, 1, 50)
    assert beat_phase(t, np.zeros(50)).reason == "the tail does not move"
    bp = beat_phase(t, np.sin(2 * math.pi * 0.6 * t))
    assert not bp and "zero crossings" in bp.reason
    with pytest.raises(ValueError, match="phases"):
        pooled_frequency([bp])


def test_pooled_frequency_ignores_run_offsets():
    runs = []
    for start, off in ((0.0, 0.0), (5.0, 1.3)):
        t = np.arange(start, start + 1.5, 0.004)
        runs.append(beat_phase(t, np.sin(2 * math.pi * 4.0 * t + off)))
    assert abs(pooled_frequency(runs) - 4.0) < 1e-3


def test_phase_kind():
    phi = np.array([0.1, 1.5, 1.7, 3.0, math.pi + 0.1, math.pi + 1.6])
    np.testing.assert_array_equal(phase_kind(phi), [OUTGOING, OUTGOING, RETURNING, RETURNING, OUTGOING, RETURNING])


def test_sine_fit_frequency_shares_one_frequency_and_ignores_a_glitch():
    from animator.phases import sine_fit_frequency

    segs = []
    for start, phase0, amp in ((0.0, 0.3, 0.1), (3.0, 2.0, 0.05)):
        t = np.arange(start, start + 0.6, 0.01)
        y = amp * np.sin(2 * math.pi * 4.0 * t + phase0) + 0.01
        segs.append((t, y))
    segs[1][1][20] += 0.3  # one wild tail-tip sample
    assert sine_fit_frequency(segs, 3.8) == pytest.approx(4.0, rel=2e-3)
    with pytest.raises(ValueError, match="f_init"):
        sine_fit_frequency(segs, 0.0)


def test_pooled_frequency_with_two_disagreeing_periods_uses_the_median():
    from types import SimpleNamespace

    from animator.phases import pooled_frequency

    # two periods, 0.2 s and 0.3 s: neither is within 15 % of their median 0.25 s
    bp = SimpleNamespace(crossing_t=np.array([0.0, 0.1, 0.2, 0.4]))
    assert pooled_frequency([bp]) == pytest.approx(1 / 0.25)
