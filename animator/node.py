"""The animator node: decides how the virtual fish responds to the live one.

Subscribes: ``pose`` (newest only), ``control.behaviour`` (``vfish control behaviour NAME``).
Publishes: ``stimulus`` at the display's refresh rate and at once on each new pose, each stamped for the
instant it will be shown (``t_show``) and carrying the ``frame`` and ``t`` chain of the newest pose it
used plus ``t.animated``; and ``stats.animator``.
Config: ``[animator]`` (behaviour, limits, calibration, motion file), ``[fish]``, ``[display]``
(``refresh_hz``), ``[rig]``.
"""

from __future__ import annotations

import time

from animator.behaviour import Animator
from rig.config import ConfigError
from rig.errors import VfishError
from rig.node import NodeRuntime, run_node
from rig.poses import Pose
from rig.wire import now_ns


def build_animator(config) -> Animator:
    """The animator of ``config`` (its motion file, behaviour and limits), with no sockets; ConfigError
    where it cannot be built (the node then exits 78 and is not restarted)."""
    try:
        return Animator(config.animator, config.fish)
    except VfishError as exc:
        raise ConfigError(f"[animator] {exc}") from None


def check(config) -> None:
    """Raise ConfigError where the animator cannot work with ``config`` (:func:`build_animator`); run by
    ``vfish config check`` and before a rig starts."""
    build_animator(config)


class AnimatorNode:
    """Animator node: ``pose`` messages to ``stimulus`` messages."""

    name = "animator"

    def __init__(self, config, stop=None, install_signals=True):
        self.config = config
        animator = build_animator(config)  # before any socket is opened
        self.runtime = NodeRuntime(self.name, config, stop=stop, install_signals=install_signals)
        self.animator = animator
        self.period_ns = int(round(1e9 / config.display.refresh_hz))
        self.runtime.control_handlers["behaviour"] = self.switch_behaviour
        self._next_ns = None
        self._frame = -1
        self._t: dict = {}
        self._animate_ms = []

    def switch_behaviour(self, name: str) -> None:
        self.animator.set_behaviour(name)
        self.runtime.figures["behaviour"] = self.animator.behaviour

    def publish_stimulus(self, t_show_ns: int) -> None:
        t0 = time.perf_counter()
        fields = self.animator.stimulus(t_show_ns)
        t = {**self._t, "animated": now_ns()}
        self.runtime.publish("stimulus", {**fields, "t_show": int(t_show_ns)}, frame=self._frame, t=t)
        self.runtime.figures["behaviour"] = fields["behaviour"]
        self.runtime.figures["animate_ms_last"] = round((time.perf_counter() - t0) * 1e3, 4)

    def step(self) -> None:
        now = now_ns()
        if self._next_ns is None:
            self._next_ns = now + self.period_ns
        wait_ms = max(0, min(50, (self._next_ns - now) // 1_000_000))
        msg = self.runtime.receive(timeout_ms=int(wait_ms))
        now = now_ns()
        if msg is not None:
            self.animator.on_pose(Pose.from_fields(msg.header), now)
            self._frame, self._t = msg.frame, msg.t
            self.publish_stimulus(self._next_ns)
            self.runtime.counts["processed"] += 1
            if "tracked" in msg.t:
                self.runtime.latency.add((now_ns() - msg.t["tracked"]) / 1e6)
        if now >= self._next_ns:
            # the display's next refresh: a stimulus for it, from the newest pose we have
            self._next_ns += self.period_ns * max(1, (now - self._next_ns) // self.period_ns + 1)
            self.publish_stimulus(self._next_ns)

    def run(self) -> None:
        self.runtime.serve(self.step)

    def close(self) -> None:
        self.runtime.close()


def main(argv=None) -> int:
    return run_node(AnimatorNode, argv)
