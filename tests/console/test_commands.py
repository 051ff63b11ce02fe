"""The page's controls: only the known commands, with their known arguments, are ever sent."""

import pytest

from console import commands
from console.commands import Refused, parse


@pytest.mark.parametrize("body,expected", [
    ({"command": "behaviour", "args": {"name": "approach"}}, ("behaviour", {"name": "approach"})),
    ({"command": "behaviour", "args": {"name": "court", "display": "left"}}, ("behaviour", {"name": "court", "display": "left"})),
    ({"command": "record", "args": {"action": "start"}}, ("record", {"action": "start"})),
    ({"command": "record", "args": {"action": "stop"}}, ("record", {"action": "stop"})),
    ({"command": "mark", "args": {"label": "  fish bit the glass "}}, ("mark", {"label": "fish bit the glass"})),
    ({"command": "trial", "args": {"action": "start", "protocol": "examples/choice.toml"}},
     ("trial", {"action": "start", "protocol": "examples/choice.toml"})),
    ({"command": "trial", "args": {"action": "stop"}}, ("trial", {"action": "stop"})),
])
def test_known_commands(body, expected):
    assert parse(body, displays=("left", "right")) == expected


@pytest.mark.parametrize("body,match", [
    ("behaviour approach", r"expected a JSON object \{command, args\}"),
    ({"command": "shell", "args": {"cmd": "rm -rf /"}}, r"unknown command 'shell' \(known: behaviour, record, mark, trial\)"),
    ({"args": {}}, r"unknown command 'None'"),
    ({"command": "behaviour", "args": "approach"}, r"behaviour: args: expected a map"),
    ({"command": "behaviour", "args": {}}, r"behaviour: name: expected text"),
    ({"command": "behaviour", "args": {"name": "a; rm"}}, r"behaviour: 'a; rm' is not a behaviour name"),
    ({"command": "behaviour", "args": {"name": "court", "display": "middle"}}, r"behaviour: unknown display 'middle' \(displays: left, right\)"),
    ({"command": "behaviour", "args": {"name": "court", "topic": "stats"}}, r"behaviour: unknown argument 'topic' \(known: name, display\)"),
    ({"command": "record", "args": {"action": "pause"}}, r"record: action: expected start or stop"),
    ({"command": "mark", "args": {"label": "two\nlines"}}, r"mark: label: expected one line of at most 200 printable characters"),
    ({"command": "mark", "args": {"label": "x" * 201}}, r"mark: label: expected one line"),
    ({"command": "mark", "args": {"label": 3}}, r"mark: label: expected text"),
    ({"command": "trial", "args": {"action": "start"}}, r"trial: protocol: expected text"),
    ({"command": "trial", "args": {"action": "stop", "protocol": "p.toml"}}, r"trial stop: takes no protocol"),
    ({"command": "trial", "args": {"action": "run"}}, r"trial: action: expected start or stop"),
])
def test_anything_else_is_refused(body, match):
    with pytest.raises(Refused, match=match):
        parse(body, displays=("left", "right"))


def test_a_node_answer_as_the_page_shows_it():
    from rig.control import Answer

    assert commands.as_answer(Answer(True, "", "animator")) == {"ok": True, "answer": "accepted by animator", "node": "animator"}
    assert commands.as_answer(Answer(False, "no recording configured", "capture")) == {
        "ok": False, "answer": "refused by capture: no recording configured", "node": "capture"}


def test_no_rig_is_an_answer_too(tmp_path):
    from rig.config import load_config

    config = load_config(None, {"rig": {"runtime_dir": str(tmp_path)}})
    answer = commands.send(config, "mark", {"label": "x"}, wait_s=0.2)
    assert answer["ok"] is False and "no running rig listens" in answer["answer"]
