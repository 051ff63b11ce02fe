"""The launcher's supervision, with small scripts standing in for the nodes.

Each stand-in is a few lines of Python run as the node's process (its command line is the only thing
replaced): it says READY on ``$NOTIFY_SOCKET`` as a node does, and then ends, crashes, floods its log or
misbehaves on SIGTERM as the test needs. Every wait is on a condition, with a generous timeout.
"""

import os
import signal
import sys
import textwrap
import threading
from pathlib import Path

import pytest

import rig.launcher as launcher_module
from rig import wire
from rig.config import load_config
from rig.errors import CommandError, VfishError
from rig.launcher import Launcher, launch, restart_delay, run_launcher
from rig.process import NodeProcess
from tests.rig.support import TextSink, wait_for

#: what every stand-in starts with: ``ready()`` says READY=1 to the launcher, ``stopping`` is set by
#: ``on_sigterm_exit(code)`` once SIGTERM came
PRELUDE = """
import os, signal, socket, sys, time
def ready():
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.connect(os.environ["NOTIFY_SOCKET"])
    s.send(("READY=1\\nMAINPID=%d" % os.getpid()).encode())
    s.close()
stopping = []
def on_sigterm(*args):
    stopping.append(1)
def run_until_sigterm():
    while not stopping:
        time.sleep(0.01)
"""


def scripted(scripts: dict):
    """A Launcher class whose nodes run ``scripts[name]`` (after PRELUDE) instead of the real node."""

    class ScriptNode(NodeProcess):
        def command(self):
            return [sys.executable, "-c", PRELUDE + textwrap.dedent(scripts[self.name])]

    class ScriptLauncher(Launcher):
        process_class = ScriptNode

    return ScriptLauncher


def config_for(tmp_path, nodes, **rig):
    return load_config(None, {"rig": {"runtime_dir": str(tmp_path / "run"), "nodes": list(nodes), "restart_backoff_s": 0.05,
                                      "ready_timeout_s": 5.0, **rig}})


WAIT_FOR_SIGTERM = """
signal.signal(signal.SIGTERM, on_sigterm)
ready()
run_until_sigterm()
print("{name}: INFO: stopped", flush=True)
"""


@pytest.mark.parametrize("restarts, expected", [(0, 0.5), (1, 1.0), (5, 16.0), (6, 30.0), (40, 30.0), (5000, 30.0)])
def test_restart_delay_doubles_up_to_the_cap(restarts, expected):
    assert restart_delay(0.5, restarts) == expected


def test_restart_delay_keeps_a_first_delay_longer_than_the_cap():
    assert restart_delay(45.0, 0) == 45.0 and restart_delay(45.0, 3) == 45.0


def test_a_node_that_exits_0_by_itself_ends_the_run_and_the_others_stop(tmp_path):
    """A file source at its end: not a crash. The run ends with status 0, naming the node; no restart."""
    scripts = {
        "capture": """
            signal.signal(signal.SIGTERM, on_sigterm)
            ready()
            print("capture: INFO: clip.avi: end of input after 15 frames", flush=True)
            sys.exit(0)
        """,
        "tracker": WAIT_FOR_SIGTERM.format(name="tracker"),
    }
    out = TextSink()
    la = run_launcher(scripted(scripts)(config_for(tmp_path, scripts, restart_limit=1), tmp_path / "s", live=False, out=out))
    assert la.status == 0, out.text
    assert "node capture ended (exit status 0: capture: INFO: clip.avi: end of input after 15 frames); stopping the rig" in out.text
    assert "restarting" not in out.text
    assert la.summary["ended_by"] == "capture"
    assert la.summary["exit_codes"] == {"capture": 0, "tracker": 0}
    assert "tracker: INFO: stopped" in out.text  # stopped by SIGTERM, not killed
    assert [e["event"] for e in la.events] == ["ended"]


