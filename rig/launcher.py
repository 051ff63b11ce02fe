"""``vfish sim`` and ``vfish run``: start the rig's nodes as processes, watch them, stop them cleanly.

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
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from rig import lockfile, wire
from rig.cli import frame_size, positive
from rig.config import load_config
from rig.errors import CommandError
from rig.latency import ChainLatency, end_stage_for
from rig.node import EXIT_CONFIG, PIPELINE, PUBLISHES
from rig.nodes import check_nodes, node_available
from rig.procstat import cpu_seconds, rss_mb
from rig.session import SessionRecord, claim_session_dir, new_session_dir

MONITOR_TOPICS = ("pose", "stimulus", "shown")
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


_PR_SET_PDEATHSIG = 1


def _die_with_parent():
    """A ``preexec_fn`` that makes the child get SIGTERM when this process dies (Linux), or None.

    ``prctl`` is looked up here, in the parent: the child only calls it. The parent may have died
    between the fork and the ``prctl`` (the signal would then never come): the child checks that its
    parent is still the one that forked it, and exits at once if not.
    """
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    parent, signum = os.getpid(), int(signal.SIGTERM)

    def preexec():
        prctl(_PR_SET_PDEATHSIG, signum, 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)

    return preexec


class _Spawner:
    """Starts child processes from one thread that lives as long as this process.

    Linux sends the parent-death signal when the *thread* that forked the child ends, not the process
    (prctl(2), PR_SET_PDEATHSIG): a node started from a short-lived thread (a supervisor running in a
    thread, a test) would get SIGTERM as soon as that thread returned. Every node is forked here instead.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = None

    def popen(self, args, **kwargs) -> subprocess.Popen:
        """``subprocess.Popen(args, **kwargs)``, run in the spawner thread; raises what Popen raised."""
        with self._lock:
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._serve, daemon=True, name="vfish-spawner")
                self._thread.start()
        done, result = threading.Event(), {}
        self._requests.put((args, kwargs, result, done))
        done.wait()
        if "error" in result:
            raise result["error"]
        return result["proc"]

    def _serve(self) -> None:
        while True:
            args, kwargs, result, done = self._requests.get()
            try:
                result["proc"] = subprocess.Popen(args, preexec_fn=_die_with_parent(), **kwargs)
            except BaseException as exc:  # handed to the caller
                result["error"] = exc
            finally:
                done.set()


_SPAWNER = _Spawner()


def calibration_of(config) -> dict:
    """What maps camera pixels to tank millimetres and the tank to the screen, for the session record."""
    import dataclasses

    def pick(section, keys):
        values = dataclasses.asdict(section)
        return {k: v for k, v in values.items() if any(key in k for key in keys)}

    return {
        "camera_to_tank": pick(config.animator, ("mm_per_px", "origin_", "glass_")),
        "monitor": pick(config.display, ("width_", "height_", "viewing_distance", "refresh_hz")),
        "camera": {"width": config.capture.width, "height": config.capture.height, "fps": config.capture.fps, "source": config.capture.source},
        "fish": {"length_mm": config.fish.length_mm, "bone_fractions": config.fish.fractions.tolist()},
    }


