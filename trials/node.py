"""The trials node: carries out trials of a protocol and scores them live.

Subscribes: ``pose`` (every one it can: the trial's clock and samples), ``stimulus.*`` (when a switch
reached a display's stimulus stream), ``shown.*`` and ``answer.look`` of each display (when a look took
effect), ``control.*`` (``vfish control trial start PROTOCOL | stop``).
Publishes: ``control.show`` (target the animator: what display NAME shows now, by stimulus name) and,
where the protocol has looks, ``control.look`` (target ``display.NAME``: the stimulus's look; at the
trial's start, every look of the protocol to load) on ``[rig] trials_endpoint``, which every node's
control subscriber also reads; ``answer.trial``; ``stats.trials``.
Config: ``[trials]`` (protocol, trial, seconds, start_after_s, out_dir), ``[rig] calibration``,
``[fish] length_mm`` (the default zones), ``[capture] fps`` (the camera period).

With ``[trials] protocol`` (``vfish trial``) the node runs that trial on the camera's clock
(:mod:`trials.run`), writes its files into the session folder and exits with status 0, which ends the
run. Without one it waits for ``vfish control trial start PROTOCOL``; such a trial starts at the next
pose, writes into ``trials/<protocol>_trial<K>_<n>/`` of the session folder, and the node waits again.
"""

from __future__ import annotations

import shutil
import time
import uuid
from pathlib import Path

import numpy as np

from rig import calibration as cal
from rig import wire
from rig.config import ConfigError
from rig.node import NodeRuntime, run_node
from trials.protocol import ProtocolError, load_protocol
from trials.run import TrialRun

#: poses the node takes in one go (it scores every one; this only bounds one loop's work)
DRAIN = 10000


def make_trial(config, protocol_path, trial: int, seconds: float, start_s: float) -> TrialRun:
    """A trial of ``protocol_path`` with no sockets; a ConfigError naming the file where it cannot be built."""
    try:
        protocol = load_protocol(protocol_path)
        calibration = cal.for_config(config)
        for name in protocol.displays:
            calibration.display(name)
        return TrialRun(protocol, trial, seconds, calibration, config.fish.length_mm, 1.0 / config.capture.fps, start_s)
    except (ProtocolError, cal.CalibrationError) as exc:
        raise ConfigError(str(exc)) from None


def build_trial(config) -> TrialRun | None:
    """The trial ``[trials]`` names (None without a protocol: the node waits for one)."""
    tc = config.trials
    return make_trial(config, tc.protocol, tc.trial, tc.seconds, tc.start_after_s) if tc.protocol else None


#: the figures of a running trial in ``stats.trials``, for the console's page (:func:`live_figures`)
LIVE_FIGURES = ("time_left_s", "phase_time_left_s", "time_in_zone_s", "preference_index", "zones")


def live_figures(run: TrialRun, t_s: float) -> dict:
    """A running trial as the console shows it: time left in the trial and in its phase (s), each zone's
    time so far in the phase (s) and its preference index (scored as trials.csv scores them), and the
    zones as camera-pixel polygons (``{"name": {"px": [[x, y], ...]}}``, the tank outside the others left out).
    Its cost does not grow with the trial's length (the phase is scored as its frames come)."""
    if run.current < 0 or run.t0_ns is None:
        return {}
    phase = run.phases[run.current]
    rows = run.phase_rows(run.current)
    zones = {z.name: {"px": run.calibration.mm_to_px(np.asarray(z.points, float)).round(1).tolist()} for z in run.zones if not z.rest}
    return {"time_left_s": round(max(0.0, run.duration_s - t_s), 1), "phase_time_left_s": round(max(0.0, phase.t1 - t_s), 1),
            "time_in_zone_s": {r["zone"]: round(r["time_in_zone_s"] or 0.0, 2) for r in rows},
            "preference_index": rows[0]["preference_index"] if rows else None, "zones": zones}


def check(config) -> None:
    """What the trials node cannot work with (run by ``vfish config check`` and before a rig starts)."""
    build_trial(config)


