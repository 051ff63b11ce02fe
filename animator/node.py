"""The animator node: one virtual fish per display, responding to the live fish predicted to the refresh.

Subscribes: ``pose`` (every pose waiting goes into the prediction; the newest is the live fish),
``shown.NAME`` of every display (its next refresh: ``t_next``, ``t_latch``), ``control.behaviour``
(``vfish control behaviour B [--display NAME]``).
Publishes: ``stimulus.NAME``, one per refresh of display NAME, ``[animator] publish_lead_ms`` (0.8, ≤ 1 ms)
before that display's ``t_latch``, for its ``t_next`` (``t_show``), from the newest pose with the live
fish predicted to ``t_next`` (:mod:`animator.prediction`); each carries the ``frame`` and ``t`` chain of
the newest pose plus ``t.received`` (when that pose arrived) and ``t.animated``, and ``live``: the newest
tracked head and the predicted head, heading and speed (image px) it responded to; and
``stats.animator`` (figures ``behaviour.NAME``, ``horizon_ms``).
Config: ``[animator.NAME]`` over ``[animator]`` per display (behaviour, limits, motion file,
prediction), ``[display.NAME]`` (``refresh_hz``), ``[fish]``, ``[rig]``; camera pixels -> tank mm, each
display's glass and visible width from the calibration (``[rig] calibration``, :mod:`rig.calibration`).

While a display has said nothing for :data:`QUIET_S` (not started yet, or stopped), its stimuli go
out at its ``refresh_hz`` so the stream and the session's record go on; its first ``shown.NAME`` puts
it back on its own refreshes.
"""

from __future__ import annotations

import dataclasses
import time

from animator.behaviour import Animator
from animator.calibration import Calibration
from animator.generator import Generator
from animator.prediction import Predictor
from rig import calibration as rig_calibration
from rig.config import ConfigError
from rig.errors import VfishError
from rig.motion import load_motion
from rig.node import NodeRuntime, run_node
from rig.poses import Pose
from rig.wire import now_ns

#: a display silent for this long is paced at its refresh_hz instead (s)
QUIET_S = 0.5
#: poses taken from the socket at one wake-up, oldest first, each into the prediction (more waiting: the
#: oldest are skipped and counted); 16 is 80 ms at 200 fps, past the prediction's window
POSES_PER_WAKE = 16


def build_animator(config, display: str | None = None, calibrated: bool = True) -> Animator:
    """The animator of one display of ``config`` (``[animator.NAME]`` over ``[animator]``: motion file,
    behaviour, limits), with no sockets; ConfigError where it cannot be built (the node then exits 78)."""
    display = display or config.rig.displays[0]
    where = "[animator]" if len(config.rig.displays) == 1 else f"[animator.{display}]"
    cfg, calibration = config.named("animator", display), None
    if calibrated:  # (a config check leaves the calibration to the node's start: it may come later)
        try:
            camera = rig_calibration.for_config(config)
            placement = camera.display(display)
        except VfishError as exc:  # no calibration.toml, or no [display.NAME] in it
            raise ConfigError(str(exc)) from None
        # the screen's width and the glass come from the calibration, as the pixels-to-tank map does
        cfg = dataclasses.replace(cfg, screen_width_mm=placement.width_mm)
        calibration = Calibration.for_display(camera, display)
    try:
        return Animator(cfg, config.fish, calibration=calibration)
    except VfishError as exc:
        raise ConfigError(f"{where} {exc}") from None


def check(config) -> None:
    """Raise ConfigError where the animator cannot work with ``config`` (:func:`build_animator` for each
    display); run by ``vfish config check`` and before a rig starts."""
    for display in config.rig.displays:
        build_animator(config, display, calibrated=False)


