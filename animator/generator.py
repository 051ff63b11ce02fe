"""The generator: the virtual fish's N-1 bends at any time, for a given speed and turn rate.

Speed, frequency and amplitude (documented relation)
----------------------------------------------------
Fish swim a roughly constant distance per tail beat (the stride, 0.6-0.8 body lengths for cruising
zebrafish and larvae), so the tail-beat frequency grows in proportion to speed, while the amplitude
quickly saturates near 0.2 body lengths peak to peak (Bainbridge 1958; Videler 1993). The Strouhal
number St = f * A_pp / U = A_pp / stride then stays in the efficient band 0.2-0.4. The generator uses

    a(U) = clip(U / U_full, idle_amplitude, 1)                      amplitude, a fraction of the model's
    f(U) = clip(U / stride(a), min_freq_hz, max_freq_hz)            U > 0

with U in body lengths/s, the stride learned from the poses (speed = stride * f over the whole beats of every swimming
stretch, stored in the motion file), or ``stride_bl`` from the config, or 0.7 where neither is known. Where the
motion file also learned how the stride follows the tail amplitude (``parameters.stride_amplitude``, kept
only when the beats support it: :func:`animator.extract.stride_fit`) and the config does not fix the stride,
stride(a) = s0 + s1 * (a * A_model - A_ref), A_model the table's tail amplitude, held within the learned beats'
amplitudes; otherwise it is constant. :meth:`Generator.speed_bl_s` is the one place speed comes from the
beat (f * stride(a)). U_full is the model's own speed (f_model * stride(1)) unless ``full_amplitude_bl_s`` is
set. Below a hover speed the target is the slow idle motion (``idle_freq_hz``, ``idle_amplitude``). Frequency and amplitude follow
their targets with a first-order lag (``smooth_s``), solved exactly for each time step, and the beat
phase is the time integral of the frequency, so the bends are continuous at any display rate and for
any change of speed.

Turning adds a curvature: a total body bend of ``turn_gain_s * turn_rate`` (limited to
``max_turn_bend_rad``), spread over the joints in proportion to the body length around each joint.
The curvature and an amplitude gain (a courtship display) follow the same first-order lag as the
frequency, so a sudden change of turn rate, gain or behaviour never makes the bends jump.

Signs. Bends compose as in :func:`rig.body.bones_from_bends`: a positive bend rotates every bone behind
it in the positive angle sense (the sense of a positive heading change). A fish turning toward positive
heading curls its body toward the turn (C-bend: snout and tail both on the inside), and along its chain,
from the snout back, that curl rotates each bone *against* the turn: the turn's bends are
``-turn_gain_s * turn_rate`` (the same holds for the sim's truth: ``sim.fish`` curls its turns this way).
The motion file's body frame has image handedness, which the display mirrors, so the beat's bends change
sign here (:func:`animator.calibration.tank_bends_to_display`; a symmetric beat looks the same either way).
"""

from __future__ import annotations

import math

import numpy as np

from rig import body
from rig.motion import X_BODY, MotionFile, chain_from_lateral

DEFAULT_STRIDE_BL = 0.7


def _clamp(v, lo, hi):
    return lo if v < lo else hi if v > hi else v
HOVER_SPEED_BL_S = 0.05


def default_motion() -> MotionFile:
    """The built-in motion: a head-to-tail travelling wave at 3 Hz (rig.body defaults)."""
    from rig.motion import motion_from_wave

    return motion_from_wave(body.TravellingWave(), phases=64, source={"kind": "builtin", "wave": "TravellingWave"})


def joint_weights(fractions):
    """Share of a uniform body curvature at each of the N-1 joints: the mean length of the two bones
    meeting there, normalised to sum to 1, shape (N-1,)."""
    f = np.asarray(fractions, dtype=float)
    if f.size < 2:
        return np.zeros(0)
    w = 0.5 * (f[:-1] + f[1:])
    return w / w.sum()