@pytest.mark.parametrize("on_sigterm, code, error", [
    ("print('capture: ERROR: recorder: could not finalise recording.mkv', flush=True); sys.exit(3)", 3,
     "node capture exited with status 3 while stopping: capture: ERROR: recorder: could not finalise recording.mkv"),
    ("signal.signal(signal.SIGTERM, signal.SIG_DFL); os.kill(os.getpid(), signal.SIGTERM)", -signal.SIGTERM, None),
    ("sys.exit(0)", 0, None),
    ("pass  # ignores it", -signal.SIGKILL, "node capture had to be killed while stopping"),
])
def test_how_a_node_stops_decides_the_runs_status(tmp_path, on_sigterm, code, error):
    scripts = {"capture": f"""
        def handler(*args):
            {on_sigterm}
        signal.signal(signal.SIGTERM, handler)
        ready()
        while True:
            time.sleep(0.01)
    """}
    out = TextSink()
    la = scripted(scripts)(config_for(tmp_path, scripts), tmp_path / "s", seconds=0.2, live=False, out=out)
    if error is None:
        assert run_launcher(la).status == 0, out.text
    else:
        with pytest.raises(CommandError, match=error):
            run_launcher(la)
    import json

    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["exit_codes"] == {"capture": code}
    assert summary.get("stop_failures", {}) == ({} if error is None else {"capture": code})
    assert [e["event"] for e in summary["events"]] == ([] if error is None else ["stop_failed"])


def test_stop_times_each_node_on_its_own(tmp_path):
    """The tracker takes longer to stop than the capture node (it waits until the capture process is
    gone): each gets its own time, not the slowest one's."""
    pid_file = tmp_path / "capture.pid"
    scripts = {
        "capture": f"""
            signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
            open({str(pid_file)!r}, "w").write(str(os.getpid()))
            ready()
            run_until_sigterm()
        """,
        "tracker": f"""
            signal.signal(signal.SIGTERM, on_sigterm)
            ready()
            run_until_sigterm()
            pid = open({str(pid_file)!r}).read()
            while os.path.exists("/proc/" + pid):  # until the launcher has seen the capture node exit
                time.sleep(0.01)
        """,
    }
    la = scripted(scripts)(config_for(tmp_path, scripts), tmp_path / "s", live=False, out=TextSink())
    try:
        la.start()
        stop_s = la.stop()
        assert set(stop_s) == {"capture", "tracker"}
        assert stop_s["capture"] < stop_s["tracker"] < 2.0, stop_s
        assert la.exit_codes == {"capture": 0, "tracker": 0}
    finally:
        la.close()


def test_counts_add_up_over_a_nodes_restarts(tmp_path):
    """Stats of two processes of the same node (a restart between): the summary has their sum."""
    scripts = {"capture": WAIT_FOR_SIGTERM.format(name="capture")}
    config = config_for(tmp_path, scripts)
    la = scripted(scripts)(config, tmp_path / "s", live=False, out=TextSink())
    pub = None
    try:
        la.start()
        # stands in for the node's stats, with the record channel the launcher reads, as a node has
        pub = wire.Publisher(config.rig.endpoint("capture"), hwm=100, record=True)
        assert pub.wait_for_subscribers("stats.capture", 1, 10)
        for pid, published, errors in ((101, 10, 1), (202, 5, 0), (202, 7, 0)):
            pub.publish("stats.capture", {"name": "capture", "pid": pid, "uptime_s": 1.0, "rates": {},
                                          "counts": {"published": published, "processed": published, "errors": errors}, "figures": {}},
                        frame=-1, t={})
        assert wait_for(lambda: la._collect(20) or la.stats.get("capture", {}).get("counts", {}).get("published") == 7, 10)
        summary = la.finish(la.stop())
        assert summary["stages"]["capture"]["counts"] == {"published": 17, "processed": 17, "errors": 1}
    finally:
        if pub is not None:
            pub.close()
        la.stop()  # a failed wait leaves the node running: never leak it past the test
        la.close()


