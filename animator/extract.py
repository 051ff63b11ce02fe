"""The beat of every stretch where the fish swims: curves in the body frame with their beat phase, the
tail-beat frequency and the stride (steps 1-3 of learning the motion).

1. A rough tail-beat frequency from the spectrum of the tail's bend (:func:`rough_frequency`).
2. Each frame's midline in the fish's own frame, with the slow component (a turn's curvature) taken
   out (:mod:`animator.bodyframe`).
3. Swimming stretches: frames whose one-beat tail-beat amplitude reaches ``min_amplitude_bl`` for at
   least ``min_beats`` beats; turns are part of them. In each, the beat phase from the tail's zero
   crossings and extremes (:mod:`animator.phases`); the frequency from a sine fit with one frequency
   shared by all stretches; per beat, the distance the body swam, for the stride (body lengths per
   beat), and the tail amplitude, for how the stride follows it (:mod:`animator.stride`).

Points are image pixels (x right, y down); lateral displacements and distances in body lengths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from animator.bodyframe import (
    box_weights,
    curl_part,
    split_slow,
    swim_frames,
    to_body_frame,
    turning,
)
from animator.models import fill_periodic, phase_means, predict
from animator.phases import beat_phase, pooled_frequency, sine_fit_frequency
from animator.stride import stride_fit

#: hysteresis of the tail's zero crossings, a fraction of the beat amplitude of all stretches together
HYSTERESIS = 0.25
#: longest gap bridged (tail beats)
MAX_GAP_BEATS = 0.25
#: passes of taking a turn's C-bend out and finding the beat phase again
CURL_PASSES = 2
#: the frequency is searched again at the stretches' own frequency when the spectrum's peak is this far off
REFINE_TOLERANCE = 0.03


@dataclass
class LearnData:
    """Curves of all swimming stretches in the body frame, with their beat phase.

    Falsy (with ``reason``) when no usable stretch was found.

    Attributes
    ----------
    lateral : ndarray (S, 21)
        The beat's lateral displacement (body lengths) at arc-length fractions 0..1.
    slow : ndarray (S, 21)
        The one-beat low-pass taken out of those curves (body lengths).
    before_uncurl : ndarray (S, 21)
        The curves before a turn's C-bend was taken out (:func:`uncurl`; equal outside turns).
    turning : ndarray (S,) bool
        Curves in a turn (:func:`animator.bodyframe.turning`).
    phase : ndarray (S,)
        Beat phase (rad), continuous within a stretch.
    beat : ndarray (S,) int
        Global beat index (unique across stretches), for holding out whole beats.
    t : ndarray (S,)
        Time (s).
    stretch : ndarray (S,) int
        Index of the swimming stretch (0, 1, ...).
    stretches : list of (int, int)
        Row ranges [start, stop) of the pose table that were swum.
    freq_hz : float
        Tail-beat frequency shared by the stretches.
    beat_freq_hz, beat_speed_bl_s, beat_amplitude_bl : ndarray (B,)
        Per whole beat (crossing to the next crossing of the same direction): its frequency, the
        distance the low-passed body centroid swam over it divided by its duration, and the tail
        tip's half peak-to-peak lateral displacement.
    length_px : float
        Median body length (px).
    area_px : float
        Median area of the poses used (px^2).
    fps : float
    """

    lateral: np.ndarray = field(default_factory=lambda: np.zeros((0, 21)))
    slow: np.ndarray = field(default_factory=lambda: np.zeros((0, 21)))
    before_uncurl: np.ndarray = field(default_factory=lambda: np.zeros((0, 21)))
    turning: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    phase: np.ndarray = field(default_factory=lambda: np.zeros(0))
    beat: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stretch: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    stretches: list = field(default_factory=list)
    freq_hz: float = float("nan")
    beat_freq_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))
    beat_speed_bl_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    beat_amplitude_bl: np.ndarray = field(default_factory=lambda: np.zeros(0))
    length_px: float = float("nan")
    area_px: float = float("nan")
    fps: float = float("nan")
    reason: str = ""

    def __bool__(self):
        return not self.reason

    @property
    def n_beats(self):
        return int(np.unique(self.beat).size)

    @property
    def stretches_s(self):
        """Duration of each swimming stretch (s)."""
        return [(b - a) / self.fps for a, b in self.stretches]

    @property
    def speed_bl_s(self):
        """Mean swimming speed over the whole beats (body lengths/s)."""
        return float(np.mean(self.beat_speed_bl_s)) if self.beat_speed_bl_s.size else 0.0

    @property
    def stride_bl(self):
        """Distance swum per tail beat (body lengths): the least-squares U = stride * f over the beats."""
        f, u = self.beat_freq_hz, self.beat_speed_bl_s
        return float(f @ u / (f @ f)) if f.size and f @ f > 0 else 0.0

    @property
    def stride_fit(self):
        """How the stride depends on the tail-beat amplitude over the beats (:func:`animator.stride.stride_fit`)."""
        return stride_fit(self.beat_freq_hz, self.beat_speed_bl_s, self.beat_amplitude_bl)


def rough_frequency(t, bones, valid, f_min=0.5):
    """Rough tail-beat frequency (Hz) from the spectrum of the tail's bend, or NaN.

    The signal is the last bend minus the first (rad): the beat is strongest at the tail, while a turn's
    C-bend of about uniform curvature adds the same to both and cancels. Every valid stretch of at
    least 16 frames is detrended and Hann-windowed, the power spectra are summed and weighted by
    frequency (the spectrum of a half derivative, against what slow drifts remain, without lifting
    white pose noise as much as a full derivative would), and the peak above ``f_min`` (and below
    fps / 2.5) is the beat.

    Parameters
    ----------
    t : ndarray (F,)
        Times (s).
    bones : ndarray (F, N)
        Bone angles (rad).
    valid : ndarray (F,) bool
    f_min : float
        Lowest frequency considered (Hz).
    """
    if bones.shape[1] < 3:
        return float("nan")
    bends = np.angle(np.exp(1j * np.diff(bones, axis=1)))
    sig = bends[:, -1] - bends[:, 0]
    fps = 1.0 / float(np.median(np.diff(t)))
    nfft = 8192
    freqs = np.fft.rfftfreq(nfft, 1.0 / fps)
    power = np.zeros(freqs.size)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], valid.astype(int), [0]))))
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a < 16:
            continue
        x = sig[a:b]
        k = np.arange(x.size)
        x = (x - np.polyval(np.polyfit(k, x, 1), k)) * np.hanning(x.size)
        power += np.abs(np.fft.rfft(x, n=max(nfft, x.size))[: freqs.size]) ** 2
    band = (freqs >= f_min) & (freqs <= fps / 2.5)
    weighted = power * freqs
    if not weighted[band].max(initial=0.0) > 1e-12:
        return float("nan")
    return float(freqs[band][np.argmax(weighted[band])])


def runs_of(mask, min_len):
    """Row ranges [start, stop) of the runs of True in ``mask`` at least ``min_len`` long."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], np.asarray(mask, dtype=int), [0]))))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2]) if b - a >= min_len]


