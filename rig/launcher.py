"""The launcher of ``vfish sim`` and ``vfish run``: start the rig's nodes as processes, watch them, stop
them cleanly. Their command lines are in :mod:`rig.launch_cli`, the node processes in :mod:`rig.process`,
the run's summary in :mod:`rig.run_summary`.

The launcher

1. writes the effective config into the session folder and starts every node that exists in this
   installation (``[rig] nodes``) as its own process (``python -m rig.nodes NAME --config ...``), with
   ``$NOTIFY_SOCKET`` pointing at its own datagram socket: nodes say READY exactly as they do to systemd;
2. waits until each is ready (each node is ready once the next node downstream has subscribed, so the
   camera starts only when the whole chain listens);
3. prefixes and forwards their logs (and keeps them in ``logs/``), collects ``stats``, ``pose``,
   ``stimulus``, ``shown`` and ``control`` into the session folder, and prints a one-line live summary;
4. restarts a node that dies, with back-off (``[rig] restart_backoff_s``, doubling, at most
   :data:`BACKOFF_CAP_S`), up to ``[rig] restart_limit`` times in a row; a node that had run
   :data:`STABLE_S` since its last start counts from zero again. Past the limit it stops the rig and
   exits non-zero naming the node. A node that exits by itself with status 0 (a file source at its end,
   ``max_frames``, a closed display window) is not a crash: it ends the run, which stops cleanly. A
   node that exits with :data:`rig.node.EXIT_CONFIG` (its config is wrong) is not restarted either: the
   rig stops at once and the run fails, naming it;
5. stops everything on Ctrl-C, SIGTERM, SIGHUP or ``--seconds``: SIGTERM to every node, SIGKILL after
   2 s; a node that then exits with a status other than 0 or death by SIGTERM/SIGINT (it failed while
   stopping, or had to be killed) makes the run fail, naming it.

The nodes die with the launcher: each is started with Linux's parent-death signal set to SIGTERM, so a
launcher that is killed (SIGKILL, a crash) leaves no node running. Under systemd the launcher is not
involved: each node is its own unit (:mod:`rig.systemd`).

The module is longer than most: :class:`Launcher` is one state machine (start, supervise, stop) over one
set of processes, sockets and counters, which split into classes would only pass that state around.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

from rig import ring, run_summary, wire
from rig.calibration import for_run as calibration_for_run
from rig.errors import CommandError
from rig.latency import ChainLatency, end_stage_for
from rig.node import EXIT_CONFIG, PUBLISHES, control_endpoints, node_kind, nodes_in_run
from rig.nodes import console_url, node_available
from rig.overload import OverloadWatch, stage_input
from rig.process import NodeProcess, node_env, print_stderr
from rig.procstat import cpu_seconds, rss_mb
from rig.riglock import claim_rig
from rig.session import SessionRecord

#: what the launcher records (the frame headers give poses.csv a row per published frame; on ipc they
#: carry no pixels)
MONITOR_TOPICS = ("frame", "pose", "stimulus", "shown")
#: the longest restart back-off (s), however many restarts in a row
BACKOFF_CAP_S = 30.0
#: a node that had run this long (s) since its last start when it died counts its restarts from zero
STABLE_S = 60.0
#: exit statuses of a node that stopped as asked
CLEAN_STOP = (0, -signal.SIGTERM, -signal.SIGINT)

def restart_delay(backoff_s: float, restarts: int) -> float:
    """The back-off (s) before restart number ``restarts + 1`` of a node: ``backoff_s`` doubled for each
    restart in a row before it, at most :data:`BACKOFF_CAP_S` (or ``backoff_s`` where that is longer)."""
    return min(max(BACKOFF_CAP_S, backoff_s), backoff_s * 2.0 ** min(int(restarts), 64))


class Launcher:
    """Runs the rig's nodes as processes and records the session.

    Parameters
    ----------
    config : rig.config.Config
    session_dir : Path
        The session folder.
    seconds : float
        Stop after this long from when the camera started (0: until Ctrl-C).
    nodes : list of str, optional
        Which nodes (default: ``[rig] nodes`` that exist in this installation).
    live : bool
        Print the live summary line.
    """

    #: what runs each node (tests put stand-ins here)
    process_class = NodeProcess

    def __init__(self, config, session_dir: Path, seconds: float = 0.0, nodes=None, live: bool = True, out=sys.stdout,
                 rig_lock: int | None = None):
        # the runtime directory's rig.lock (claim_rig), held while this rig runs: taken before anything
        # is written, so that a refused second rig leaves the first one's session and sockets alone
        self._rig_lock = rig_lock if rig_lock is not None else claim_rig(config)
        try:
            self._setup(config, session_dir, seconds, nodes, live, out)
        except BaseException:
            os.close(self._rig_lock)
            self._rig_lock = None
            raise

    def _setup(self, config, session_dir, seconds, nodes, live, out) -> None:
        self.config = config
        self.seconds = float(seconds)
        self.live = live
        self.out = out
        wanted = nodes or nodes_in_run(config)  # display.NAME per display, and trials where the rig has it
        if config.console.enabled and "console" not in wanted:  # [console] enabled, or --console
            wanted = [*wanted, "console"]
        missing = [n for n in wanted if not node_available(n)]
        self.nodes = [n for n in wanted if n not in missing]
        self.skipped_nodes = missing
        if "capture" not in self.nodes:
            raise CommandError("the capture node is not available: nothing would produce frames")
        if not config.record.dir:  # a recording (from the start, or vfish control record start) goes into the session folder
            config = self.config = config.replace("record", dir=str(Path(session_dir) / "recording"))
        # the session's own copy of the calibration, which its nodes read
        calibration = calibration_for_run(config, self.nodes)
        if calibration is not None:
            config = self.config = config.replace("rig", calibration=str(Path(session_dir) / "calibration.toml"))
        self.session = SessionRecord(session_dir, config)
        if calibration is not None:
            self.session.write_calibration(calibration.to_toml())
        self.session_dir = Path(session_dir)
        self.config_path = self.session_dir / "config.toml"
        self.latency = ChainLatency(end_stage_for([node_kind(n) for n in self.nodes]))
        self.stats: dict = {}
        self.events: list[dict] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.procs: dict[str, NodeProcess] = {}
        self.collector = self.control = self._notify = None
        self.failed_node = None
        self.ended_node = None  # the node whose exit with status 0 ended the run
        self.exit_codes: dict = {}  # node -> exit status after stop()
        self.stop_failures: dict = {}  # node -> exit status, for nodes that did not stop cleanly
        self.counts_by_pid: dict = {}  # node -> {pid: the counts of that process's last stats}
        self.lines_lost: dict = {}  # "session log" / "output" -> lines that could not be written there
        self._lost_lock = threading.Lock()
        self.camera_started = None
        self.exposure_span = None  # (first, last) exposure stamp (ns) seen in the streams
        self.cpu_start, self.cpu_end, self.rss_end = {}, {}, {}
        self._last_frame: dict = {}
        self._gaps: dict = {}
        self.overload = OverloadWatch()  # which stage skips more than 1 % of its input over 5 s
        self.overloaded: dict = {}  # stage -> the Overload said on the live line and in the log
        self._overload_checked = 0.0
        self.status = 1
        self.summary: dict = {}

    # -- logging -----------------------------------------------------------------------------

    def _on_line(self, node: str, line: str) -> None:
        text = line if line.startswith(f"{node}:") else f"{node}: {line}"
        self._log(node, line)
        self._print(text)

    def say(self, text: str) -> None:
        self._log("launcher", text)
        self._print(f"vfish: {text}")

    def _log(self, node: str, line: str) -> None:
        """One line into the session's ``logs/<node>.log``; a line that cannot be written is counted."""
        try:
            self.session.log_line(node, line)
        except (OSError, ValueError) as exc:  # a full disk, a file closed under us
            self._lost("session log", exc, lambda text: self._print(f"vfish: {text}"))

    def _print(self, text: str, raw: bool = False) -> None:
        """One line on the output (``raw``: ``text`` as it is, no newline); failures are counted."""
        try:
            with self._lock:
                if raw:
                    self.out.write(text)
                else:
                    if self.live and self.out.isatty():
                        self.out.write("\r\033[K")
                    print(text, file=self.out)
                self.out.flush()
        except (OSError, ValueError) as exc:  # a closed pipe or terminal
            self._lost("output", exc, lambda text: (self._log("launcher", text), print_stderr(f"vfish: {text}")))

    def _lost(self, sink: str, exc: Exception, report) -> None:
        """Count a line ``sink`` lost; the first time, ``report`` it elsewhere."""
        with self._lost_lock:
            self.lines_lost[sink] = self.lines_lost.get(sink, 0) + 1
            first = self.lines_lost[sink] == 1
        if first:
            report(f"cannot write the {sink} ({exc}); its lines are counted as lost from here (summary.json lines_lost)")

    def event(self, kind: str, node: str, **fields) -> None:
        record = {"t_s": round(time.monotonic() - (self.camera_started or time.monotonic()), 3), "event": kind, "node": node, **fields}
        self.events.append(record)

    # -- start -------------------------------------------------------------------------------

    def _notify_socket(self) -> tuple[socket.socket, str]:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        path = os.path.join(tempfile.mkdtemp(prefix="vfish-notify-"), "notify.sock")
        sock.bind(path)
        sock.setblocking(False)
        return sock, path

    def _read_notifications(self) -> None:
        while True:
            try:
                data = self._notify.recv(4096).decode("utf-8", "replace")
            except BlockingIOError:
                return
            fields = dict(line.split("=", 1) for line in data.splitlines() if "=" in line)
            pid = int(fields.get("MAINPID", "0") or 0)
            for proc in self.procs.values():
                if proc.pid == pid and fields.get("READY") == "1" and not proc.ready:
                    proc.ready = True
                    proc.ready_at = time.monotonic()
                    if proc.down_since is not None:
                        gap = proc.ready_at - proc.down_since
                        self.say(f"{proc.name} is back after {gap:.2f} s")
                        self.event("recovered", proc.name, gap_s=round(gap, 3))
                        proc.down_since = None

    def start(self) -> None:
        self._notify, notify_path = self._notify_socket()
        env = dict(os.environ)
        env.update({
            "NOTIFY_SOCKET": notify_path,
            "PYTHONUNBUFFERED": "1",
            "VFISH_MONITOR_TOPICS": ",".join(MONITOR_TOPICS),
            "VFISH_RUN_NODES": ",".join(self.nodes),  # the readers a publisher waits for (rig.node.side_readers)
            # llvmpipe rasterises in the display's own thread: no hand-off to a raster thread and back,
            # each a wait for a core on a busy machine (render p50 10 -> 4 ms on the loaded 2-core VM)
            "LP_NUM_THREADS": env.get("LP_NUM_THREADS", "0"),
            "OMP_NUM_THREADS": "1",
        })
        rig = self.config.rig
        # the nodes' record channels (large high-water mark): a stalled launcher loses nothing of the session
        endpoints = [wire.record_endpoint(rig.endpoint(n)) for n in self.nodes if n != "console"]  # the console publishes nothing
        self.collector = wire.Collector(endpoints, ["stats.", *MONITOR_TOPICS], allow_remote=rig.allow_remote)
        self.control = wire.Collector(control_endpoints(self.config), ["control."], allow_remote=rig.allow_remote)
        if self.skipped_nodes:
            self.say(f"not in this installation, running without: {', '.join(self.skipped_nodes)}")
        for name in reversed(self.nodes):  # downstream first: each is ready once its downstream listens
            self.procs[name] = self.process_class(name, self.config_path, node_env(env, name), self._on_line)
            self.procs[name].start()
        deadline = time.monotonic() + rig.ready_timeout_s + 30.0
        while not all(p.ready for p in self.procs.values()):
            self._read_notifications()
            self._collect(50)
            self._supervise()  # a node that fails while starting is restarted with back-off too
            if self.failed_node:
                p = self.procs[self.failed_node]
                raise CommandError(f"node {p.name} exited with status {p.poll()} while starting: {p.reason()}")
            if self._stop.is_set():
                return
            if time.monotonic() > deadline:
                late = [p.name for p in self.procs.values() if not p.ready]
                raise CommandError(f"node(s) {', '.join(late)} not ready after {rig.ready_timeout_s + 30:.0f} s")
        self.camera_started = time.monotonic()
        self.cpu_start = {n: cpu_seconds(p.pid) for n, p in self.procs.items()}
        self.say(f"rig up: {', '.join(self.nodes)} (session {self.session_dir})")
        if "console" in self.procs:  # on the terminal only: the token stays out of the session's logs
            self._print(f"vfish: console: {console_url(self.config)}")

    # -- run ---------------------------------------------------------------------------------

    def _collect(self, timeout_ms: int) -> None:
        if self.collector is None:  # start() failed before it existed
            return
        for msg in self.collector.receive_waiting(timeout_ms=timeout_ms):
            if msg.kind == "stats":
                name = msg.header["name"]
                self.stats[name] = msg.header
                # counts are per process: each incarnation of a restarted node starts from zero
                self.counts_by_pid.setdefault(name, {})[msg.header["pid"]] = msg.header["counts"]
                self.overload.update(name, time.monotonic(), *stage_input(name, msg.header["counts"], msg.header["figures"]))
            else:
                self.latency.add(msg.t, msg.frame, msg.epoch)
                self._account_gap(msg.kind, msg.frame, msg.epoch)
                exposure = msg.t.get("exposure")
                if exposure is not None:
                    lo, hi = self.exposure_span or (exposure, exposure)
                    self.exposure_span = (min(lo, exposure), max(hi, exposure))
            self.session.add(msg)
        for msg in self.control.receive_waiting(timeout_ms=0):
            self.session.add(msg)

    def _account_gap(self, topic: str, frame: int, epoch: int = 0) -> None:
        """After a node came back, log how many camera frames its stream is missing (frames are keyed on
        (epoch, frame): a restarted camera's frames start again at 0, in a new epoch)."""
        pending = self._gaps.get(topic)
        if pending is not None and epoch != pending["epoch"]:
            del self._gaps[topic]
            self.say(f"{pending['node']}: {topic} resumed at camera frame {frame} of a new capture start (epoch {epoch}); "
                     f"the last before was frame {pending['last_frame']} of epoch {pending['epoch']}")
            self.event("gap", pending["node"], topic=topic, frames_lost=None, first=pending["last_frame"] + 1, last=None,
                       epoch=epoch)
        elif pending is not None and frame > pending["last_frame"]:
            lost = frame - pending["last_frame"] - 1
            del self._gaps[topic]
            self.say(f"{pending['node']}: {topic} resumed at camera frame {frame}; frames {pending['last_frame'] + 1}..{frame - 1} "
                     f"({lost}) were not processed while it was down")
            self.event("gap", pending["node"], topic=topic, frames_lost=lost, first=pending["last_frame"] + 1, last=frame - 1)
        if frame >= 0:
            self._last_frame[topic] = (epoch, frame)

    def _supervise(self) -> None:
        rig = self.config.rig
        now = time.monotonic()
        for p in self.procs.values():
            code = p.poll()
            if code is not None and p.restart_due is None:
                if self._stop.is_set():
                    continue
                p.ready = False
                reason = p.reason()
                if code == 0:  # it ended by itself (end of input, max_frames, window closed): so does the run
                    self.ended_node = p.name
                    self.event("ended", p.name, status=code, reason=reason)
                    self.say(f"node {p.name} ended (exit status 0{': ' + reason if reason else ''}); stopping the rig")
                    self._stop.set()
                    return
                p.down_since = p.down_since or now
                self.event("exit", p.name, status=code, reason=reason)
                topic = PUBLISHES.get(node_kind(p.name))  # display.NAME publishes shown.NAME
                if topic in self._last_frame and topic not in self._gaps:
                    epoch, frame = self._last_frame[topic]
                    self._gaps[topic] = {"node": p.name, "last_frame": frame, "epoch": epoch}
                ran = now - p.started_at if p.started_at is not None else 0.0
                note = ""
                if p.in_a_row and ran >= STABLE_S:
                    p.in_a_row = 0
                    note = f"; it had run {ran:.0f} s, so its restarts count from zero"
                if code == EXIT_CONFIG:  # the config is wrong: every restart would fail the same way
                    self.failed_node = p.name
                    self.say(f"node {p.name} exited with status {code} ({reason}); the config is wrong, so it is not restarted")
                    self._stop.set()
                    return
                if p.in_a_row >= rig.restart_limit:
                    self.failed_node = p.name
                    self.say(f"node {p.name} exited with status {code} ({reason}); restart limit {rig.restart_limit} reached")
                    self._stop.set()
                    return
                delay = restart_delay(rig.restart_backoff_s, p.in_a_row)
                p.restart_due = now + delay
                self.say(f"node {p.name} exited with status {code}; restarting in {delay:.2f} s ({p.in_a_row + 1}/{rig.restart_limit}){note}")
            elif p.restart_due is not None and now >= p.restart_due:
                p.restarts += 1
                p.in_a_row += 1
                self.event("restart", p.name, attempt=p.restarts)
                p.start()
    def run(self, on_tick=None) -> int:
        """Supervise until ``--seconds`` pass, Ctrl-C, or a node fails past its restart limit.

        ``on_tick(launcher)``, if given, is called every loop (about 20 times a second), e.g. to sample
        memory and CPU for the soak benchmark.
        """
        interactive = self.out.isatty()
        last_print = 0.0
        while not self._stop.is_set():
            self._collect(50)
            self._read_notifications()
            self._supervise()
            if on_tick is not None:
                on_tick(self)
            now = time.monotonic()
            if now - self._overload_checked >= 1.0:
                self._overload_checked = now
                self._say_overload()
            if self.live and now - last_print >= (1.0 if interactive else 5.0):
                last_print = now
                line = self.summary_line()
                if interactive:
                    self._print("\r\033[K" + line[: shutil.get_terminal_size().columns - 1], raw=True)
                else:
                    self._print(f"vfish: {line}")
            if self.seconds and self.camera_started and now - self.camera_started >= self.seconds:
                break
        return 1 if self.failed_node else 0

    def _say_overload(self) -> None:
        """Log (and print) a stage that starts or stops skipping more than 1 % of its input; the live line
        names the stages that do (:mod:`rig.overload`)."""
        now = {o.stage: o for o in self.overload.overloaded()}
        for stage, o in now.items():
            if stage not in self.overloaded:
                self.say(f"OVERLOAD: {o}")
                self.event("overload", stage, percent=round(o.percent, 2), hint=o.hint)
        for stage in self.overloaded:
            if stage not in now:
                self.say(f"{stage} keeps up again (skips at most 1 % of its input over 5 s)")
                self.event("overload_ended", stage)
        self.overloaded = now

    def request_stop(self, *args) -> None:
        self._stop.set()

    def stop(self) -> dict:
        """SIGTERM every node, SIGKILL after 2 s; returns how long each took to exit (s, 0 for a node
        that was not running).

        Sets :attr:`exit_codes` (every node's exit status) and :attr:`stop_failures` (the nodes that
        were running and did not exit with 0 or by SIGTERM/SIGINT: they failed while stopping, or were
        killed).
        """
        self._stop.set()
        t0 = time.monotonic()
        self.cpu_end = {n: cpu_seconds(p.pid) for n, p in self.procs.items()}
        self.rss_end = {n: rss_mb(p.pid) for n, p in self.procs.items()}
        running = {n: p for n, p in self.procs.items() if p.poll() is None}
        for p in running.values():
            p.signal(signal.SIGTERM)
        exit_s = {n: 0.0 for n in self.procs if n not in running}
        deadline = t0 + 2.0
        while True:
            now = time.monotonic()
            for n, p in running.items():
                if n not in exit_s and p.poll() is not None:
                    exit_s[n] = round(now - t0, 3)
            if len(exit_s) == len(self.procs) or now >= deadline:
                break
            if self.collector is None:
                time.sleep(0.02)
            self._collect(20)
        for n, p in running.items():
            if n not in exit_s:
                self.say(f"node {p.name} did not stop within 2 s: killed")
                p.signal(signal.SIGKILL)
                p.proc.wait(5)
                exit_s[n] = round(time.monotonic() - t0, 3)
        self.exit_codes = {n: p.poll() for n, p in self.procs.items()}
        self.stop_failures = {n: self.exit_codes[n] for n in running if self.exit_codes[n] not in CLEAN_STOP}
        for n, code in self.stop_failures.items():
            self.event("stop_failed", n, status=code, reason=self.procs[n].reason())
        self._collect(50)
        for p in self.procs.values():
            for t in p._threads:
                t.join(1.0)
        return exit_s
    def summary_line(self) -> str:
        """The live one-line summary (:func:`rig.run_summary.summary_line`)."""
        return run_summary.summary_line(self)

    def finish(self, exit_s: dict) -> dict:
        """Write summary.json and latency.json; return the summary (:func:`rig.run_summary.finish`)."""
        return run_summary.finish(self, exit_s)

    def total_counts(self, name: str) -> dict:
        """A node's counts over the whole run (:func:`rig.run_summary.total_counts`)."""
        return run_summary.total_counts(self, name)

    def close(self) -> None:
        """Close the sockets and the session folder; raises what closing the session raised (a full
        disk), once everything else is closed."""
        for sock in (self.collector, self.control):
            if sock is not None:
                sock.close()
        capture = self.procs.get("capture")
        if capture is not None and capture.poll() is not None:  # a capture that had to be killed left its frame ring
            ring.unlink(ring.ring_name(self.config.rig.resolved_runtime_dir()))
        if self._rig_lock is not None:
            os.close(self._rig_lock)
            self._rig_lock = None
        try:
            self.session.close()
        finally:
            if self._notify is not None:
                path = self._notify.getsockname()
                self._notify.close()
                self._notify = None
                try:
                    os.unlink(path)
                    os.rmdir(os.path.dirname(path))
                except OSError:
                    pass