class DisplayLink:
    """One display as the animator sees it: its virtual fish and the refresh it publishes for next."""

    def __init__(self, name: str, animator: Animator, refresh_hz: float):
        self.name = name
        self.topic = f"stimulus.{name}"
        self.animator = animator
        self.period_ns = int(round(1e9 / refresh_hz))
        self.t_next = None  # the display's next refresh (ns), from shown.NAME
        self.t_latch = None
        self.heard_ns = None  # when its latest shown.NAME came
        self.done_for = None  # the t_next we published for

    def on_shown(self, header: dict, now: int) -> None:
        if "t_next" in header and "t_latch" in header:
            self.t_next, self.t_latch = int(header["t_next"]), int(header["t_latch"])
            self.heard_ns = now

    def due(self, now: int, lead_ns: int) -> tuple[int, int]:
        """(when to publish, for which refresh) of the next stimulus (ns).

        A refresh the display announced and nothing was published for yet: ``lead_ns`` before its
        latch; where that latch has passed when the announcement comes (a display whose render takes
        about its period latches right after each refresh), the first later refresh whose latch is
        still ahead, at the same lead. Published for it already: the display's refresh after the last
        one published for, on its grid and at its latest lead (its next ``shown.NAME`` normally comes
        first and says better). A silent display: the refresh after the last one published for, at
        its refresh rate, half a period before it.
        """
        heard = self.heard_ns is not None and now - self.heard_ns < QUIET_S * 1e9
        if heard and self.t_next is not None:
            latch_lead = self.t_next - self.t_latch
            target = self.t_next
            if self.done_for is not None and target <= self.done_for:  # a whole number of periods on
                target += -(-(self.done_for + 1 - target) // self.period_ns) * self.period_ns
            while target - latch_lead <= now:  # it latched already (its render fills the period): the refresh after
                target += self.period_ns
            return target - latch_lead - lead_ns, target
        if self.done_for is None:
            return now, now
        t_show = max(self.done_for + self.period_ns, now)
        return t_show - self.period_ns // 2, t_show


class AnimatorNode:
    """Animator node: ``pose`` messages to one ``stimulus.NAME`` message per display refresh."""

    name = "animator"

    def __init__(self, config, stop=None, install_signals=True):
        self.config = config
        animators = {d: build_animator(config, d) for d in config.rig.displays}  # before any socket is opened
        self.runtime = NodeRuntime(self.name, config, stop=stop, install_signals=install_signals)
        try:
            self.shown = self.runtime.subscribe([f"display.{d}" for d in config.rig.displays], ["shown."],
                                                hwm=4 * len(config.rig.displays))
        except BaseException:
            self.runtime.close()
            raise
        self.links = {d: DisplayLink(d, a, config.named("display", d).refresh_hz) for d, a in animators.items()}
        base = config.animator
        self.predict = bool(base.predict)
        self.predictor = Predictor(base.predict_window_s, base.predict_degree, base.predict_max_s, min_confidence=base.min_confidence)
        self.lead_ns = int(round(base.publish_lead_ms * 1e6))
        self.runtime.control_handlers["behaviour"] = self.switch_behaviour
        self.runtime.control_handlers["show"] = self.show
        self._header = None  # the newest pose message's header, its Pose (made when a stimulus needs it),
        self._pose = None  # its frame, t chain and when it came
        self._frame = -1
        self._t: dict = {}
        self._received = 0
        for d, link in self.links.items():
            self.runtime.figures[f"behaviour.{d}"] = link.animator.behaviour

    def switch_behaviour(self, name: str, display: str | None = None) -> str:
        """``vfish control behaviour NAME [--display D]``: every display's fish, or display D's; says which."""
        if display is not None and display not in self.links:
            raise ValueError(f"no display {display!r} (displays: {', '.join(self.links)})")
        names = [display] if display is not None else list(self.links)
        for d in names:
            self.links[d].animator.set_behaviour(name)
            self.runtime.figures[f"behaviour.{d}"] = self.links[d].animator.behaviour
        return f"{name} on {', '.join(names)}"

    def show(self, display: str, stimulus: str, kind: str, behaviour: str = "", session: str = "", motion: str = "",
             phase: str = "") -> str:
        """``control.show`` (the trials node): display D shows stimulus S, a behaviour, a playback of a
        session, a still fish or nothing (``blank``), with its own beat (``motion``, a motion file) where
        it has one; its stimuli carry the name (``stimulus``). What it shows is the answer."""
        link = self.links.get(display)
        if link is None:
            raise ValueError(f"no display {display!r} (displays: {', '.join(self.links)})")
        if motion:  # the stimulus's own beat (a vfish learn motion file)
            link.animator.motion = load_motion(motion)
            link.animator.generator = Generator(link.animator.motion, self.config.fish.fractions, link.animator.cfg)
        if kind == "playback":
            link.animator.cfg = dataclasses.replace(link.animator.cfg, playback_session=session)
            link.animator._playback = None
        if kind != "blank":
            link.animator.set_behaviour(behaviour)
        link.blank, link.stimulus = kind == "blank", stimulus
        self.runtime.figures[f"behaviour.{display}"] = "blank" if link.blank else link.animator.behaviour
        return f"display {display} shows {stimulus}" + ("" if link.blank else f" ({link.animator.behaviour})")

    # -- input

    def on_pose(self, msg, received: int | None = None) -> None:
        """Take one pose message (arrived at ``received``, ns; default now) into the prediction; it becomes
        the newest pose. Its Pose is made only when a stimulus uses it (:attr:`pose`)."""
        received = now_ns() if received is None else received
        h = msg.header
        self._header, self._pose, self._frame, self._t, self._received = h, None, msg.frame, msg.t, received
        found = bool(h.get("found"))
        if found and h.get("head") is not None:
            self.predictor.add(msg.t.get("exposure", received), h["head"], h["heading"], h["confidence"])
        elif not found:
            self.predictor.reset()
        if not self.predict:
            pose = self.pose
            for link in self.links.values():
                link.animator.on_pose(pose, received)
        self.runtime.counts["processed"] += 1
        if "tracked" in msg.t:
            self.runtime.latency.add((received - msg.t["tracked"]) / 1e6)

    @property
    def pose(self) -> Pose | None:
        """The newest pose (rig.poses.Pose), or None before the first."""
        if self._pose is None and self._header is not None:
            self._pose = Pose.from_fields(self._header)
        return self._pose

    def receive_poses(self, timeout_ms: int) -> int:
        """Wait up to ``timeout_ms`` for poses; take every one waiting (up to :data:`POSES_PER_WAKE`, oldest
        first) into the prediction. Returns how many came."""
        msgs = self.runtime.input.receive_latest(timeout_ms, limit=POSES_PER_WAKE)
        if not msgs:
            return 0
        received = now_ns()
        self.runtime.counts["received"] += len(msgs)
        self.runtime.epoch = msgs[-1].epoch
        for msg in msgs:
            self.on_pose(msg, received)
        return len(msgs)

    def read_shown(self) -> None:
        now = now_ns()
        for msg in self.shown.receive_latest(0, limit=4 * len(self.links)):
            link = self.links.get(msg.topic.partition(".")[2])
            if link is not None:
                link.on_shown(msg.header, now)

    # -- output

    def live_at(self, t_show: int) -> tuple[Pose | None, dict | None]:
        """The live fish predicted to ``t_show`` (a Pose for the behaviours) and the ``live`` field."""
        h = self._header
        if h is None or not h.get("found") or h.get("head") is None:
            return None, None
        live = {"head": [float(v) for v in h["head"]]}
        if not self.predict:
            return None, live
        p = self.predictor.predict(t_show)
        if not p:
            return None, live
        pose = self.pose
        live.update(predicted=[float(v) for v in p.head], heading=float(p.heading), speed_px_s=float(p.speed_px_s),
                    horizon_ms=round(p.horizon_s * 1e3, 3))
        self.runtime.figures["horizon_ms"] = live["horizon_ms"]
        return dataclasses.replace(pose, head=p.head, heading=p.heading), live

    def publish_stimulus(self, link: DisplayLink, t_show: int) -> None:
        predicted, live = self.live_at(t_show)
        if predicted is not None:
            link.animator.on_pose(predicted, t_show)
        fields = link.animator.stimulus(t_show)
        if getattr(link, "stimulus", None) is not None:  # set by control.show
            fields["stimulus"] = link.stimulus
            if link.blank:
                fields.update(blank=True, behaviour="blank")
        t = {**self._t, "received": self._received, "animated": now_ns()} if self._header is not None else {"animated": now_ns()}
        # well-formed by construction (floats, a list of floats, names): the display's decode checks it
        self.runtime.publish(link.topic, {**fields, "t_show": int(t_show), "live": live}, frame=self._frame, t=t, check=False)
        link.done_for = t_show
        self.runtime.figures[f"behaviour.{link.name}"] = fields["behaviour"]

    def step(self) -> None:
        """Wait for poses until the next display is due (at most 50 ms), then publish what is due.

        A pose that comes while nothing is due within 2 ms ends the step: the next one reads the
        displays' announcements again before it waits."""
        self.read_shown()
        now = now_ns()
        first = min(link.due(now, self.lead_ns)[0] for link in self.links.values())
        wait_ms = max(0, min(50, (first - now) // 1_000_000 - 1))  # wake a millisecond early: a busy machine oversleeps
        if self.receive_poses(int(wait_ms)) and first - now_ns() >= 2_000_000:
            return
        self.read_shown()
        now = now_ns()
        due = {d: link.due(now, self.lead_ns) for d, link in self.links.items()}
        first = min(at for at, _ in due.values())
        if 0 < first - now < 2_000_000:  # the last millisecond or two: slept, not waited on a socket timeout
            time.sleep((first - now) / 1e9)
        if first <= now_ns():  # a stimulus is due: it answers the newest pose, one that came in the sleep too
            self.receive_poses(0)
        now = now_ns()
        for d, (at, t_show) in due.items():
            if at <= now:
                self.publish_stimulus(self.links[d], t_show)

    def run(self) -> None:
        self.runtime.serve(self.step)

    def close(self) -> None:
        self.runtime.close()


def main(argv=None) -> int:
    return run_node(AnimatorNode, argv)
