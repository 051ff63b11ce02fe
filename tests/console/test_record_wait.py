"""console.commands.send waits for a record answer as long as ``vfish control record`` does."""

from __future__ import annotations

from console import commands
from rig import control


def test_a_record_start_waits_as_vfish_control_does(monkeypatch):
    waits = {}

    def fake_send(config, command, args, wait_s=3.0, target=None):
        waits[command] = wait_s
        return control.Answer(True, "done", "capture")

    monkeypatch.setattr(control, "send_command", fake_send)
    assert commands.send(None, "record", {"action": "start"})["answer"] == "accepted by capture: done"
    commands.send(None, "behaviour", {"name": "court"})
    commands.send(None, "mark", {"label": "x"}, wait_s=2.0)
    assert waits == {"record": 10.0, "behaviour": 5.0, "mark": 2.0} and control.RECORD_WAIT_S == 10.0