def extract(table, cfg) -> LearnData:
    """Every swimming stretch of a pose table, in the body frame, with its beat phase.

    Parameters
    ----------
    table : rig.poses.PoseTable
        Poses in image pixels (x right, y down).
    cfg : animator.config.AnimatorConfig
        ``min_confidence``, ``min_freq_hz``, ``min_amplitude_bl``, ``min_beats``.

    Returns
    -------
    LearnData
    """
    n = len(table)
    if n < 8:
        return LearnData(reason=f"only {n} frames")
    t = np.asarray(table.t_s, dtype=float)
    if np.any(np.diff(t) <= 0):
        return LearnData(reason="t_s is not increasing")
    valid = table.found & (table.confidence >= cfg.min_confidence)
    valid &= np.all(np.isfinite(table.midline.reshape(n, -1)), axis=1) & np.all(np.isfinite(table.bones), axis=1)
    if valid.sum() < 8:
        return LearnData(reason=f"only {int(valid.sum())} frames with a confident pose")
    seglen = np.linalg.norm(np.diff(table.midline, axis=1), axis=2).sum(axis=1)
    length_px = float(np.median(seglen[valid]))
    fps = 1.0 / float(np.median(np.diff(t)))
    f0 = rough_frequency(t, table.bones, valid, f_min=cfg.min_freq_hz)
    if not np.isfinite(f0) or f0 <= 0:
        return LearnData(reason="no tail beats found (the tail's bend does not change)")
    data = extract_at(table, cfg, t, valid, length_px, fps, f0)
    if data and abs(data.freq_hz - f0) > REFINE_TOLERANCE * f0:
        # the spectrum's peak was off (a harmonic, a short clip): once more at the stretches' frequency
        again = extract_at(table, cfg, t, valid, length_px, fps, data.freq_hz)
        if again:
            data = again
    return data


