"""``vfish node session``: the session recorder of a rig that systemd runs (unit ``vfish-node@session``).

Under ``vfish sim``/``vfish run`` the launcher records the session; under systemd each node is its own
unit and no launcher is there, so this node does what the launcher's collector does, as a launcher that
starts no process: it subscribes to every node's ``stats`` and to ``pose``, ``stimulus``, ``shown`` and
``control``, and writes the same session folder (:class:`rig.session.SessionRecord`) — one per start of
``vfish.target``, ``sessions/<date-time>/`` under its working directory (the rig's data folder) — with
``summary.json`` and ``report.html`` when it is stopped (``systemctl stop vfish.target``).

It starts before the other nodes (their units are ``After=`` it) and says READY at once: its sockets
connect whether or not the nodes have bound theirs yet, and the nodes wait for its subscription
(``$VFISH_MONITOR_TOPICS``), so no frame of the session is lost to it. Subscribes: ``stats.*``,
``pose``, ``stimulus``, ``shown`` from every node of ``[rig] nodes``, ``control.*``; publishes nothing;
reads ``[rig]`` and writes the whole config into the session.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from pathlib import Path

from rig import run_summary, wire
from rig.cli import examples
from rig.config import load_config
from rig.errors import CommandError
from rig.launcher import MONITOR_TOPICS, Launcher
from rig.node import control_endpoints, sd_notify
from rig.session import new_session_dir


class SessionNode(Launcher):
    """Records one session of a rig whose nodes run without a launcher: a :class:`rig.launcher.Launcher`
    that starts no process, so that what it collects and how it sums a run up stay the launcher's.

    Parameters
    ----------
    config : rig.config.Config
    sessions : str or Path
        Where the session folder goes (``<sessions>/<date-time>/``).
    stop : threading.Event, optional
        Set to stop recording; SIGTERM and SIGINT set it when ``install_signals``.
    """

    def __init__(self, config, sessions="sessions", stop: threading.Event | None = None, install_signals: bool = True):
        self._rig_lock = None  # the nodes are systemd's: no rig.lock to hold, no process to start
        self._setup(config, new_session_dir(sessions), 0.0, None, live=False, out=sys.stderr)
        if stop is not None:
            self._stop = stop
        if install_signals and threading.current_thread() is threading.main_thread():
            for s in (signal.SIGTERM, signal.SIGINT):
                signal.signal(s, self.request_stop)
        self.error = None
        rig = self.config.rig
        endpoints = [wire.record_endpoint(rig.endpoint(n)) for n in self.nodes if n != "console"]  # lossless (rig.wire)
        self.collector = wire.Collector(endpoints, ["stats.", *MONITOR_TOPICS], allow_remote=rig.allow_remote)
        self.control = wire.Collector(control_endpoints(self.config), ["control."], allow_remote=rig.allow_remote)

    def run(self) -> None:
        """Record until stopped, feeding the systemd watchdog."""
        watchdog_s = int(os.environ.get("WATCHDOG_USEC", "0") or 0) / 2e6
        sd_notify(f"READY=1\nMAINPID={os.getpid()}\nSTATUS=recording {self.session_dir}")
        self.say(f"recording the session into {self.session_dir.resolve()}")
        fed = 0.0
        while not self._stop.is_set():
            self._collect(100)
            if self.camera_started is None and self.exposure_span is not None:
                self.camera_started = time.monotonic()
            now = time.monotonic()
            if watchdog_s and now - fed >= watchdog_s:
                sd_notify("WATCHDOG=1")
                fed = now
        sd_notify("STOPPING=1")

    def finish(self) -> dict:
        """Take what the nodes send while they stop, then write summary.json, latency.json and the report."""
        deadline = time.monotonic() + 1.0  # the nodes' last stats, sent as they stop with the target
        while time.monotonic() < deadline:
            self._collect(50)
        silent = [n for n in self.nodes if n not in self.stats and n != "console"]
        if silent:
            self.error = CommandError(f"no stats from {', '.join(silent)} during the session (did the unit start?)")
        return run_summary.finish(self, {})


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish node session", description="Record the session of a rig that systemd runs: "
                                     "every node's streams and stats into sessions/<date-time>/, summary.json and "
                                     "report.html when stopped.")
    parser.add_argument("--config", help="rig config TOML (the one the units run with)")
    parser.add_argument("--sessions", metavar="DIR", default="sessions", help="where session folders go (default ./sessions: "
                        "under systemd, the rig's data folder)")
    examples(parser, "vfish node session --config /etc/vfish/rig.toml   what the unit vfish-node@session runs")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    node = SessionNode(load_config(args.config), Path(args.sessions))
    try:
        node.run()
        summary = node.finish()
    finally:
        node.close()
    print(run_summary.format_summary(summary), file=sys.stderr)
    return 0
