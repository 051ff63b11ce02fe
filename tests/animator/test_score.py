"""animator.score: what a fish's swimming measures, on hand-built beats with known answers."""

import math

import numpy as np
import pytest

from animator import score
from animator.bodyframe import body_positions

X = body_positions()


def wave(amplitude, lag, n=200, beats=5.0):
    """Curves y = A(x) sin(phi - lag(x)) over ``beats`` beats, with their phases."""
    phi = np.linspace(0, 2 * math.pi * beats, n, endpoint=False)
    return np.sin(phi[:, None] - lag[None, :]) * amplitude[None, :], phi


def test_first_harmonic_gives_amplitude_and_phase():
    amp, lag = 0.02 + 0.08 * X**2, 2 * math.pi * 0.8 * X
    y, phi = wave(amp, lag)
    env, ph = score.wave_shape(score.first_harmonic(y + 0.3, phi))  # an offset does not count
    np.testing.assert_allclose(env, amp, atol=1e-12)
    # phase 0 at the tail, rising toward it: lag - lag(tail)
    np.testing.assert_allclose(ph, lag - lag[-1], atol=1e-9)
    assert score.phase_lag(X, env, ph) == pytest.approx(0.6 * 2 * math.pi * 0.8)


def test_a_standing_wave_with_a_node_has_no_lag():
    # P(x) changes sign at x = 0.41: the phase jumps by pi there, at almost no amplitude
    p = -0.02 * X + 0.12 * X**3
    y, phi = wave(p, np.zeros_like(X))
    env, ph = score.wave_shape(score.first_harmonic(y, phi))
    np.testing.assert_allclose(env, np.abs(p), atol=1e-12)
    assert abs(score.phase_lag(X, env, ph)) < 0.05


def test_compare_and_targets():
    src = {"freq_hz": 4.0, "envelope_bl": {"0.2": 0.01, "1.0": 0.10}, "phase_lag_rad": 3.0, "travelling_index": 0.6}
    close = {"freq_hz": 4.02, "envelope_bl": {"0.2": 0.02, "1.0": 0.115}, "phase_lag_rad": 2.75, "travelling_index": 0.55}
    d = score.compare(src, close)
    assert d["freq_rel"] == pytest.approx(0.005) and d["envelope_bl"]["1.0"] == pytest.approx(0.015)
    assert d["phase_lag_rad"] == pytest.approx(-0.25) and d["phase_lag_rel"] == pytest.approx(-0.25 / 3.0)
    assert score.within_targets(d) == {"freq": True, "envelope": True, "phase_lag": True}
    far = {**close, "freq_hz": 4.1, "envelope_bl": {"0.2": 0.04, "1.0": 0.10}, "phase_lag_rad": 2.5}
    assert score.within_targets(score.compare(src, far)) == {"freq": False, "envelope": False, "phase_lag": False}
    # a small lag: 0.2 rad is the larger tolerance
    assert score.within_targets(score.compare({**src, "phase_lag_rad": 0.1}, {**src, "phase_lag_rad": 0.28}))["phase_lag"]