class NodeProcess:
    """One node's process under the launcher: start, forward its log lines, restart."""

    def __init__(self, name: str, config_path: Path, env: dict, on_line):
        self.name = name
        self.config_path = config_path
        self.env = env
        self.on_line = on_line
        self.proc: subprocess.Popen | None = None
        self.ready = False
        self.ready_at = None
        self.started_at = None
        self.restarts = 0  # every restart of the run (the summary's count)
        self.in_a_row = 0  # restarts since the node last ran STABLE_S (the limit's and back-off's count)
        self.restart_due = None
        self.down_since = None
        self.last_lines = collections.deque(maxlen=5)
        self.lines_lost = 0  # log lines ``on_line`` failed on
        self._threads: list[threading.Thread] = []

    def command(self) -> list[str]:
        """The node's command line."""
        return [sys.executable, "-m", "rig.nodes", self.name, "--config", str(self.config_path)]

    def start(self) -> None:
        """Start the node (in a session of its own, dying with this process) and forward its output."""
        self.proc = _SPAWNER.popen(self.command(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   env=self.env, text=True, errors="replace", bufsize=1, start_new_session=True)
        self.ready = False
        self.started_at = time.monotonic()
        self.restart_due = None
        t = threading.Thread(target=self._forward, args=(self.proc,), daemon=True, name=f"log-{self.name}")
        t.start()
        self._threads.append(t)

    def _forward(self, proc) -> None:
        """Hand each line of the node's output to ``on_line`` until the node closes it.

        The pipe is drained whatever happens to a line: a node blocked writing to a full pipe would
        stop working and never see its SIGTERM. Lines ``on_line`` fails on are counted in
        :attr:`lines_lost`; the first failure is reported on stderr.
        """
        try:
            for line in proc.stdout:
                line = line.rstrip("\n")
                if not line:
                    continue
                self.last_lines.append(line)
                try:
                    self.on_line(self.name, line)
                except Exception as exc:  # whatever went wrong with one line, the next is read
                    self.lines_lost += 1
                    if self.lines_lost == 1:
                        _print_stderr(f"vfish: forwarding {self.name}'s log failed ({type(exc).__name__}: {exc}); "
                                      "its lines are counted as lost from here")
        except (OSError, ValueError):  # the pipe closed under us (the launcher is closing)
            pass

    @property
    def pid(self):
        return self.proc.pid if self.proc else None

    def poll(self):
        return None if self.proc is None else self.proc.poll()

    def signal(self, signum) -> None:
        if self.proc is not None and self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signum)
            except ProcessLookupError:
                pass

    def reason(self) -> str:
        for line in reversed(self.last_lines):
            if "error" in line.lower() or "Error" in line:
                return line
        return self.last_lines[-1] if self.last_lines else ""


