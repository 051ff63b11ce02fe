"""Where the synthetic fish is and how it moves: body-wave models and a seeded swim path in a tank.

The swim path is a sequence of bouts — straight runs, turns, pauses and one long rest — with wall
avoidance inside the tank rectangle. It is integrated once, in order, from the seed (extended lazily as
later times are asked for), so any instant can be evaluated in any order and always gives the same
state: the live camera skips frames, ``vfish synth`` does not, and both see the same fish.

Coordinates: image pixels, x to the right, y down, (0, 0) the centre of the top-left pixel. Angles in
radians, ``atan2(dy, dx)`` in image coordinates (clockwise as seen from above the tank). Times in
seconds, speeds in px/s, body-wave parameters in body lengths and Hz (never in frames).

Over 400 lines because the swim path's bout logic (runs, turns, pauses, the rest, the walls) is one state
machine that reads best in one place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rig import body
from sim.config import SimConfig

#: integration step of the swim path (s); states in between are interpolated linearly
SWIM_DT = 0.01
#: the reference point's distance behind the snout and ahead of the tail tip (body lengths)
S_AHEAD, S_BEHIND = 0.35, 0.65
#: bout kinds, as stored in :attr:`SwimState.mode`
RUN, TURN, PAUSE, REST = 0, 1, 2, 3
MODE_NAMES = {RUN: "run", TURN: "turn", PAUSE: "pause", REST: "rest"}

# shapes of the default models: P(1) and A(1) are 0.1 body lengths, scaled to SimConfig.amplitude
_STANDING_SHAPE = (0.0, -0.02, 0.0, 0.12)
_TRAVELLING_SHAPE = (0.02, -0.08, 0.16)


def make_wave(sim: SimConfig):
    """The body-wave model a config asks for, with its tail-tip amplitude set to ``sim.amplitude``.

    Parameters
    ----------
    sim : SimConfig
        Uses ``wave``, ``freq_hz``, ``amplitude`` (body lengths at the tail, P(1) or A(1)),
        ``wavelength`` and ``travelling_r``.

    Returns
    -------
    rig.body.StandingWave or rig.body.TravellingWave
        ``lateral(x, t)`` in body lengths, x from the snout (0) to the tail tip (1), t in s.
    """
    if sim.wave == "standing":
        scale = sim.amplitude / np.polynomial.polynomial.polyval(1.0, _STANDING_SHAPE)
        return body.StandingWave(coeffs=tuple(float(c * scale) for c in _STANDING_SHAPE), freq_hz=float(sim.freq_hz))
    if sim.wave == "travelling":
        scale = sim.amplitude / np.polynomial.polynomial.polyval(1.0, _TRAVELLING_SHAPE)
        return body.TravellingWave(
            amp_coeffs=tuple(float(c * scale) for c in _TRAVELLING_SHAPE),
            wavelength=float(sim.wavelength),
            freq_hz=float(sim.freq_hz),
            r=float(sim.travelling_r),
        )
    raise ValueError(f"wave must be 'standing' or 'travelling', got {sim.wave!r}")


def wave_travelling_index(wave, beats: float = 4.0, n_t: int = 256, n_x: int = 41) -> float:
    """Travelling index of a body-wave model, measured with :func:`rig.body.travelling_index`.

    Samples ``wave.lateral`` at ``n_x`` body positions over ``beats`` whole tail beats.

    Returns
    -------
    float
        0 for a standing wave, 1 for a pure travelling wave (0 also for a wave of zero amplitude).
    """
    t = np.arange(int(n_t)) * (float(beats) / wave.freq_hz / int(n_t))
    x = np.linspace(0.0, 1.0, int(n_x))
    y = np.stack([wave.lateral(x, ti) for ti in t])
    if not np.any(np.abs(y) > 1e-12):
        return 0.0
    return body.travelling_index(y)


@dataclass(frozen=True)
class Tank:
    """The tank's inner rectangle in image pixels (x0, y0) top-left to (x1, y1) bottom-right."""

    x0: float
    y0: float
    x1: float
    y1: float

    @classmethod
    def for_frame(cls, width: int, height: int, margin: float) -> "Tank":
        """The tank inset by ``margin`` (a fraction of the frame size) from the frame's edges."""
        mx, my = margin * width, margin * height
        return cls(mx - 0.5, my - 0.5, width - 0.5 - mx, height - 0.5 - my)

    def as_list(self) -> list[float]:
        return [self.x0, self.y0, self.x1, self.y1]