@pytest.mark.parametrize("stable_s, fails", [(float("inf"), True), (0.0, False)])
def test_a_node_that_ran_long_enough_counts_its_restarts_from_zero(tmp_path, monkeypatch, stable_s, fails):
    """restart_limit 1: a node that crashes twice in a row fails the rig; one that had run STABLE_S
    (here 0 s, so that no test waits a minute) before each crash is restarted every time."""
    monkeypatch.setattr(launcher_module, "STABLE_S", stable_s)
    scripts = {"capture": """
        ready()
        print("capture: ERROR: camera stalled", flush=True)
        sys.exit(1)
    """}
    out = TextSink()
    la = scripted(scripts)(config_for(tmp_path, scripts, restart_limit=1), tmp_path / "s", live=False, out=out)
    raised = []

    def start():
        try:
            la.start()
        except CommandError as exc:
            raised.append(exc)

    starter = threading.Thread(target=start)
    starter.start()
    try:
        assert wait_for(lambda: raised or sum(e["event"] == "restart" for e in la.events) >= 3, 30), out.text
    finally:
        la.request_stop()
        starter.join(10)
        la.stop()
        la.close()
    if fails:
        assert raised and la.failed_node == "capture"
        assert "restart limit 1 reached" in out.text
    else:
        assert not raised and la.failed_node is None, out.text
        assert "so its restarts count from zero" in out.text
        assert "restarting in 0.05 s (1/1)" in out.text  # the back-off starts again too


@pytest.mark.parametrize("when", ["while starting", "while running"])
def test_a_node_whose_config_is_wrong_is_not_restarted(tmp_path, when):
    """Exit status 78 (EX_CONFIG): every restart would fail the same way, so the rig stops at once,
    with the node's one-line reason, however many restarts the config allows."""
    before = "" if when == "while starting" else "signal.signal(signal.SIGTERM, on_sigterm)\nready()\ntime.sleep(0.2)\n"
    scripts = {
        "capture": before + "print('capture: error: sim camera: fish_length_px 4000 is too long for a tank of 1152x922 px', flush=True)\nsys.exit(78)\n",
        "tracker": WAIT_FOR_SIGTERM.format(name="tracker"),
    }
    out = TextSink()
    la = scripted(scripts)(config_for(tmp_path, scripts, restart_limit=5), tmp_path / "s", live=False, out=out)
    with pytest.raises(CommandError, match="node capture .*fish_length_px 4000 is too long"):
        run_launcher(la)
    assert la.failed_node == "capture"
    assert "the config is wrong, so it is not restarted" in out.text
    assert "restarting" not in out.text
    assert not any(e["event"] == "restart" for e in la.events)
    assert la.procs["tracker"].poll() is not None  # the others were stopped


class BrokenOutput(TextSink):
    """An output whose reader went away (``vfish sim | head``)."""

    def write(self, s):
        raise BrokenPipeError(32, "Broken pipe")


FLOOD = """
signal.signal(signal.SIGTERM, on_sigterm)
ready()
for i in range(3000):  # far more than a pipe holds
    print("capture: WARNING: camera hiccup %06d " % i + "x" * 60)
print("capture: INFO: finished logging", flush=True)
run_until_sigterm()
"""


@pytest.mark.parametrize("sink", ["session log", "output"])
def test_log_forwarding_survives_a_sink_that_fails(tmp_path, sink):
    """A full disk under the session log, or a closed output: every line of the node is still read
    (the node never blocks on its pipe and stops on SIGTERM), the lost lines are counted, the failure
    is reported once."""
    scripts = {"capture": FLOOD}
    out = BrokenOutput() if sink == "output" else TextSink()
    la = scripted(scripts)(config_for(tmp_path, scripts), tmp_path / "s", live=False, out=out)
    log = tmp_path / "s" / "logs"
    if sink == "session log":
        os.symlink("/dev/full", log / "capture.log")
        seen = lambda: out.text  # noqa: E731
    else:
        seen = lambda: (log / "capture.log").read_text() if (log / "capture.log").exists() else ""  # noqa: E731
    try:
        la.start()
        assert wait_for(lambda: "capture: INFO: finished logging" in seen(), 30), seen()[-500:]
        exit_s = la.stop()
        assert la.exit_codes == {"capture": 0} and exit_s["capture"] < 2.0  # it stopped: not killed
        summary = la.finish(exit_s)
        assert summary["lines_lost"][sink] >= 3001
        report = out.text if sink == "session log" else (log / "launcher.log").read_text()
        assert report.count(f"cannot write the {sink}") == 1, report
    finally:
        try:
            la.close()
        except OSError:  # the full disk again, as the session folder is closed
            assert sink == "session log"