class TrialsNode:
    """Trials node: runs a trial, switching the displays at the set times, and scores it."""

    name = "trials"

    def __init__(self, config, stop=None, install_signals=True):
        self.config = config
        self.trial = build_trial(config)  # before any socket is opened
        self.one_trial = self.trial is not None  # vfish trial: the run ends with the trial
        self.session_dir = Path(config.trials.out_dir or Path(config.source).parent)
        self.out_dir = self.session_dir
        if self.trial is not None:  # its samples go to the session as they come
            self.trial.samples_path = self.out_dir / "trial_samples.csv"
        self.runtime = NodeRuntime(self.name, config, stop=stop, install_signals=install_signals)
        rig = config.rig
        # every pose, in order (not the newest only, as the live path takes them): the trial scores each
        self.poses = wire.Collector([rig.endpoint("tracker")], ["pose"], allow_remote=rig.allow_remote)
        self.stimuli = wire.Collector([rig.endpoint("animator")], ["stimulus.", "answer.show"], allow_remote=rig.allow_remote)
        # the displays' refreshes (the look each drew) and their answers to control.look
        self.displays = wire.Collector([rig.endpoint(f"display.{d}") for d in rig.displays], ["shown.", "answer.look"],
                                       allow_remote=rig.allow_remote)
        self._looks_loaded = False  # the trial's looks were sent to the displays to load
        self._asked: dict = {}  # command id -> the switch it carries (for the animator's answer)
        self.runtime.control_handlers["trial"] = self.command
        self.last_frame = -1
        self.started = 0  # trials started by command
        self._start_next = False  # a commanded trial starts at the next pose
        self._live_at = 0.0  # when the live figures were last scored
        self.runtime.figures.update(trial=self.trial.trial if self.trial else 0, phase="", t_s=0.0)

    # -- commands ------------------------------------------------------------------------------
    def command(self, action: str, protocol: str = "", trial: int = 1, seconds: float = 0.0) -> str:
        """``vfish control trial start PROTOCOL | stop``: what was done, for the answer."""
        if action == "stop":
            if self.trial is None:
                raise ValueError("no trial is running")
            k, out = self.trial.trial, self.out_dir
            self.finish(early=True)
            return f"trial {k} stopped; its files are in {out}"
        if action != "start":
            raise ValueError(f"action: expected start or stop, got {action!r}")
        if self.trial is not None:
            raise ValueError(f"trial {self.trial.trial} of {self.trial.protocol.name} is running: stop it first")
        run = make_trial(self.config, protocol, int(trial), float(seconds), 0.0)
        self.started += 1
        self.out_dir = self.session_dir / "trials" / f"{Path(protocol).stem}_trial{run.trial}_{self.started}"
        self.out_dir.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(protocol, self.out_dir / "protocol.toml")
        run.samples_path = self.out_dir / "trial_samples.csv"
        self.trial, self._start_next = run, True
        self.runtime.figures.update(trial=run.trial, phase="")
        self.load_looks()
        return f"trial {run.trial} of {run.protocol.name} starts at the next camera frame ({run.duration_s:g} s); files in {self.out_dir}"

    # -- the trial -------------------------------------------------------------------------------
    def send(self, command: str, target: str, args: dict) -> str:
        """Publish ``control.COMMAND`` for ``target``; its id (the answer names it)."""
        ident = uuid.uuid4().hex[:12]
        self.runtime.publisher.publish(f"control.{command}", {"command": command, "target": target, "id": ident, "args": args},
                                       frame=self.last_frame, t={"sent": wire.now_ns()})
        return ident

    def load_looks(self) -> None:
        """Have every display load the protocol's looks now, at the trial's start, so that no switch
        later waits for an image to load (``control.look`` without a look to show)."""
        self._looks_loaded = True
        protocol = self.trial.protocol
        if not protocol.looks:
            return
        for display in protocol.displays:
            ident = self.send("look", f"display.{display}", {"looks": protocol.look_specs()})
            self._asked[ident] = {"load": display}
        self.runtime.log.info("looks %s sent to displays %s to load", ", ".join(protocol.looks), ", ".join(protocol.displays))

    def send_phase(self, phase, t_s: float) -> None:
        """Tell the animator what each display shows in ``phase`` (``control.show``), and each display
        the look of its stimulus (``control.look``, where the protocol has looks)."""
        protocol = self.trial.protocol
        for display, name in phase.show.items():
            ident = self.send("show", "animator", {"display": display, "phase": phase.name, **protocol.stimulus(name).command()})
            look = protocol.look_command(name)
            record = self.trial.sent(phase, display, name, self.last_frame, t_s, None if look is None else look["look"])
            self._asked[ident] = record
            if look is not None:
                self._asked[self.send("look", f"display.{display}", {**look, "phase": phase.name, "stimulus": name})] = record
            self.runtime.log.info("phase %s: display %s shows %s%s (camera frame %d)", phase.name, display, name,
                                  "" if look is None else f", look {look['look'] or 'its own'}", self.last_frame)
        self.runtime.figures["phase"] = phase.name

    def on_pose(self, msg) -> None:
        self.last_frame = msg.frame
        exposure = msg.t.get("exposure", msg.t.get("captured"))
        if exposure is None or self.trial is None:
            return
        if not self._looks_loaded:  # vfish trial: the rig is up, the displays listen
            self.load_looks()
        if self._start_next:  # a commanded trial: its clock starts here
            self.trial.t0_ns, self.trial.epoch, self._start_next = int(exposure), msg.epoch, False
            self.trial.frame0_ns = int(exposure - round(msg.frame * self.trial.period_s * 1e9))
        t_s = self.trial.clock(msg.frame, exposure, msg.epoch, bool(msg.header.get("found")))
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

    def on_answer(self, msg) -> None:
        """The animator's answer to a switch, or a display's to a look: kept with it; a refusal is logged
        (the display did not switch)."""
        record = self._asked.pop(msg.header.get("id"), None)
        if record is None:
            return
        h = msg.header
        verdict = "accepted" if h["accepted"] else f"refused: {h['reason']}"
        if not h["accepted"]:
            self.runtime.counts["errors"] += 1
        if "load" in record:  # the looks loaded at the trial's start
            if not h["accepted"]:
                self.runtime.log.warning("display %s did not load the protocol's looks: %s", record["load"], h["reason"])
            return
        if h.get("command") == "look":
            record["look_answer"] = verdict
            if not h["accepted"]:
                self.runtime.log.warning("phase %s: display %s did not switch to look %s: %s", record["phase"], record["display"],
                                         record["look"] or "its own", h["reason"])
            return
        record["answer"] = verdict
        if not h["accepted"]:
            self.runtime.log.warning("phase %s: display %s did not switch to %s: %s", record["phase"], record["display"],
                                     record["stimulus"], h["reason"])

    def on_display(self, msg) -> None:
        """A display's refresh (``shown.NAME``: the look it drew) or its answer to a look."""
        if msg.kind == "answer":
            self.on_answer(msg)
            return
        look = msg.header.get("look")
        if self.trial is None or look is None:
            return
        exposure = msg.t.get("exposure")
        t_s = None if exposure is None or self.trial.t0_ns is None else (exposure - self.trial.t0_ns) / 1e9
        self.trial.looked(msg.topic.partition(".")[2] or "main", look, msg.frame, t_s)

    def on_stimulus(self, msg) -> None:
        if msg.kind == "answer":
            self.on_answer(msg)
            return
        if self.trial is None:
            return
        name = msg.header.get("stimulus")
        exposure = msg.t.get("exposure")
        t_s = None if exposure is None or self.trial.t0_ns is None else (exposure - self.trial.t0_ns) / 1e9
        if name is not None:
            self.trial.shown(msg.topic.partition(".")[2] or "main", name, msg.frame, t_s)

    def step(self) -> None:
        for msg in self.poses.receive_waiting(timeout_ms=20, limit=DRAIN):
            self.runtime.counts["received"] += 1
            self.on_pose(msg)
        now = time.monotonic()
        if self.trial is not None and now - self._live_at >= self.config.rig.stats_interval_s:  # for the console
            self._live_at = now
            self.runtime.figures.update(live_figures(self.trial, self.runtime.figures.get("t_s", 0.0)))
        for msg in self.stimuli.receive_waiting(timeout_ms=0):
            self.on_stimulus(msg)
        for msg in self.displays.receive_waiting(timeout_ms=0):
            self.on_display(msg)

    def finish(self, early: bool = False) -> None:
        """Write the trial's files; after ``vfish trial``'s one trial, stop the node (its exit with
        status 0 ends the run), else wait for the next ``trial start``."""
        run, self.trial, self._looks_loaded = self.trial, None, False
        if early:
            self.runtime.log.warning("trial %d stopped at %.1f s of %.1f s: writing what it has", run.trial,
                                     self.runtime.figures.get("t_s", 0.0), run.duration_s)
        summary = run.write(self.out_dir)
        for p in summary["phases"]:
            pi = p["preference_index"]
            self.runtime.log.info("phase %s: preference index %s, untracked %.2f s", p["phase"], "-" if pi is None else f"{pi:+.3f}",
                                  p["untracked_s"])
        self.runtime.log.info("trial %d done: %s", run.trial, self.out_dir / "trials.csv")
        self.runtime.figures["phase"] = ""
        for key in LIVE_FIGURES:
            self.runtime.figures.pop(key, None)
        if self.one_trial:
            self.runtime.stop.set()

    def run(self) -> None:
        self.runtime.serve(self.step)

    def close(self) -> None:
        if self.trial is not None and self.trial.t0_ns is not None:  # stopped early: keep what was scored
            self.finish(early=True)
        self.poses.close()
        self.stimuli.close()
        self.displays.close()
        self.runtime.close()


def main(argv=None) -> int:
    return run_node(TrialsNode, argv)