def _print_stderr(text: str) -> None:
    try:
        print(text, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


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
        wanted = nodes or [n for n in PIPELINE if n in config.rig.nodes]
        missing = [n for n in wanted if not node_available(n)]
        self.nodes = [n for n in wanted if n not in missing]
        self.skipped_nodes = missing
        if "capture" not in self.nodes:
            raise CommandError("the capture node is not available: nothing would produce frames")
        if config.record.enabled and not config.record.dir:  # the recording goes into the session folder
            config = self.config = config.replace("record", dir=str(Path(session_dir) / "recording"))
        self.session = SessionRecord(session_dir, config)
        self.session.write_calibration(calibration_of(config))
        self.session_dir = Path(session_dir)
        self.config_path = self.session_dir / "config.toml"
        self.latency = ChainLatency(end_stage_for(self.nodes))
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
        self._counts_by_pid: dict = {}  # node -> {pid: the counts of that process's last stats}
        self.lines_lost: dict = {}  # "session log" / "output" -> lines that could not be written there
        self._lost_lock = threading.Lock()
        self.camera_started = None
        self._exposure_span = None  # (first, last) exposure stamp (ns) seen in the streams
        self.cpu_start, self.cpu_end, self.rss_end = {}, {}, {}
        self._last_frame: dict = {}
        self._gaps: dict = {}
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
            self._lost("output", exc, lambda text: (self._log("launcher", text), _print_stderr(f"vfish: {text}")))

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
            "LP_NUM_THREADS": env.get("LP_NUM_THREADS", "1"),
            "OMP_NUM_THREADS": "1",
        })
        rig = self.config.rig
        endpoints = [rig.endpoint(n) for n in self.nodes]
        self.collector = wire.Collector(endpoints, ["stats.", *MONITOR_TOPICS], allow_remote=rig.allow_remote)
        self.control = wire.Collector([rig.endpoint("control")], ["control."], allow_remote=rig.allow_remote)
        if self.skipped_nodes:
            self.say(f"not in this installation, running without: {', '.join(self.skipped_nodes)}")
        for name in reversed(self.nodes):  # downstream first: each is ready once its downstream listens
            self.procs[name] = self.process_class(name, self.config_path, env, self._on_line)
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

    # -- run ---------------------------------------------------------------------------------

    def _collect(self, timeout_ms: int) -> None:
        if self.collector is None:  # start() failed before it existed
            return
        for msg in self.collector.receive_all(timeout_ms=timeout_ms):
            if msg.kind == "stats":
                name = msg.header["name"]
                self.stats[name] = msg.header
                # counts are per process: each incarnation of a restarted node starts from zero
                self._counts_by_pid.setdefault(name, {})[msg.header["pid"]] = msg.header["counts"]
            else:
                self.latency.add(msg.t, msg.frame)
                self._account_gap(msg.kind, msg.frame)
                exposure = msg.t.get("exposure")
                if exposure is not None:
                    lo, hi = self._exposure_span or (exposure, exposure)
                    self._exposure_span = (min(lo, exposure), max(hi, exposure))
            self.session.add(msg)
        for msg in self.control.receive_all(timeout_ms=0):
            self.session.add(msg)

    def _account_gap(self, topic: str, frame: int) -> None:
        """After a node came back, log how many camera frames its stream is missing."""
        pending = self._gaps.get(topic)
        if pending is not None and frame > pending["last_frame"]:
            lost = frame - pending["last_frame"] - 1
            del self._gaps[topic]
            self.say(f"{pending['node']}: {topic} resumed at camera frame {frame}; frames {pending['last_frame'] + 1}..{frame - 1} "
                     f"({lost}) were not processed while it was down")
            self.event("gap", pending["node"], topic=topic, frames_lost=lost, first=pending["last_frame"] + 1, last=frame - 1)
        if frame >= 0:
            self._last_frame[topic] = frame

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
                topic = PUBLISHES.get(p.name)
                if topic in self._last_frame and topic not in self._gaps:
                    self._gaps[topic] = {"node": p.name, "last_frame": self._last_frame[topic]}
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

    def summary_line(self) -> str:
        parts = []
        for name in self.nodes:
            s = self.stats.get(name)
            p = self.procs[name]
            if p.restart_due is not None or p.poll() is not None:
                parts.append(f"{name} DOWN")
                continue
            if s is None:
                parts.append(f"{name} -")
                continue
            rate = s["rates"].get("processed_hz", 0.0)
            text = f"{name} {rate:.0f}/s"
            skipped = s["counts"].get("skipped", 0)
            if name != "capture":
                text += f" skip {skipped}"
            else:
                text += f" drop {s['figures'].get('camera_dropped', 0)}"
            lat = s["figures"].get("latency_ms", {})
            if lat.get("n"):
                text += f" {lat['p50']:.1f}ms"
            parts.append(text)
        e2e = self.latency.array("end_to_end")[-400:]
        if e2e.size:
            parts.append(f"end-to-end p50 {np.percentile(e2e, 50):.1f} ms p99 {np.percentile(e2e, 99):.1f} ms")
        return " | ".join(parts)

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

    def finish(self, exit_s: dict) -> dict:
        """Write summary.json and latency.json; return the summary."""
        duration = time.monotonic() - (self.camera_started or time.monotonic())
        summary = {"duration_s": round(duration, 3), "nodes": self.nodes, "stop_s": exit_s, "exit_codes": dict(self.exit_codes),
                   "events": self.events, "stages": {}}
        if self.ended_node:
            summary["ended_by"] = self.ended_node
        if self.stop_failures:
            summary["stop_failures"] = dict(self.stop_failures)
        lost = {**self.lines_lost, **{f"forwarding {n}": p.lines_lost for n, p in self.procs.items() if p.lines_lost}}
        if lost:
            summary["lines_lost"] = lost
        for name in self.nodes:
            s = self.stats.get(name, {})
            proc = self.procs.get(name)
            summary["stages"][name] = {"counts": self.total_counts(name), "figures": s.get("figures", {}),
                                       "restarts": proc.restarts if proc else 0}
            c0, c1 = self.cpu_start.get(name), self.cpu_end.get(name)
            if c0 is not None and c1 is not None and duration > 0 and proc is not None and not proc.restarts:
                summary["stages"][name]["cpu_percent"] = round(100.0 * (c1 - c0) / duration, 1)
            if self.rss_end.get(name) is not None:
                summary["stages"][name]["rss_mb"] = round(self.rss_end[name], 1)
        cap = summary["stages"].get("capture", {}).get("counts", {})
        span = self._exposure_span
        if cap.get("processed", 0) > 1 and span is not None and span[1] > span[0]:
            # frames published over the exposures they span: the camera may start before the launcher
            # has seen every node ready, so the run's wall time would overstate the rate
            summary["camera_fps_achieved"] = round((cap["processed"] - 1) / ((span[1] - span[0]) / 1e9), 2)
        elif duration > 0 and cap.get("processed"):
            summary["camera_fps_achieved"] = round(cap["processed"] / duration, 2)
        latency = {"end_stage": self.latency.end_stage, "figures": {}, "histograms": {}}
        for name in self.latency.samples:
            a = self.latency.array(name)
            if a.size:
                latency["figures"][name] = {"n": int(a.size), **dict(zip(("p50", "p95", "p99"), map(float, np.percentile(a, [50, 95, 99])))), "max": float(a.max())}
                counts, edges = np.histogram(a, bins=60)
                latency["histograms"][name] = {"counts": counts.tolist(), "edges_ms": edges.tolist()}
        summary["latency_ms"] = latency["figures"]
        self.session.write_json("latency.json", latency)
        self.session.write_json("summary.json", summary)
        return summary

    def total_counts(self, name: str) -> dict:
        """A node's counts over the whole run: the last stats of each of its processes (a restarted node
        counts from zero again), summed; a count that is not a number is the newest process's."""
        by_pid = self._counts_by_pid.get(name) or {None: self.stats.get(name, {}).get("counts", {})}
        total: dict = {}
        for counts in by_pid.values():
            for key, value in counts.items():
                if isinstance(value, (int, float)) and not isinstance(value, bool) and isinstance(total.get(key, 0), (int, float)):
                    total[key] = total.get(key, 0) + value
                else:
                    total[key] = value
        return total

    def close(self) -> None:
        """Close the sockets and the session folder; raises what closing the session raised (a full
        disk), once everything else is closed."""
        for sock in (self.collector, self.control):
            if sock is not None:
                sock.close()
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