def extract_at(table, cfg, t, valid, length_px, fps, f0) -> LearnData:
    """:func:`extract` for a given rough beat frequency ``f0`` (Hz), which sets the low-pass windows."""
    per_beat = fps / f0
    # a gap of a few frames (a pose the tracker was unsure of) is bridged for the frame and the phase,
    # and its frames are not learned from
    midline, bridged = bridge_gaps(table.midline, valid, max(1, int(MAX_GAP_BEATS * per_beat)))
    measured = valid.copy()
    valid = valid | bridged
    origins, axes = swim_frames(midline, valid, per_beat)
    framed = valid & np.all(np.isfinite(origins), axis=1)
    lateral = to_body_frame(np.where(framed[:, None, None], midline, 0.0), np.where(framed[:, None], origins, 0.0),
                            np.where(framed[:, None], axes, 1.0), length_px)
    wave, slow = split_slow(lateral, framed, per_beat)
    usable = framed & np.all(np.isfinite(slow), axis=1)
    if not usable.any():
        return LearnData(reason=f"no stretch of two beats ({int(math.ceil(2 * per_beat))} frames) with a pose in each frame",
                         length_px=length_px, fps=fps)
    # the tail-beat amplitude over one beat (what of it lies in the stretch): sqrt(2) x its RMS
    box = box_weights(per_beat)
    sq = np.convolve(np.where(usable, wave[:, -1], 0.0) ** 2, box, "same")
    amp = np.sqrt(2.0 * sq / np.maximum(np.convolve(usable.astype(float), box, "same"), 1e-12))
    swimming = usable & (np.nan_to_num(amp) >= cfg.min_amplitude_bl)
    stretches = runs_of(swimming, max(8, int(math.ceil(cfg.min_beats * per_beat))))
    if not stretches:
        return LearnData(reason=f"no swimming: no {cfg.min_beats:g} beats in a row with a tail-beat amplitude of at least "
                         f"{cfg.min_amplitude_bl:g} body lengths", length_px=length_px, fps=fps)
    hyst = HYSTERESIS * float(np.percentile(np.abs(np.concatenate([wave[a:b, -1] for a, b in stretches])), 95))
    turns = turning(axes, framed, fps, per_beat)
    # the beat's phase from the tail, then, in turns, the C-bend that the one-beat low-pass could not
    # follow taken out as well (what the mean beat leaves, its quadratic part), and the phase again
    beat_only = wave.copy()
    for k in range(CURL_PASSES + 1):
        found = _phases(t, beat_only, stretches, hyst, cfg.min_beats, measured)
        if found is None:
            return LearnData(reason=f"{len(stretches)} swimming stretches, none with whole tail beats", length_px=length_px, fps=fps)
        rows, ph = found[0], found[1]
        if not turns[rows].any() or k == CURL_PASSES:
            break
        mean_beat = mean_beat_of(beat_only[rows], ph)
        beat_only[rows] = uncurl(wave[rows], ph, turns[rows], mean_beat)
    rows, ph, beat, sid, kept, phases = found
    freq = sine_fit_frequency([(t[a:b], beat_only[a:b, -1]) for a, b in kept], pooled_frequency(phases))
    per = np.concatenate([_beats(bp, t[a:b], beat_only[a:b, -1], origins[a:b], length_px) for bp, (a, b) in zip(phases, kept)], axis=1)
    areas = np.asarray(table.area, dtype=float)[rows]
    return LearnData(
        lateral=beat_only[rows],
        slow=slow[rows],
        before_uncurl=wave[rows],
        turning=turns[rows],
        phase=ph,
        beat=beat,
        t=t[rows],
        stretch=sid,
        stretches=kept,
        freq_hz=float(freq),
        beat_freq_hz=per[0],
        beat_speed_bl_s=per[1],
        beat_amplitude_bl=per[2],
        length_px=length_px,
        area_px=float(np.nanmedian(areas)) if np.isfinite(areas).any() else float("nan"),
        fps=fps,
    )


