"""The trials node: carries out one trial of a protocol and scores it live.

Subscribes: ``pose`` (every one it can: the trial's clock and samples), ``stimulus.*`` (when a switch
reached a display's stimulus stream), ``control.*``.
Publishes: ``control.show`` (what display NAME shows now, by stimulus name; target: the display) on
``[rig] trials_endpoint``, which every node's control subscriber also reads, and ``stats.trials``.
Config: ``[trials]`` (protocol, trial, seconds, out_dir), ``[rig] calibration``, ``[fish] length_mm``
(the default zones), ``[capture] fps`` (the camera period).

The trial runs on the camera's clock (:mod:`trials.run`); at its end the node writes the trial's files
into the session folder and exits with status 0, which ends the run.
"""

from __future__ import annotations

import uuid
from pathlib import Path

from rig import calibration as cal
from rig import wire
from rig.config import ConfigError
from rig.node import NodeRuntime, run_node
from trials.protocol import ProtocolError, load_protocol
from trials.run import TrialRun

#: poses the node takes in one go (it scores every one; this only bounds one loop's work)
DRAIN = 10000


def build_trial(config) -> TrialRun:
    """The trial of ``config`` with no sockets; a ConfigError naming the file where it cannot be built."""
    tc = config.trials
    if not tc.protocol:
        raise ConfigError("[trials] protocol: no protocol file given (vfish trial PROTOCOL sets it)")
    try:
        protocol = load_protocol(tc.protocol)
        calibration = cal.for_config(config)
        for name in protocol.displays:
            calibration.display(name)
        return TrialRun(protocol, tc.trial, tc.seconds, calibration, config.fish.length_mm, 1.0 / config.capture.fps,
                        tc.start_after_s)
    except (ProtocolError, cal.CalibrationError) as exc:
        raise ConfigError(str(exc)) from None


def check(config) -> None:
    """What the trials node cannot work with (run by ``vfish config check`` and before a rig starts)."""
    if config.trials.protocol:
        build_trial(config)


class TrialsNode:
    """Trials node: runs one trial, switching the displays at the set times, and scores it."""

    name = "trials"

    def __init__(self, config, stop=None, install_signals=True):
        self.config = config
        self.trial = build_trial(config)  # before any socket is opened
        self.out_dir = Path(config.trials.out_dir or Path(config.source).parent)
        self.runtime = NodeRuntime(self.name, config, stop=stop, install_signals=install_signals)
        rig = config.rig
        # every pose, in order (not the newest only, as the live path takes them): the trial scores each
        self.poses = wire.Collector([rig.endpoint("tracker")], ["pose"], allow_remote=rig.allow_remote)
        self.stimuli = wire.Collector([rig.endpoint("animator")], ["stimulus."], allow_remote=rig.allow_remote)
        self.last_frame = -1
        self.done = False
        self.runtime.figures.update(trial=self.trial.trial, phase="", t_s=0.0)

    def send_phase(self, phase, t_s: float) -> None:
        """Tell every display what it shows in ``phase`` (``control.show``, target the display)."""
        for display, name in phase.show.items():
            args = {"display": display, "phase": phase.name, **self.trial.protocol.stimulus(name).command()}
            self.runtime.publisher.publish("control.show", {"command": "show", "target": display, "id": uuid.uuid4().hex[:12],
                                                            "args": args}, frame=self.last_frame, t={"sent": wire.now_ns()})
            self.trial.sent(phase, display, name, self.last_frame, t_s)
            self.runtime.log.info("phase %s: display %s shows %s (camera frame %d)", phase.name, display, name, self.last_frame)
        self.runtime.figures["phase"] = phase.name

    def on_pose(self, msg) -> None:
        exposure = msg.t.get("exposure", msg.t.get("captured"))
        if exposure is None or self.done:
            return
        t_s = self.trial.clock(msg.frame, exposure, msg.epoch)
        self.last_frame = msg.frame
        if self.trial.finished(t_s):
            self.finish()
            return
        if t_s < 0:  # before the trial's start
            return
        for phase in self.trial.due(t_s):
            self.send_phase(phase, t_s)
        head = msg.header.get("head") if msg.header.get("found") else None
        self.trial.add_pose(msg.frame, t_s, head)
        self.runtime.counts["processed"] += 1
        self.runtime.figures["t_s"] = round(t_s, 3)

    def on_stimulus(self, msg) -> None:
        display = msg.topic.partition(".")[2] or "main"
        h = msg.header
        name = h.get("stimulus")
        exposure = msg.t.get("exposure")
        t_s = None if exposure is None or self.trial.t0_ns is None else (exposure - self.trial.t0_ns) / 1e9
        if name is not None:
            self.trial.shown(display, name, msg.frame, t_s)

    def step(self) -> None:
        for msg in self.poses.receive_waiting(timeout_ms=20, limit=DRAIN):
            self.runtime.counts["received"] += 1
            self.on_pose(msg)
        for msg in self.stimuli.receive_waiting(timeout_ms=0):
            self.on_stimulus(msg)

    def finish(self) -> None:
        """Write the trial's files and stop the node (its exit with status 0 ends the run)."""
        self.done = True
        summary = self.trial.write(self.out_dir)
        for p in summary["phases"]:
            pi = p["preference_index"]
            self.runtime.log.info("phase %s: preference index %s, untracked %.2f s", p["phase"], "-" if pi is None else f"{pi:+.3f}",
                                  p["untracked_s"])
        self.runtime.log.info("trial %d done: %s", self.trial.trial, self.out_dir / "trials.csv")
        self.runtime.stop.set()

    def run(self) -> None:
        self.runtime.serve(self.step)

    def close(self) -> None:
        if not self.done and self.trial.t0_ns is not None:  # stopped early: keep what was scored
            self.runtime.log.warning("trial stopped at %.1f s of %.1f s: writing what it has", self.runtime.figures["t_s"],
                                     self.trial.duration_s)
            self.done = True
            self.trial.write(self.out_dir)
        self.poses.close()
        self.stimuli.close()
        self.runtime.close()


def main(argv=None) -> int:
    return run_node(TrialsNode, argv)