def format_summary(summary: dict) -> str:
    lines = [f"ran {summary['duration_s']:.1f} s" + (f", camera at {summary['camera_fps_achieved']:.1f} fps" if "camera_fps_achieved" in summary else "")]
    for name, st in summary["stages"].items():
        c = st["counts"]
        text = f"  {name:<9} published {c.get('published', 0):>7}  processed {c.get('processed', 0):>7}  skipped {c.get('skipped', 0):>5}  errors {c.get('errors', 0)}"
        if name == "capture":
            text += f"  camera drops {st['figures'].get('camera_dropped', 0)}"
        if "cpu_percent" in st:
            text += f"  cpu {st['cpu_percent']:.0f}%"
        if st.get("restarts"):
            text += f"  restarts {st['restarts']}"
        lines.append(text)
    for name, f in summary["latency_ms"].items():
        lines.append(f"  latency {name:<11} p50 {f['p50']:7.2f} ms  p99 {f['p99']:7.2f} ms  max {f['max']:7.2f} ms  (n={f['n']})")
    return "\n".join(lines)


def claim_rig(config) -> int:
    """Create the ``[rig]`` runtime directory and take its ``rig.lock``: one rig per runtime directory.

    A second rig would bind the first one's ipc paths (each node refuses that as well, see
    :func:`rig.wire._claim_ipc`, but only once it has started). Returns the lock's descriptor; closing
    it gives the lock up.

    Raises
    ------
    CommandError
        Another rig holds the lock (its pid is named), or the directory cannot be made or locked.
    """
    runtime_dir = config.rig.resolved_runtime_dir()
    try:
        runtime_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError as exc:
        raise CommandError(f"[rig] runtime_dir {runtime_dir}: cannot create it ({exc.strerror or exc})") from None
    try:
        lock = lockfile.claim(runtime_dir / "rig.lock")
    except lockfile.LockBusy as exc:
        raise CommandError(f"another rig (pid {exc.holder}) is running with [rig] runtime_dir {runtime_dir}: stop it "
                           f"first, or give this one a runtime_dir of its own") from None
    except OSError as exc:
        raise CommandError(f"[rig] runtime_dir {runtime_dir}: cannot lock rig.lock ({exc.strerror or exc})") from None
    # nodes run without a launcher (systemd, by hand) hold their endpoints' locks but not rig.lock
    for name in config.rig.nodes:
        endpoint = config.rig.endpoint(name)
        lock_path = wire.ipc_lock_path(endpoint)
        if lock_path is None:
            continue
        try:
            os.close(lockfile.claim(lock_path))
        except lockfile.LockBusy as exc:
            os.close(lock)
            raise CommandError(f"{endpoint}: another process (pid {exc.holder}) publishes there, a {name} node outside "
                               f"this launcher (systemd?): stop it first, or give this rig a runtime_dir of its own") from None
        except OSError:
            pass  # the node says what is wrong with its endpoint when it binds it
    return lock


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
        finally:
            exit_s = launcher.stop()
            summary = launcher.finish(exit_s)
        # below the live line on a terminal, which stays
        launcher._print(("\n" if launcher.live and launcher.out.isatty() else "") + format_summary(summary) + "\n", raw=True)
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
            _print_stderr(f"vfish: {exc}")  # the run's own error is the one to see
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
    launcher.status, launcher.summary = status, summary
    return launcher