def test_a_line_that_is_not_utf8_is_forwarded_and_so_is_the_rest(tmp_path):
    scripts = {"capture": """
        signal.signal(signal.SIGTERM, on_sigterm)
        ready()
        sys.stdout.buffer.write(b"capture: WARNING: device name \\xff\\xfe\\n")
        sys.stdout.buffer.flush()
        print("capture: INFO: still here", flush=True)
        run_until_sigterm()
    """}
    out = TextSink()
    la = scripted(scripts)(config_for(tmp_path, scripts), tmp_path / "s", live=False, out=out)
    try:
        la.start()
        assert wait_for(lambda: "capture: INFO: still here" in out.text, 30), out.text
        assert "capture: WARNING: device name \ufffd\ufffd" in out.text
        la.stop()
        assert la.exit_codes == {"capture": 0}
    finally:
        la.close()


@pytest.mark.parametrize("rig, error, match", [
    ({"runtime_dir": "{tmp}/a-file/run"}, CommandError, r"\[rig\] runtime_dir .*a-file/run: cannot create it"),
    ({"capture_endpoint": "tcp://192.168.1.20:5555"}, VfishError, "not on loopback"),
])
def test_a_failed_start_raises_its_own_error(tmp_path, rig, error, match):
    (tmp_path / "a-file").write_text("")
    rig = {k: v.format(tmp=tmp_path) for k, v in rig.items()}
    config = load_config(None, {"rig": {"runtime_dir": str(tmp_path / "run"), "nodes": ["capture"], **rig}})
    with pytest.raises(error, match=match):
        launch(config, tmp_path / "s", 1.0, live=False, out=TextSink())


def test_a_node_dies_with_the_launcher_even_when_a_thread_that_ended_started_it(tmp_path):
    """Nodes get SIGTERM when the launcher's process dies (PR_SET_PDEATHSIG), and not before: the
    kernel sends it when the *thread* that forked the child ends, so a node started from a thread
    that has since returned must still be running."""
    script = """
        import ctypes
        from rig.process import die_with_parent
        die_with_parent()  # as rig.nodes does when it starts
        got = ctypes.c_int(0)
        ctypes.CDLL(None).prctl(2, ctypes.byref(got), 0, 0, 0)  # PR_GET_PDEATHSIG
        print("pdeathsig %d" % got.value, flush=True)
        signal.signal(signal.SIGUSR1, lambda *a: print("pong", flush=True))
        while True:
            time.sleep(0.01)
    """
    lines = []
    node = type("ScriptNode", (NodeProcess,), {"command": lambda self: [sys.executable, "-c", PRELUDE + textwrap.dedent(script)]})(
        "capture", tmp_path / "config.toml", dict(os.environ), lambda name, line: lines.append(line))
    native = []
    starter = threading.Thread(target=lambda: (native.append(threading.get_native_id()), node.start()))
    starter.start()
    starter.join(30)
    try:
        assert node.proc is not None
        # the thread has exited: its parent-death signal, had it been tied to it, is queued by now
        assert wait_for(lambda: not Path(f"/proc/{os.getpid()}/task/{native[0]}").exists(), 10)
        assert wait_for(lambda: lines, 10) and lines[0] == f"pdeathsig {int(signal.SIGTERM)}", lines
        node.signal(signal.SIGUSR1)  # delivered after a SIGTERM queued before it: no pong if that killed it
        assert wait_for(lambda: "pong" in lines, 10), lines
        assert node.poll() is None
    finally:
        node.signal(signal.SIGKILL)
        node.proc.wait(10)
