"""The rig's node processes under the launcher: started from one long-lived thread, dying with the
launcher (Linux's parent-death signal), their output forwarded line by line."""

from __future__ import annotations

import collections
import ctypes
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

_PR_SET_PDEATHSIG = 1
#: the environment variable that tells a node the pid of the launcher that started it
LAUNCHER_PID_ENV = "VFISH_LAUNCHER_PID"


def die_with_parent() -> None:
    """In a node the launcher started: get SIGTERM when the launcher dies (Linux's parent-death signal).

    Called by the node itself as it starts (``python -m rig.nodes``), not between fork and exec: Python
    code run in a forked child of a process with threads can deadlock on a lock another thread held (a
    video codec's thread pool freed in the child did). The launcher may have died before this call, when
    the signal would never come: the node then exits at once. Does nothing outside a launcher.
    """
    parent = os.environ.pop(LAUNCHER_PID_ENV, None)
    if parent is None or not sys.platform.startswith("linux"):
        return
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if str(os.getppid()) != parent:
        os._exit(1)


class _Spawner:
    """Starts child processes from one thread that lives as long as this process.

    Linux sends the parent-death signal when the *thread* that forked the child ends, not the process
    (prctl(2), PR_SET_PDEATHSIG): a node started from a short-lived thread (a supervisor running in a
    thread, a test) would get SIGTERM as soon as that thread returned. Every node is forked here instead,
    with :data:`LAUNCHER_PID_ENV` set for its :func:`die_with_parent`.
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
                env = dict(kwargs.pop("env", None) or os.environ)
                env[LAUNCHER_PID_ENV] = str(os.getpid())
                result["proc"] = subprocess.Popen(args, env=env, **kwargs)
            except BaseException as exc:  # handed to the caller
                result["error"] = exc
            finally:
                done.set()


_SPAWNER = _Spawner()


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
                        print_stderr(f"vfish: forwarding {self.name}'s log failed ({type(exc).__name__}: {exc}); "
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


def print_stderr(text: str) -> None:
    try:
        print(text, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def node_env(env: dict, name: str) -> dict:
    """A node's environment: ``env`` and ``VFISH_NICE``, the priority its systemd unit gives it
    (:data:`rig.systemd.NICE`: display -10, capture, tracker and animator -5), so that a rig the
    launcher starts is scheduled as the installed one is; the node takes it as it starts
    (:func:`rig.node.take_priority`). ``VFISH_NICE=off`` in the launcher's environment keeps every
    node at the launcher's priority."""
    from rig.systemd import NICE

    if env.get("VFISH_NICE") == "off":
        return env
    nice = NICE.get(name.split(".", 1)[0], 0)
    return {**env, "VFISH_NICE": str(nice)} if nice else {k: v for k, v in env.items() if k != "VFISH_NICE"}