@dataclass(frozen=True)
class SwimState:
    """The fish's state at one instant.

    Attributes
    ----------
    t : float
        Time (s).
    x, y : float
        Reference point of the body (0.35 body lengths behind the snout on the body axis), image px.
    heading : float
        Direction of travel (rad), ``atan2`` in image coordinates, not wrapped.
    speed : float
        Forward speed (px/s).
    activity : float
        Tail-beat amplitude as a fraction of the configured amplitude (0 at rest, 1 swimming).
    bend : float
        C-bend of a turn (body lengths): adds ``-bend * (s - 0.35)**2`` to the lateral displacement.
    mode : int
        Bout kind: RUN, TURN, PAUSE or REST.
    """

    t: float
    x: float
    y: float
    heading: float
    speed: float
    activity: float
    bend: float
    mode: int

    def shifted(self, dx: float, dy: float) -> "SwimState":
        """The same state moved by (dx, dy) pixels."""
        return SwimState(self.t, self.x + dx, self.y + dy, self.heading, self.speed, self.activity, self.bend, self.mode)


def wall_margin(length: float) -> float:
    """How far from the walls (px) a fish ``length`` px long may start: 0.8 body lengths, so that it fits
    whichever way it faces."""
    return 0.8 * float(length)


def check_fits(length: float, tank: Tank) -> None:
    """Raise ValueError when a fish ``length`` px long does not fit ``tank`` (1.6 body lengths each way)."""
    margin = wall_margin(length)
    if tank.x1 - tank.x0 < 2 * margin or tank.y1 - tank.y0 < 2 * margin:
        raise ValueError(
            f"fish_length_px {float(length):g} is too long for a tank of "
            f"{tank.x1 - tank.x0:.0f}x{tank.y1 - tank.y0:.0f} px (needs 1.6 body lengths each way)"
        )


