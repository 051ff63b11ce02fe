"""The page's controls: the only commands the console sends, checked before anything is sent.

The page posts ``{"command": NAME, "args": {...}}``; :func:`parse` turns it into one of the known
commands of the ``control`` topic, or refuses it with a reason (:class:`Refused`). Nothing else can be
sent: no free-form topic, no unknown argument, no shell. :func:`send` hands a checked command to the
rig's control sender (:mod:`rig.control`, which checks it against the rig too: the behaviour names, the
protocol file) and returns the target node's answer as the page shows it.

======================  ==========================================  =====================================
page command            args                                        control message
======================  ==========================================  =====================================
``behaviour``           ``name``, ``display`` (one of the rig's)     ``behaviour`` name [display]
``record``              ``action``: ``start`` or ``stop``           ``record`` start|stop
``mark``                ``label`` (one line, at most 200 chars)     ``mark`` label
``trial``               ``action`` ``start`` + ``protocol`` | stop  ``trial`` start PROTOCOL | stop
======================  ==========================================  =====================================
"""

from __future__ import annotations

import re

from rig.errors import VfishError

COMMANDS = ("behaviour", "record", "mark", "trial")
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,31}")
MAX_LABEL = 200


class Refused(VfishError):
    """A command the console will not send; the message says why."""


def _only(args: dict, allowed, command: str) -> None:
    extra = sorted(set(args) - set(allowed))
    if extra:
        raise Refused(f"{command}: unknown argument {extra[0]!r} (known: {', '.join(allowed) or 'none'})")


def _text(args: dict, key: str, command: str) -> str:
    value = args.get(key)
    if not isinstance(value, str) or not value.strip():
        raise Refused(f"{command}: {key}: expected text")
    return value.strip()


def parse(body, displays=("main",)) -> tuple[str, dict]:
    """Check a command from the page; returns ``(command, args)`` as the control topic carries them.

    Parameters
    ----------
    body : dict
        ``{"command": NAME, "args": {...}}`` as the page posts it.
    displays : sequence of str
        The rig's display names (``[rig] displays``).

    Raises
    ------
    Refused
        Anything but a known command with its known arguments.
    """
    if not isinstance(body, dict):
        raise Refused("expected a JSON object {command, args}")
    command = body.get("command")
    args = body.get("args", {})
    if command not in COMMANDS:
        raise Refused(f"unknown command {str(command)[:40]!r} (known: {', '.join(COMMANDS)})")
    if not isinstance(args, dict):
        raise Refused(f"{command}: args: expected a map")
    if command == "behaviour":
        _only(args, ("name", "display"), command)
        name = _text(args, "name", command)
        if not _NAME.fullmatch(name):
            raise Refused(f"behaviour: {name[:40]!r} is not a behaviour name")
        out = {"name": name}
        if args.get("display") is not None:
            display = _text(args, "display", command)
            if display not in displays:
                raise Refused(f"behaviour: unknown display {display[:40]!r} (displays: {', '.join(displays)})")
            out["display"] = display
        return command, out
    if command == "record":
        _only(args, ("action",), command)
        action = args.get("action")
        if action not in ("start", "stop"):
            raise Refused("record: action: expected start or stop")
        return command, {"action": action}
    if command == "mark":
        _only(args, ("label",), command)
        label = _text(args, "label", command)
        if len(label) > MAX_LABEL or any(not c.isprintable() for c in label):
            raise Refused(f"mark: label: expected one line of at most {MAX_LABEL} printable characters")
        return command, {"label": label}
    _only(args, ("action", "protocol"), command)
    action = args.get("action")
    if action == "stop":
        if args.get("protocol"):
            raise Refused("trial stop: takes no protocol")
        return command, {"action": "stop"}
    if action != "start":
        raise Refused("trial: action: expected start or stop")
    protocol = _text(args, "protocol", command)
    if "\n" in protocol or len(protocol) > 4096:
        raise Refused("trial start: protocol: expected a file path")
    return command, {"action": "start", "protocol": protocol}


def send(config, command: str, args: dict, wait_s: float | None = None) -> dict:
    """Send a checked command through the rig's control sender (:func:`rig.control.send_command`, which
    checks it again against the rig) and wait for the target node's answer (``wait_s``; default as
    ``vfish control``: 10 s for ``record``, whose start measures the machine first, else 5 s).

    Returns ``{"command", "args", "ok", "answer", "node"}``: ``ok`` True when the node accepted it,
    False when it or the sender refused it or no answer came; ``answer`` the reason, or what happened.
    """
    from rig import control

    if wait_s is None:
        wait_s = control.RECORD_WAIT_S if command == "record" else 5.0
    try:
        answer = control.send_command(config, command, args, wait_s=wait_s)
    except VfishError as exc:  # refused before sending, or no answer in time
        return {"command": command, "args": args, "ok": False, "answer": str(exc), "node": None}
    return {"command": command, "args": args, **as_answer(answer)}


def as_answer(answer) -> dict:
    """A node's :class:`rig.control.Answer` as the page shows it: ``ok``, ``answer`` (its reason, or
    accepted/refused by the node), ``node``."""
    verdict = "accepted" if answer.accepted else "refused"
    text = f"{verdict} by {answer.node}" + (f": {answer.reason}" if answer.reason else "")
    return {"ok": bool(answer.accepted), "answer": text, "node": answer.node}