def bridge_gaps(midlines, valid, max_frames):
    """Midlines (T, K, 2) with gaps of at most ``max_frames`` invalid frames between valid ones filled by
    linear interpolation in time; returns (midlines, the bridged frames)."""
    mid = np.array(midlines, dtype=float)
    ok = np.asarray(valid, dtype=bool)
    bridged = np.zeros(ok.size, dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate(([1], ok.astype(int), [1]))))
    for a, b in zip(edges[::2], edges[1::2]):
        if 0 < a and b < ok.size and b - a <= max_frames:
            w = (np.arange(a, b) - (a - 1)) / (b - (a - 1))
            mid[a:b] = (1 - w)[:, None, None] * mid[a - 1] + w[:, None, None] * mid[b]
            bridged[a:b] = True
    return mid, bridged


def mean_beat_of(lateral, phase, phases=64):
    """The mean beat: phase means of curves (S, K) at ``phases`` phases, gaps filled, (phases, K)."""
    return fill_periodic(phase_means(lateral, phase, phases)[0])


def uncurl(lateral, phase, turns, mean_beat):
    """Curves (S, K) with, where ``turns``, the quadratic (C-bend) part of what ``mean_beat`` (M, K)
    leaves of them taken out."""
    lat = np.asarray(lateral, dtype=float)
    sel = np.asarray(turns, dtype=bool)
    out = lat.copy()
    if sel.any():
        out[sel] = lat[sel] - curl_part(lat[sel] - predict(mean_beat, np.asarray(phase)[sel]))
    return out


def _phases(t, wave, stretches, hyst, min_beats, measured):
    """Beat phases of the stretches: (rows, phase, beat index, stretch index, kept stretches, their
    BeatPhase objects), rows only where ``measured``, or None when no stretch has whole beats."""
    rows, ph, beat, sid, kept, phases = [], [], [], [], [], []
    offset = 0
    for a, b in stretches:
        bp = beat_phase(t[a:b], wave[a:b, -1], hysteresis=hyst)
        if not bp or (bp.crossing_t.size - 1) / 2 < 0.5 * min_beats:
            continue
        inside = np.isfinite(bp.phase)
        bi = np.floor(bp.phase[inside] / (2 * math.pi)).astype(int)
        bi = bi - bi.min()
        inside &= measured[a:b]
        bi = bi[measured[a:b][np.isfinite(bp.phase)]]
        p = bp.phase[inside]
        rows.append(np.flatnonzero(inside) + a)
        ph.append(p)
        beat.append(bi + offset)
        sid.append(np.full(p.size, len(kept)))
        kept.append((a, b))
        phases.append(bp)
        offset += int(bi.max()) + 1
    if not kept:
        return None
    return np.concatenate(rows), np.concatenate(ph), np.concatenate(beat), np.concatenate(sid), kept, phases


def _beats(bp, t, y_tail, origins, length_px):
    """Per whole beat of one stretch: (frequency Hz, speed BL/s, tail amplitude BL), shape (3, B)."""
    ct = bp.crossing_t
    if ct.size < 3:
        return np.zeros((3, 0))
    step = np.linalg.norm(np.diff(origins, axis=0), axis=1)
    path = np.concatenate(([0.0], np.cumsum(step))) / length_px
    t0, t1 = ct[:-2], ct[2:]
    dist = np.interp(t1, t, path) - np.interp(t0, t, path)
    amp = np.array([0.5 * np.ptp(y_tail[(t >= a) & (t <= b)]) if np.any((t >= a) & (t <= b)) else np.nan for a, b in zip(t0, t1)])
    return np.stack([1.0 / (t1 - t0), dist / (t1 - t0), amp])