class Generator:
    """Bends of the virtual fish over time.

    Parameters
    ----------
    motion : rig.motion.MotionFile
        The learned (or built-in) beat.
    fractions : array_like (N,)
        Bone-length fractions of the ``[fish]`` chain.
    config : animator.config.AnimatorConfig
        ``stride_bl``, ``min_freq_hz``, ``max_freq_hz``, ``full_amplitude_bl_s``, ``idle_freq_hz``,
        ``idle_amplitude``, ``turn_gain_s``, ``max_turn_bend_rad``, ``smooth_s``.
    """

    def __init__(self, motion: MotionFile, fractions, config):
        self.motion = motion
        self.fractions = body.bone_fractions(len(fractions), fractions)
        self.cfg = config
        params = motion.raw.get("parameters", {}) or {}
        learned = params.get("stride_bl")
        # the model's tail amplitude (half peak-to-peak, BL): amplitude fraction 1
        self.tail_amplitude_bl = 0.5 * float(np.ptp(motion.lateral_at_phase(np.arange(256) / 256)[:, -1]))
        self.stride_slope, self.amplitude_ref_bl, self.amplitude_range_bl = 0.0, 0.0, None
        if config.stride_bl > 0:
            self._stride0 = float(config.stride_bl)
        elif isinstance(learned, (int, float)) and learned >= 0.05:
            self._stride0 = float(learned)
            self._learned_slope(params.get("stride_amplitude"))
        else:
            self._stride0 = DEFAULT_STRIDE_BL
        self.stride_bl = self.stride_at(1.0)
        self.full_speed_bl_s = float(config.full_amplitude_bl_s) or self.speed_bl_s(motion.freq_hz)
        self._weights = joint_weights(self.fractions)
        self.reset()

    def _learned_slope(self, fit):
        """Take the stride's slope in tail amplitude from the motion file's ``stride_amplitude`` (absent
        in older files, or not ``sloped``: the stride stays constant)."""
        if not isinstance(fit, dict) or fit.get("sloped") is not True:
            return
        s1, ref, rng = fit.get("s1_bl_per_bl"), fit.get("amplitude_ref_bl"), fit.get("amplitude_range_bl")
        nums = [s1, ref] + (list(rng) if isinstance(rng, (list, tuple)) and len(rng) == 2 else [None])
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in nums):
            self.stride_slope, self.amplitude_ref_bl = float(s1), float(ref)
            self.amplitude_range_bl = (float(min(rng)), float(max(rng)))

    def stride_at(self, amplitude=1.0):
        """Stride (body lengths per beat) at an amplitude (fraction of the model's): the learned line in
        the tail amplitude, held at the ends of the learned beats' range, at least 0.05."""
        if not self.stride_slope:
            return self._stride0
        a = float(_clamp(float(amplitude) * self.tail_amplitude_bl, *self.amplitude_range_bl))
        return max(0.05, self._stride0 + self.stride_slope * (a - self.amplitude_ref_bl))

    def speed_bl_s(self, freq_hz, amplitude=1.0):
        """Forward speed (body lengths/s) of a beat at ``freq_hz`` and ``amplitude`` (fraction of the
        model's): frequency times the stride at that amplitude."""
        return float(freq_hz) * self.stride_at(amplitude)

    def reset(self, t_s=None, phase=0.0):
        """Forget the state: the next call starts at beat phase ``phase`` (cycles) with the targets of
        its speed."""
        self._t = None if t_s is None else float(t_s)
        self._phase = float(phase) % 1.0
        self._freq = None
        self._amp = None
        self._curl = 0.0

    def targets(self, speed_bl_s):
        """Target (frequency Hz, amplitude fraction) for a speed (body lengths/s), see the module doc."""
        u = abs(float(speed_bl_s))
        if u < HOVER_SPEED_BL_S:
            return float(self.cfg.idle_freq_hz), float(self.cfg.idle_amplitude)
        a = float(_clamp(u / self.full_speed_bl_s, self.cfg.idle_amplitude, 1.0))
        f = float(_clamp(u / self.stride_at(a), self.cfg.min_freq_hz, self.cfg.max_freq_hz))
        f = max(f, float(self.cfg.idle_freq_hz))
        return f, a

    def _advance(self, t_s, speed_bl_s, turn_rate, gain):
        f_t, a_t = self.targets(speed_bl_s)
        a_t *= float(gain)
        c_t = self._turn_total(turn_rate)
        if self._t is None or self._freq is None:
            self._t = float(t_s)
            self._freq, self._amp, self._curl = f_t, a_t, c_t
            return
        dt = float(t_s) - self._t
        if dt <= 0:
            return
        tau = float(self.cfg.smooth_s)
        k = 1.0 if tau <= 0 else 1.0 - math.exp(-dt / tau)
        f0 = self._freq
        self._freq = f0 + (f_t - f0) * k
        self._amp += (a_t - self._amp) * k
        self._curl += (c_t - self._curl) * k
        # exact integral of the first-order frequency response over dt
        if tau <= 0:
            self._phase += f_t * dt
        else:
            self._phase += f_t * dt + (f0 - f_t) * tau * k
        self._phase %= 1.0
        self._t = float(t_s)

    @property
    def freq_hz(self):
        """Current tail-beat frequency (Hz)."""
        return float(self._freq or 0.0)

    @property
    def amplitude(self):
        """Current amplitude (fraction of the model's)."""
        return float(self._amp or 0.0)

    def _turn_total(self, turn_rate_rad_s):
        return float(_clamp(self.cfg.turn_gain_s * float(turn_rate_rad_s), -self.cfg.max_turn_bend_rad, self.cfg.max_turn_bend_rad))

    def turn_bends(self, turn_rate_rad_s):
        """Bends (N-1,) of the turn curvature for a steady turn rate (rad/s, heading change): the body
        curls toward the turn, which is bends of the opposite sign (see the module docstring)."""
        return -self._turn_total(turn_rate_rad_s) * self._weights

    def bends(self, t_s, speed_bl_s, turn_rate_rad_s=0.0, amplitude_gain=1.0):
        """Bends of the N-bone chain at time ``t_s`` (:meth:`pose`'s bends)."""
        return self.pose(t_s, speed_bl_s, turn_rate_rad_s, amplitude_gain)[0]

    def pose(self, t_s, speed_bl_s, turn_rate_rad_s=0.0, amplitude_gain=1.0):
        """The body at time ``t_s``: its bends, and how it sits on its course (the yaw and the sideways
        recoil of a beating fish).

        Parameters
        ----------
        t_s : float
            Time (s); calls should come in increasing time (an earlier time holds the state).
        speed_bl_s : float
            Swimming speed (body lengths/s).
        turn_rate_rad_s : float
            Heading change (rad/s), display convention; the body curls toward the turn.
        amplitude_gain : float
            Extra factor on the beat amplitude (e.g. a courtship display); eased in like the speed.

        Returns
        -------
        bends : ndarray (N-1,)
            Bends (rad), display convention.
        yaw : float
            Bone 0's angle from the course (rad, display convention): the fish's heading is the
            course's plus ``yaw``.
        recoil_bl : float
            Sideways displacement of the middle of the body from the course (body lengths), toward the
            left of the course as seen in display axes (the course direction turned by +pi/2).
        """
        if not math.isfinite(float(t_s)):
            raise ValueError(f"t_s must be finite, got {t_s}")
        self._advance(t_s, speed_bl_s, turn_rate_rad_s, amplitude_gain)
        lateral = self.motion.lateral_at_phase(self._phase) * self._amp
        angles = chain_from_lateral(lateral, self.fractions)
        # the motion's frame has image handedness and the display mirrors it: angles change sign; the
        # body frame's x runs snout to tail, against the course, so its +y is the course's left
        bends = -body.bends_from_bones(angles) - self._curl * self._weights
        recoil = float(np.interp(0.5, X_BODY, lateral))
        return bends, -float(angles[0]), recoil
