"""rig.control and the answers of rig.node: every command names its target and gets an answer."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from rig.config import load_config
from rig.control import NoAnswer, Refused, check_command, send_command
from rig.node import NodeRuntime

PROTOCOL = """
[stimulus.a]
kind = "static"
[[phase]]
seconds = 1
show = { left = "a" }
"""


def cfg(tmp_path, **rig):
    return load_config(None, {"rig": {"runtime_dir": str(tmp_path), "ready_timeout_s": 5.0, "stats_interval_s": 0.1, **rig}})


class Serving:
    """A node runtime in a thread, doing its housekeeping (commands) until stopped."""

    def __init__(self, name, config, **handlers):
        self.rt = NodeRuntime(name, config, install_signals=False)
        self.rt.control_handlers.update(handlers)
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self):
        while not self.rt.stop.is_set():
            self.rt.housekeeping()
            self.rt.stop.wait(0.01)

    def __enter__(self):
        self.thread.start()
        return self.rt

    def __exit__(self, *exc):
        self.rt.stop.set()
        self.thread.join(5)
        self.rt.close()


def test_commands_are_checked_before_they_are_sent(tmp_path):
    config = cfg(tmp_path)
    assert check_command(config, "behaviour", {"name": "court"}) == "animator"
    assert check_command(config, "mark", {"label": "fish startled"}) == "capture"
    with pytest.raises(Refused, match=r"behaviour 'nonsense': unknown \(known: cruise"):
        check_command(config, "behaviour", {"name": "nonsense"})
    with pytest.raises(Refused, match=r"--display 'left': not one of \[rig\] displays \(main\)"):
        check_command(config, "behaviour", {"name": "court", "display": "left"})
    with pytest.raises(Refused, match=r"trial: this rig has no trials node"):
        check_command(config, "trial", {"action": "stop"})
    with pytest.raises(Refused, match=r"mark: expected a label of one line"):
        check_command(config, "mark", {"label": "two\nlines"})
    with pytest.raises(Refused, match=r"record 'pause': expected start \[DIR\] or stop"):
        check_command(config, "record", {"action": "pause"})
    with pytest.raises(Refused, match=r"record: a folder goes with record start only"):
        check_command(config, "record", {"action": "stop", "dir": "rec"})
    (tmp_path / "a_file").write_text("")
    with pytest.raises(Refused, match=r"record start: .*a_file: not a folder"):
        check_command(config, "record", {"action": "start", "dir": str(tmp_path / "a_file")})
    args = {"action": "start", "dir": "rec"}  # the capture node's working folder is not the sender's
    assert check_command(config, "record", args) == "capture" and args["dir"] == str(Path("rec").resolve())
    with pytest.raises(Refused, match=r"unknown command 'fly'"):
        check_command(config, "fly", {})


def test_a_trial_start_needs_a_protocol_that_parses(tmp_path):
    config = cfg(tmp_path, nodes=["capture", "tracker", "animator", "display", "trials"])
    bad = tmp_path / "p.toml"
    bad.write_text("[[phase]]\nseconds = -1\n")
    with pytest.raises(Refused, match=r"trial start: .*p.toml: \[\[phase\]\] 1 seconds: expected a positive number"):
        check_command(config, "trial", {"action": "start", "protocol": str(bad)})
    good = tmp_path / "good.toml"
    good.write_text(PROTOCOL.replace("left", "left") + '\n[protocol]\ndisplays = ["left"]\n')
    args = {"action": "start", "protocol": str(good)}
    assert check_command(config, "trial", args) == "trials"


def test_the_target_answers_accepted_or_refused(tmp_path):
    config = cfg(tmp_path)
    switched = []

    def behaviour(name, display=None):
        if name == "avoid":
            raise ValueError("avoid needs a live fish")
        switched.append((name, display))
        return f"now {name}"

    with Serving("animator", config, behaviour=behaviour), Serving("capture", config):
        answer = send_command(config, "behaviour", {"name": "court"}, wait_s=5)
        assert (answer.accepted, answer.reason, answer.node) == (True, "now court", "animator")
        assert switched == [("court", None)]
        answer = send_command(config, "behaviour", {"name": "avoid"}, wait_s=5)
        assert (answer.accepted, answer.reason) == (False, "avoid needs a live fish")
        answer = send_command(config, "record", {"action": "start"}, wait_s=5)
        assert not answer.accepted and answer.node == "capture" and "has no command 'record'" in answer.reason
        answer = send_command(config, "mark", {"label": "door opened"}, wait_s=5)
        assert answer.accepted and answer.reason == "marked at camera frame -1"
    assert switched == [("court", None)]  # the capture node never acted on the behaviour


def test_a_command_for_another_node_is_left_alone(tmp_path):
    config = cfg(tmp_path)
    calls = []
    with Serving("capture", config, behaviour=lambda name, display=None: calls.append(name)):
        with pytest.raises(NoAnswer, match="no answer from the animator node within 0.5 s"):
            send_command(config, "behaviour", {"name": "court"}, wait_s=0.5)
    assert calls == []


def test_exit_status_accepted_refused_no_answer(tmp_path, capsys):
    from rig.cli import main as vfish

    config = cfg(tmp_path)
    path = tmp_path / "rig.toml"
    path.write_text(f'[rig]\nruntime_dir = "{tmp_path}"\n')
    with Serving("animator", config, behaviour=lambda name, display=None: None):
        assert vfish(["control", "behaviour", "court", "--config", str(path), "--wait", "5"]) == 0
        assert "behaviour court: accepted by animator" in capsys.readouterr().out
    with Serving("animator", config):  # an animator without the command
        assert vfish(["control", "behaviour", "court", "--config", str(path), "--wait", "5"]) == 2
        assert "behaviour court: refused by animator: animator has no command 'behaviour'" in capsys.readouterr().err
    assert vfish(["control", "behaviour", "nonsense", "--config", str(path)]) == 2  # refused before sending
    assert vfish(["control", "mark", "nobody there", "--config", str(path), "--wait", "0.3"]) == 1
    assert "no running rig listens" in capsys.readouterr().err
