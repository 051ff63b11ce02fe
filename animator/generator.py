"""The generator: the virtual fish's N-1 bends at any time, for a given speed and turn rate.

Speed, frequency and amplitude (documented relation)
----------------------------------------------------
Fish swim a roughly constant distance per tail beat (the stride, 0.6-0.8 body lengths for cruising
zebrafish and larvae), so the tail-beat frequency grows in proportion to speed, while the amplitude
quickly saturates near 0.2 body lengths peak to peak (Bainbridge 1958; Videler 1993). The Strouhal
number St = f * A_pp / U = A_pp / stride then stays in the efficient band 0.2-0.4. The generator uses

    f(U) = clip(U / (stride * L), min_freq_hz, max_freq_hz)        U > 0
    a(U) = clip(U / U_full, idle_amplitude, 1)                      amplitude, a fraction of the model's

with U in body lengths/s, the stride learned from the poses (speed = stride * f over the whole beats of every swimming
stretch, stored in the motion file), or ``stride_bl`` from the config, or 0.7 where neither is known; U_full is
the model's own speed (f_model * stride) unless ``full_amplitude_bl_s`` is set. Below a hover speed the
target is the slow idle motion (``idle_freq_hz``, ``idle_amplitude``). Frequency and amplitude follow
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
        if config.stride_bl > 0:
            self.stride_bl = float(config.stride_bl)
        elif isinstance(learned, (int, float)) and learned >= 0.05:
            self.stride_bl = float(learned)
        else:
            self.stride_bl = DEFAULT_STRIDE_BL
        self.full_speed_bl_s = float(config.full_amplitude_bl_s) or motion.freq_hz * self.stride_bl
        self._weights = joint_weights(self.fractions)
        self.reset()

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
        f = float(_clamp(u / self.stride_bl, self.cfg.min_freq_hz, self.cfg.max_freq_hz))
        f = max(f, float(self.cfg.idle_freq_hz))
        a = float(_clamp(u / self.full_speed_bl_s, self.cfg.idle_amplitude, 1.0))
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