def launch(config, session_dir: Path, seconds: float, live: bool = True, nodes=None, out=sys.stdout, on_tick=None,
           rig_lock: int | None = None) -> "Launcher":
    """Start, run and stop the rig; returns the launcher (``.status``, ``.summary``, ``.latency``).
    ``rig_lock``: from :func:`claim_rig`, when the caller took it before making the session folder."""
    return run_launcher(Launcher(config, session_dir, seconds=seconds, live=live, nodes=nodes, out=out, rig_lock=rig_lock),
                        on_tick)


def run_launcher(launcher: "Launcher", on_tick=None) -> "Launcher":
    """Start, run and stop ``launcher`` (call it from the main thread: it takes SIGINT, SIGTERM and SIGHUP
    while it runs); print the summary; raise :class:`CommandError` naming the node when one failed
    past its restart limit or while stopping. Returns the launcher (``.status``, ``.summary``)."""
    # SIGHUP: the terminal closed, or the user's session ended
    previous = {s: signal.signal(s, launcher.request_stop) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    status, summary, error = 1, {}, None
    try:
        try:
            launcher.start()
            status = launcher.run(on_tick)
        except BaseException as exc:
            launcher.error = exc  # the session's summary.json says what failed
            raise
        finally:
            exit_s = launcher.stop()
            summary = launcher.finish(exit_s)
        # below the live line on a terminal, which stays
        launcher._print(("\n" if launcher.live and launcher.out.isatty() else "") + run_summary.format_summary(summary) + "\n", raw=True)
        if launcher.failed_node:
            raise CommandError(f"node {launcher.failed_node} failed: {launcher.procs[launcher.failed_node].reason()}")
        if launcher.stop_failures:
            raise CommandError("; ".join(f"node {n} " + ("had to be killed" if code == -signal.SIGKILL else f"exited with status {code}")
                                         + f" while stopping: {launcher.procs[n].reason() or 'no output'}"
                                         for n, code in launcher.stop_failures.items()))
    except BaseException as exc:
        error = exc
        raise
    finally:
        try:
            launcher.close()
        except OSError as exc:  # the session folder could not be completed (a full disk)
            if error is None:
                raise
            print_stderr(f"vfish: {exc}")  # the run's own error is the one to see
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
    launcher.status, launcher.summary = status, summary
    return launcher