class SwimPath:
    """A seeded swim path: runs, turns, pauses and one long rest, avoiding the tank walls.

    Parameters
    ----------
    sim : SimConfig
        Swimming knobs (``swim_speed``, ``turn_rate_hz``, ``turn_angle_deg``, ``pause_rate_hz``,
        ``pause_s``, ``rest_at_s``, ``rest_s``) and ``fish_length_px``.
    tank : Tank
        Where the fish may swim; its body stays inside.
    seed : int
        Random seed; the same seed gives the same path.

    Notes
    -----
    The path is integrated with step :data:`SWIM_DT` from t = 0, in order, and extended in one-second
    chunks when a later time is asked for, so the state at a time never depends on the order of the
    queries. Memory stays bounded on long runs: only the last :attr:`KEEP_CHUNKS` seconds are kept,
    and an earlier time is recomputed from the seed (slow, but the same state). Times before 0 give
    the state at 0.
    """

    CHUNK_S = 1.0
    STEPS_PER_CHUNK = 100
    KEEP_CHUNKS = 600  # >= 2

    def __init__(self, sim: SimConfig, tank: Tank, seed: int = 1):
        self.sim = sim
        self.tank = tank
        self.length = float(sim.fish_length_px)
        if not self.length > 0:
            raise ValueError("fish_length_px is 0 (auto): resolve it for the frame with sim.config.fish_length_for first")
        #: where the fish may start: this far from the walls (px), so it fits whichever way it faces
        self.margin = wall_margin(self.length)
        check_fits(self.length, tank)
        self.seed = int(seed)
        self.rng = np.random.default_rng([self.seed, 0x5717])
        self.n_turns = 0
        self.n_pauses = 0
        self.n_wall_turns = 0
        #: integration steps at which the hard wall limit had to stop the fish
        self.n_clamped = 0
        self._rest_done = sim.rest_at_s < 0 or sim.rest_s <= 0
        self._chunks: dict[int, np.ndarray] = {}
        self._cur = np.empty((7, self.STEPS_PER_CHUNK))
        self._n = 0
        self._replay: SwimPath | None = None
        # initial state: a run starting somewhere inside, facing anywhere
        x = self.rng.uniform(tank.x0 + self.margin, tank.x1 - self.margin)
        y = self.rng.uniform(tank.y0 + self.margin, tank.y1 - self.margin)
        self._s = dict(t=0.0, x=x, y=y, heading=self.rng.uniform(-math.pi, math.pi), speed=0.5 * self._cruise(),
                       activity=1.0, bend=0.0, omega=0.0, mode=RUN)
        self._start_run()
        self._record()
        self.extend_to(self.CHUNK_S)

    # ---------------------------------------------------------------- bouts
    def _cruise(self) -> float:
        return self.sim.swim_speed * self.length

    def _start_run(self):
        s = self._s
        rate = self.sim.turn_rate_hz + self.sim.pause_rate_hz
        dur = self.rng.exponential(1.0 / rate) if rate > 0 else 1e9
        s.update(mode=RUN, end=s["t"] + float(np.clip(dur, 0.4, 6.0)),
                 v_target=self._cruise() * self.rng.uniform(0.75, 1.25), a_target=1.0, wander=0.0)
        if self.sim.burst_speed > 0 and self.rng.uniform() < self.sim.burst_share:  # drawn only with bursts on
            s.update(v_target=self.sim.burst_speed * self.length, end=s["t"] + float(np.clip(dur, 0.3, 1.0)))

    def _start_turn(self, angle: float, wall: bool = False):
        s = self._s
        dur = 0.18 + 0.25 * abs(angle) / math.pi
        s.update(mode=TURN, turn_t0=s["t"], turn_dur=dur, turn_angle=angle, end=s["t"] + dur,
                 v_target=0.7 * self._cruise(), a_target=1.0, wall_turn=wall)
        if wall:
            self.n_wall_turns += 1
        self.n_turns += 1

    def _start_pause(self, dur: float, mode: int = PAUSE):
        s = self._s
        s.update(mode=mode, end=s["t"] + dur, v_target=0.0, a_target=0.0)
        if mode == PAUSE:
            self.n_pauses += 1

    def _random_turn_angle(self) -> float:
        mean = math.radians(self.sim.turn_angle_deg)
        return float(self.rng.choice([-1.0, 1.0]) * abs(self.rng.normal(mean, 0.3 * mean + 0.05)))

    def _wall_ahead(self) -> bool:
        s = self._s
        look = 0.35 * self.length + 0.5 * s["speed"]  # the snout and where it is in 0.5 s
        px = s["x"] + look * math.cos(s["heading"])
        py = s["y"] + look * math.sin(s["heading"])
        t, m = self.tank, 0.1 * self.length
        return not (t.x0 + m <= px <= t.x1 - m and t.y0 + m <= py <= t.y1 - m)

    def _overshoot(self, x: float, y: float, heading: float):
        """How far (px, per axis) the snout or tail tip of a straight fish at (x, y) is beyond the
        tank shrunk by 0.12 body lengths (0, 0 when inside)."""
        t, m = self.tank, 0.12 * self.length
        c, s = math.cos(heading), math.sin(heading)
        xs = (x + S_AHEAD * self.length * c, x - S_BEHIND * self.length * c)
        ys = (y + S_AHEAD * self.length * s, y - S_BEHIND * self.length * s)
        dx = max(0.0, max(xs) - (t.x1 - m)) - max(0.0, (t.x0 + m) - min(xs))
        dy = max(0.0, max(ys) - (t.y1 - m)) - max(0.0, (t.y0 + m) - min(ys))
        return dx, dy

    def _away_from_walls(self) -> float:
        """A turn angle that points the fish back toward the middle of the tank."""
        s, t = self._s, self.tank
        cx, cy = 0.5 * (t.x0 + t.x1), 0.5 * (t.y0 + t.y1)
        tx = cx + self.rng.uniform(-0.3, 0.3) * (t.x1 - t.x0)
        ty = cy + self.rng.uniform(-0.3, 0.3) * (t.y1 - t.y0)
        return float(body.wrap_angle(math.atan2(ty - s["y"], tx - s["x"]) - s["heading"]))

    def _next_bout(self):
        s = self._s
        sim = self.sim
        if not self._rest_done and s["t"] >= sim.rest_at_s and s["mode"] != REST:
            self._rest_done = True
            self._start_pause(sim.rest_s, REST)
            return
        if s["mode"] == RUN:
            rate = sim.turn_rate_hz + sim.pause_rate_hz
            if rate > 0 and self.rng.uniform() < sim.pause_rate_hz / rate:
                dur = float(np.clip(self.rng.exponential(sim.pause_s), 0.2 * sim.pause_s, 4.0 * sim.pause_s))
                self._start_pause(dur)
            else:
                self._start_turn(self._random_turn_angle())
        elif s["mode"] in (PAUSE, REST):
            if self._wall_ahead():
                self._start_turn(self._away_from_walls(), wall=True)
            elif self.rng.uniform() < 0.5:
                self._start_turn(self._random_turn_angle())
            else:
                self._start_run()
        else:
            self._start_run()

    # ---------------------------------------------------------------- integration
    def _step(self):
        s = self._s
        dt = SWIM_DT
        if (s["mode"] == RUN or (s["mode"] == TURN and not s["wall_turn"])) and self._wall_ahead():
            self._start_turn(self._away_from_walls(), wall=True)
        if s["t"] >= s["end"] - 1e-9 or (not self._rest_done and s["t"] >= self.sim.rest_at_s and s["mode"] == RUN):
            self._next_bout()
        if s["mode"] == TURN:
            tau = min(max((s["t"] - s["turn_t0"]) / s["turn_dur"], 0.0), 1.0)
            omega = s["turn_angle"] * math.pi / (2.0 * s["turn_dur"]) * math.sin(math.pi * tau)
        elif s["mode"] == RUN:
            # a slow random wander of the heading (Ornstein-Uhlenbeck angular velocity)
            s["wander"] += -s["wander"] * dt / 0.5 + 0.5 * math.sqrt(dt) * float(self.rng.normal())
            omega = s["wander"]
        else:
            omega = 0.0
        tau_v = 0.12 if s["v_target"] > s["speed"] else 0.35
        s["speed"] += (s["v_target"] - s["speed"]) * (1.0 - math.exp(-dt / tau_v))
        s["activity"] += (s["a_target"] - s["activity"]) * (1.0 - math.exp(-dt / 0.12))
        bend_target = float(np.clip(0.1 * omega, -0.5, 0.5))
        s["bend"] += (bend_target - s["bend"]) * (1.0 - math.exp(-dt / 0.04))
        s["heading"] += omega * dt
        s["x"] += s["speed"] * math.cos(s["heading"]) * dt
        s["y"] += s["speed"] * math.sin(s["heading"]) * dt
        # hard limit: snout and tail tip stay in the tank even if avoidance came too late
        dx, dy = self._overshoot(s["x"], s["y"], s["heading"])
        if dx or dy:
            self.n_clamped += 1
            s["x"] -= dx
            s["y"] -= dy
        s["t"] += dt

    def _record(self):
        s = self._s
        c, k = divmod(self._n, self.STEPS_PER_CHUNK)
        self._cur[:, k] = (s["x"], s["y"], s["heading"], s["speed"], s["activity"], s["bend"], s["mode"])
        self._n += 1
        if k == self.STEPS_PER_CHUNK - 1:
            self._chunks[c] = self._cur
            self._cur = np.empty((7, self.STEPS_PER_CHUNK))
            while len(self._chunks) > self.KEEP_CHUNKS:
                del self._chunks[min(self._chunks)]

    def extend_to(self, t_s: float):
        """Integrate the path (in whole chunks) until it covers time ``t_s`` (s)."""
        target = math.ceil(max(float(t_s), 0.0) / self.CHUNK_S + 1e-9) * self.CHUNK_S
        n_target = int(round(target / SWIM_DT)) + 1
        while self._n < n_target:
            self._step()
            self._record()

    @property
    def duration(self) -> float:
        """How far the path has been integrated (s)."""
        return (self._n - 1) * SWIM_DT

    def _lookup(self, i0: int, i1: int):
        """Recorded steps i0 .. i1 - 1 (already integrated), or None when some were forgotten."""
        spc = self.STEPS_PER_CHUNK
        c0, c1 = i0 // spc, (i1 - 1) // spc
        parts = []
        for c in range(c0, c1 + 1):
            arr = self._cur if c == self._n // spc else self._chunks.get(c)
            if arr is None:
                return None
            parts.append(arr)
        block = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)
        return block[:, i0 - c0 * spc : i1 - c0 * spc]

    def _steps(self, i0: int, i1: int) -> np.ndarray:
        """Recorded states of integration steps i0 .. i1 - 1, shape (7, i1 - i0)."""
        spc = self.STEPS_PER_CHUNK
        if i1 - i0 > spc:
            return np.concatenate([self._steps(a, min(a + spc, i1)) for a in range(i0, i1, spc)], axis=1)
        if i1 > self._n:
            self.extend_to(i1 * SWIM_DT)
        block = self._lookup(i0, i1)
        if block is None:  # forgotten: replay the path from the seed
            if self._replay is not None:
                block = self._replay._lookup(i0, i1) if i1 <= self._replay._n else None
            if block is None:
                if self._replay is None or self._replay._n > i0:
                    self._replay = type(self)(self.sim, self.tank, self.seed)
                self._replay.extend_to(i1 * SWIM_DT)
                block = self._replay._lookup(i0, i1)
        return block

    def state_at(self, t_s: float) -> SwimState:
        """The state at time ``t_s`` (s), interpolated linearly between integration steps."""
        t = float(t_s)
        if not math.isfinite(t):
            raise ValueError(f"t_s must be finite, got {t_s!r}")
        t = max(t, 0.0)
        u = t / SWIM_DT
        i = int(u)
        w = u - i
        a = self._steps(i, i + 2)
        v = a[:, 0] * (1.0 - w) + a[:, 1] * w
        mode = int(a[6, 0] if w < 0.5 else a[6, 1])
        return SwimState(t, float(v[0]), float(v[1]), float(v[2]), float(v[3]), float(v[4]), float(v[5]), mode)

    def modes(self, t0: float, t1: float) -> np.ndarray:
        """Bout kinds at every integration step in [t0, t1] (for tests and summaries)."""
        i0, i1 = int(max(t0, 0) / SWIM_DT), int(t1 / SWIM_DT) + 1
        return self._steps(i0, i1)[6].astype(int)


