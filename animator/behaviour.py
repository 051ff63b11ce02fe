"""Behaviour: how the virtual fish responds to the live one.

The live fish's pose (camera pixels) is mapped to the tank and to the glass by the calibration
(:mod:`animator.calibration`) and smoothed; the virtual fish is a point with a heading that moves in the
horizontal plane behind the glass (display ``x_mm`` along the glass, ``depth_mm`` behind it), steered by
the current behaviour toward a target under speed, acceleration and turn-rate limits, so it never jumps.
Its bends come from the generator (:mod:`animator.generator`) at its speed and turn rate.

Behaviours (``[animator] behaviour``, or :meth:`Animator.set_behaviour` live):

``cruise``    swim back and forth along the glass at ``cruise_depth_mm`` and ``cruise_speed_bl_s``.
``approach``  go to the display point nearest the live fish (its x, ``min_depth_mm``) and stop there.
``follow``    match the live fish's position along the glass at ``cruise_depth_mm``.
``court``     approach, then swim back and forth broadside (heading 0 or pi) within
              ``court_span_mm`` of the live fish at ``min_depth_mm``, the beat ``court_amplitude`` stronger.
``avoid``     keep ``avoid_distance_mm`` along the glass away from the live fish, deep (``max_depth_mm``).
``playback``  replay ``<playback_session>/stimulus.csv`` (the yoked control).
``static``    a still, straight fish where it is.
``hover``     stay in place with the slow idle motion.

Rules (``rules = true``): ``near_behaviour`` while the live fish is within ``near_mm`` of the glass,
``far_behaviour`` while it is farther, ``lost_behaviour`` after ``lost_after_s`` without a confident
pose. A manual :meth:`set_behaviour` turns the rules off; ``set_behaviour('auto')`` turns them on again.
Without a live fish (never seen, or lost), the behaviours aim at its last known position.
"""

from __future__ import annotations

import math

from animator.calibration import Calibration
from animator.config import BEHAVIOURS, AnimatorConfig
from animator.generator import Generator, default_motion
from rig.body import wrap_angle
from rig.errors import VfishError

#: largest integration step of the virtual fish's motion (s)
MAX_STEP_S = 0.01
#: longest gap integrated at once; after a longer pause the fish carries on from where it was (s)
MAX_GAP_S = 1.0
#: time constant of heading control (s)
HEADING_TAU_S = 0.2


def _clamp(v, lo, hi):
    """Scalar clip (np.clip costs microseconds on scalars)."""
    return lo if v < lo else hi if v > hi else v


class BehaviourError(VfishError, ValueError):
    """An unknown behaviour name or a behaviour that cannot run (e.g. playback without a session)."""


class LiveFish:
    """The live fish along the glass, smoothed: ``x_mm`` along the glass, ``distance_mm`` in front of it.

    Attributes
    ----------
    seen : bool
        A confident pose has arrived at least once.
    t_ns : int
        Time of the last confident pose.
    """

    def __init__(self, smooth_s):
        self.smooth_s = float(smooth_s)
        self.reset()

    def reset(self):
        self.seen = False
        self.t_ns = 0
        self.x_mm = 0.0
        self.distance_mm = 0.0
        self.vx_mm_s = 0.0

    def update(self, x_mm, distance_mm, t_ns):
        if not self.seen:
            self.seen, self.t_ns, self.x_mm, self.distance_mm, self.vx_mm_s = True, int(t_ns), float(x_mm), float(distance_mm), 0.0
            return
        dt = (int(t_ns) - self.t_ns) * 1e-9
        if dt <= 0:
            return
        k = 1.0 if self.smooth_s <= 0 else 1.0 - math.exp(-dt / self.smooth_s)
        x_old = self.x_mm
        self.x_mm += (float(x_mm) - self.x_mm) * k
        self.distance_mm += (float(distance_mm) - self.distance_mm) * k
        self.vx_mm_s += ((self.x_mm - x_old) / dt - self.vx_mm_s) * k
        self.t_ns = int(t_ns)

    def lost(self, t_ns, after_s):
        """True when no confident pose came for ``after_s`` seconds (or never)."""
        return (not self.seen) or (int(t_ns) - self.t_ns) * 1e-9 > after_s