def _common_args(parser) -> None:
    parser.add_argument("--record", metavar="DIR", help="session folder for this run (new or empty), with the camera recorded (default: ./sessions/<date-time>/, not recorded)")
    parser.add_argument("--sessions", metavar="DIR", default="sessions", help="where session folders go (default ./sessions)")
    parser.add_argument("--seconds", type=positive(float, zero=True), default=0.0,
                        help="stop after this many seconds of camera frames (default 0: until Ctrl-C)")
    parser.add_argument("--quiet", action="store_true", help="no live summary line")


def sim_main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish sim", description="Run the whole loop on the simulated camera: "
                                     "capture (sim) -> tracker -> animator -> display (headless), with a live summary.")
    parser.add_argument("--config", help="rig config TOML (default: every default)")
    parser.add_argument("--fps", type=positive(float), help="camera rate (Hz), default [capture] fps (200)")
    parser.add_argument("--size", type=frame_size, help="camera frame size WxH, default [capture] width x height (1280x1024)")
    parser.add_argument("--trigger", choices=["none", "sim"], help="drive exposures from the simulated trigger box")
    parser.add_argument("--display-size", type=frame_size, default=(960, 540),
                        help="pixels of the headless display (default 960x540; the monitor's mm from [display] are kept)")
    _common_args(parser)
    args = parser.parse_args(argv)
    overrides = {"capture": {"source": "sim"}}
    if args.fps is not None:
        overrides["capture"]["fps"] = args.fps
    if args.size:
        overrides["capture"]["width"], overrides["capture"]["height"] = args.size
    if args.trigger:
        overrides["capture"]["trigger"] = args.trigger
    if args.record:
        overrides["record"] = {"enabled": True}
    config = _load_sim_config(args.config, overrides, args.display_size)
    return _launch_session(config, args)


def _load_sim_config(path, overrides, display_size):
    """The config with the sim's overrides: the display runs headless, at a modest size (life-size is
    kept: only the pixel count changes, the monitor's millimetres stay)."""
    overrides["display"] = {**overrides.get("display", {}), "mode": "headless"}
    if display_size:
        overrides["display"]["width_px"], overrides["display"]["height_px"] = display_size
    return load_config(path, overrides)


def run_main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish run", description="Run the whole loop on the configured hardware "
                                     "(camera, trigger box, monitor), recording a session folder.")
    parser.add_argument("--config", required=True, help="rig config TOML")
    _common_args(parser)
    args = parser.parse_args(argv)
    config = load_config(args.config, {"record": {"enabled": True}} if args.record else None)
    return _launch_session(config, args)


def _launch_session(config, args) -> int:
    """``vfish sim`` and ``vfish run`` after their config: the nodes' config checks, the rig lock, then the
    session folder, then the run."""
    check_nodes(config, source=args.config)  # refused before anything is written or started
    rig_lock = claim_rig(config)
    try:
        session_dir = claim_session_dir(args.record) if args.record else new_session_dir(args.sessions)
    except BaseException:
        os.close(rig_lock)
        raise
    return launch(config, session_dir, args.seconds, live=not args.quiet, rig_lock=rig_lock).status