class DriftPath:
    """A slowly drifting object (the distractor): a smooth analytic path, evaluated at any time.

    Centre = c0 + sum of three sines per axis, bounded to stay ``radius`` inside the tank.

    Parameters
    ----------
    tank : Tank
    radius : float
        Clearance from the walls (px).
    seed : int
    """

    def __init__(self, tank: Tank, radius: float, seed: int = 1):
        rng = np.random.default_rng([int(seed), 0xD21F])
        self.tank = tank
        hw = max(0.5 * (tank.x1 - tank.x0) - radius, 0.0)
        hh = max(0.5 * (tank.y1 - tank.y0) - radius, 0.0)
        cx, cy = 0.5 * (tank.x0 + tank.x1), 0.5 * (tank.y0 + tank.y1)
        self.c0 = np.array([cx + rng.uniform(-0.4, 0.4) * hw, cy + rng.uniform(-0.4, 0.4) * hh])
        reach = np.array([hw, hh]) * 0.55
        w = rng.uniform(0.5, 1.0, (2, 3))
        self.amp = w / w.sum(axis=1, keepdims=True) * reach[:, None]
        self.freq = rng.uniform(0.005, 0.03, (2, 3))
        self.phase = rng.uniform(0, 2 * math.pi, (2, 3))
        self.angle0 = rng.uniform(-math.pi, math.pi)

    def at(self, t_s: float):
        """Centre (x, y) in image px and orientation (rad) at time ``t_s`` (s)."""
        t = float(t_s)
        c = self.c0 + (self.amp * np.sin(2 * math.pi * self.freq * t + self.phase)).sum(axis=1)
        return float(c[0]), float(c[1]), self.angle0 + 0.3 * math.sin(2 * math.pi * 0.013 * t)