class Animator:
    """The virtual fish's state and behaviour (the library core of the animator node).

    Parameters
    ----------
    config : animator.config.AnimatorConfig
    fish : rig.config.FishConfig
        Body length (mm) and the bone chain.
    motion : rig.motion.MotionFile, optional
        The beat; default: ``config.motion_file`` if set, else the built-in travelling wave.
    calibration : animator.calibration.Calibration, optional
        Camera pixels -> tank -> glass (the animator node's, from calibration.toml); default: from
        ``config``'s calibration fields.

    Attributes
    ----------
    behaviour : str
        The behaviour now in force.
    """

    def __init__(self, config: AnimatorConfig, fish, motion=None, calibration: Calibration | None = None):
        self.cfg = config
        self.fish = fish
        self.length_mm = float(fish.length_mm)
        self.n_bones = int(fish.n_bones)
        if motion is None:
            if config.motion_file:
                from rig.motion import load_motion

                motion = load_motion(config.motion_file)
            else:
                motion = default_motion()
        self.motion = motion
        self.calibration = calibration if calibration is not None else Calibration.from_config(config)
        self.generator = Generator(motion, fish.fractions, config)
        self.live = LiveFish(config.pose_smooth_s)
        self._playback = None
        self._playback_t0 = None
        self.rules = bool(config.rules)
        self.behaviour = "cruise"
        self.reset()
        self.set_behaviour(config.behaviour, manual=False)

    # ---------------------------------------------------------------- state

    def reset(self):
        """Start again: the virtual fish at the screen centre, cruise depth, heading 0, at rest."""
        self.x_mm = 0.0
        self.depth_mm = float(_clamp(self.cfg.cruise_depth_mm, self.cfg.min_depth_mm, self.cfg.max_depth_mm))
        self.heading = 0.0
        self.speed_mm_s = 0.0
        self.turn_rate = 0.0
        self._t_ns = None
        self._cruise_dir = 1.0
        self._court_dir = 1.0
        self.live.reset()
        self.generator.reset()

    def place(self, x_mm, heading, speed_bl_s=0.0):
        """Put the virtual fish at ``x_mm`` along the glass (clipped to the screen), facing ``heading``
        (rad, display convention), swimming at ``speed_bl_s``; cruise carries on the way it faces."""
        lim = self.x_limit_mm
        self.x_mm = float(_clamp(float(x_mm), -lim, lim))
        self.heading = float(wrap_angle(heading))
        self.speed_mm_s = float(speed_bl_s) * self.length_mm
        self._cruise_dir = 1.0 if math.cos(self.heading) >= 0 else -1.0

    @property
    def x_limit_mm(self):
        return max(0.0, 0.5 * self.cfg.screen_width_mm - self.cfg.margin_mm)

    def set_behaviour(self, name: str, manual: bool = True) -> None:
        """Switch behaviour now (live). ``'auto'`` hands the choice to the config rules.

        Raises
        ------
        BehaviourError
            For an unknown name, or ``playback`` without a readable session.
        """
        if name == "auto":
            self.rules = True
            return
        if name not in BEHAVIOURS:
            raise BehaviourError(f"unknown behaviour {name!r} (known: {', '.join(BEHAVIOURS)}, auto)")
        if name == "playback" and self._playback is None:
            if not self.cfg.playback_session:
                raise BehaviourError("behaviour 'playback' needs [animator] playback_session (a session folder)")
            from animator.playback import read_stimulus

            self._playback = read_stimulus(self.cfg.playback_session, n_bends=self.n_bones - 1)
        if name == "playback" and self.behaviour != "playback":
            self._playback_t0 = None
        if manual:
            self.rules = False
        self.behaviour = name

    # ---------------------------------------------------------------- input

    def on_pose(self, pose, t_ns: int) -> None:
        """Take the live fish's pose (camera pixels, x right, y down) at ``t_ns`` (monotonic ns).

        Poses not found or below ``min_confidence`` are ignored: the live fish keeps its last smoothed
        position and the virtual fish carries on.
        """
        if not pose.found or pose.head is None or pose.confidence < self.cfg.min_confidence:
            return
        x, dist = self.calibration.px_to_glass(pose.head)
        if not (math.isfinite(x) and math.isfinite(dist)):
            return
        self.live.update(float(x), float(dist), int(t_ns))

    # ---------------------------------------------------------------- behaviours

    def _apply_rules(self, t_ns):
        if not self.rules:
            return
        if self.live.lost(t_ns, self.cfg.lost_after_s):
            name = self.cfg.lost_behaviour
        elif self.live.distance_mm <= self.cfg.near_mm:
            name = self.cfg.near_behaviour
        else:
            name = self.cfg.far_behaviour
        if name != self.behaviour:
            self.set_behaviour(name, manual=False)  # the config checked that playback has a session

    def _seek(self, x, depth, speed, stop_heading=None):
        """(speed mm/s, heading) toward a target point, slowing within ``arrive_mm``."""
        dx, dz = x - self.x_mm, depth - self.depth_mm
        dist = math.hypot(dx, dz)
        if dist < 0.05 * self.cfg.arrive_mm:
            return 0.0, self.heading if stop_heading is None else stop_heading
        return speed * min(1.0, dist / self.cfg.arrive_mm), math.atan2(dz, dx)

    def _target(self, t_ns):
        """(target speed mm/s, target heading rad, amplitude gain) of the current behaviour."""
        c, bl = self.cfg, self.length_mm
        lim = self.x_limit_mm
        live_x = float(_clamp(self.live.x_mm, -lim, lim))
        vmax = c.max_speed_bl_s * bl
        b = self.behaviour
        if b in ("hover", "static"):
            return 0.0, self.heading, 1.0
        if b == "cruise":
            if self.x_mm >= lim - c.arrive_mm and self._cruise_dir > 0:
                self._cruise_dir = -1.0
            elif self.x_mm <= -lim + c.arrive_mm and self._cruise_dir < 0:
                self._cruise_dir = 1.0
            depth = float(_clamp(c.cruise_depth_mm, c.min_depth_mm, c.max_depth_mm))
            dz = depth - self.depth_mm
            return c.cruise_speed_bl_s * bl, math.atan2(_clamp(dz, -c.arrive_mm, c.arrive_mm), self._cruise_dir * 3 * c.arrive_mm), 1.0
        if b == "approach":
            s, h = self._seek(live_x, c.min_depth_mm, vmax, stop_heading=-0.5 * math.pi)
            return s, h, 1.0
        if b == "follow":
            depth = float(_clamp(c.cruise_depth_mm, c.min_depth_mm, c.max_depth_mm))
            facing = 0.0 if self.live.vx_mm_s >= 0 else math.pi
            s, h = self._seek(live_x, depth, vmax, stop_heading=facing if abs(self.live.vx_mm_s) > 1.0 else None)
            return s, h, 1.0
        if b == "court":
            far = abs(self.x_mm - live_x) > c.court_span_mm + c.arrive_mm or self.depth_mm > c.min_depth_mm + c.arrive_mm
            if far:
                s, h = self._seek(live_x, c.min_depth_mm, vmax)
                return s, h, 1.0
            if self.x_mm >= live_x + c.court_span_mm and self._court_dir > 0:
                self._court_dir = -1.0
            elif self.x_mm <= live_x - c.court_span_mm and self._court_dir < 0:
                self._court_dir = 1.0
            dz = c.min_depth_mm - self.depth_mm
            h = math.atan2(_clamp(dz, -c.arrive_mm, c.arrive_mm), self._court_dir * 3 * c.arrive_mm)
            return c.cruise_speed_bl_s * bl, h, c.court_amplitude
        if b == "avoid":
            d = c.avoid_distance_mm
            left, right = live_x - d, live_x + d
            candidates = [x for x in (left, right) if -lim <= x <= lim]
            if candidates:
                x = min(candidates, key=lambda v: abs(v - self.x_mm))
            else:
                x = -lim if live_x > 0 else lim
            s, h = self._seek(x, c.max_depth_mm, vmax)
            return s, h, 1.0
        raise AssertionError(f"unhandled behaviour {b!r}")

    def _step(self, dt, target_speed, target_heading):
        c, bl = self.cfg, self.length_mm
        err = wrap_angle(target_heading - self.heading)
        if abs(err) > 0.75 * math.pi:
            # a U-turn: turn through the open water (away from the glass when near it, toward it when
            # deep), not against the depth limits
            prefer = 1.0 if self.depth_mm < 0.5 * (c.min_depth_mm + c.max_depth_mm) else -1.0
            if math.sin(self.heading + 0.5 * err) * prefer < 0:
                err -= math.copysign(2.0 * math.pi, err)
        rate = float(_clamp(err / HEADING_TAU_S, -c.max_turn_rate_rad_s, c.max_turn_rate_rad_s))
        if abs(rate * dt) > abs(err):
            rate = err / dt
        self.heading = wrap_angle(self.heading + rate * dt)
        self.turn_rate = rate
        # turn before going: no speed while facing away from the target (no orbiting a near target)
        target_speed = float(_clamp(target_speed * max(0.0, math.cos(err)), 0.0, c.max_speed_bl_s * bl))
        dv = float(_clamp(target_speed - self.speed_mm_s, -c.max_accel_bl_s2 * bl * dt, c.max_accel_bl_s2 * bl * dt))
        self.speed_mm_s += dv
        self.x_mm += self.speed_mm_s * math.cos(self.heading) * dt
        self.depth_mm += self.speed_mm_s * math.sin(self.heading) * dt
        lim = self.x_limit_mm
        self.x_mm = float(_clamp(self.x_mm, -lim, lim))
        self.depth_mm = float(_clamp(self.depth_mm, c.min_depth_mm, c.max_depth_mm))

    def _advance(self, t_ns):
        if self._t_ns is None:
            self._t_ns = int(t_ns)
            return
        dt = (int(t_ns) - self._t_ns) * 1e-9
        if dt <= 0:
            return
        dt = min(dt, MAX_GAP_S)
        steps = max(1, int(math.ceil(dt / MAX_STEP_S)))
        h = dt / steps
        for _ in range(steps):
            speed, heading, _ = self._target(t_ns)
            self._step(h, speed, heading)
        self._t_ns = int(t_ns)

    # ---------------------------------------------------------------- output

    def stimulus(self, t_ns: int) -> dict:
        """The virtual fish at ``t_ns`` (monotonic ns, the instant it will be shown).

        Returns
        -------
        dict
            ``x_mm, y_mm, depth_mm, heading, bends (list of N-1 floats), behaviour`` in display
            coordinates (ARCHITECTURE.md).
        """
        self._apply_rules(t_ns)
        t_s = int(t_ns) * 1e-9
        if self.behaviour == "playback":
            if self._playback_t0 is None:
                self._playback_t0 = int(t_ns)
            s = self._playback.at((int(t_ns) - self._playback_t0) * 1e-9, loop=self.cfg.playback_loop)
            # keep the live state where the recording is, so a switch away carries on from there
            self.x_mm, self.depth_mm, self.heading = s["x_mm"], s["depth_mm"], s["heading"]
            self.speed_mm_s, self.turn_rate = 0.0, 0.0
            self._t_ns = int(t_ns)
            s["behaviour"] = "playback"
            return s
        self._advance(t_ns)
        _, _, gain = self._target(t_ns)
        x, depth, heading = self.x_mm, self.depth_mm, self.heading
        if self.behaviour == "static":
            self.speed_mm_s = 0.0
            bends = [0.0] * (self.n_bones - 1)
        else:
            b, yaw, recoil = self.generator.pose(t_s, self.speed_mm_s / self.length_mm, self.turn_rate, gain)
            bends = b.tolist()
            # the body yaws and recoils about its course as the fish it was learned from did
            side = recoil * self.length_mm
            x, depth = x - side * math.sin(heading), max(0.0, depth + side * math.cos(heading))
            heading = wrap_angle(heading + yaw)
        return {
            "x_mm": float(x),
            "y_mm": float(self.cfg.swim_y_mm),
            "depth_mm": float(depth),
            "heading": float(heading),
            "bends": bends,
            "behaviour": self.behaviour,
        }
