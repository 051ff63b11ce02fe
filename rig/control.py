"""``vfish control``: a command to one node of a running rig, and its answer.

The control contract (ARCHITECTURE.md): every command names its target, the node that carries it out,
and gets an answer, accepted or refused with a reason, which the sender shows.

- Request: ``control.<command>`` on ``[rig] control_endpoint``, header ``command``, ``args``, ``target``
  (a node name: ``animator``, ``capture``, ``trials``; a display is named in ``args``), and ``id``.
- Answer: ``answer.<command>`` on the target node's own endpoint, header ``id``, ``node``, ``command``,
  ``accepted`` (true or false) and ``reason`` (what it did, or why not). Nodes other than the target
  stay silent (:meth:`rig.node.NodeRuntime.handle_control`).

Commands (:data:`TARGETS`): ``behaviour B [--display NAME]`` (the animator: the virtual fish of every
display, or of one), ``record start [DIR] | stop`` (capture: into DIR, else ``[record] dir``, under the
launcher the session's ``recording/``; refused in one line where the disk or this machine cannot hold the
recording, as at a start with ``[record] enabled``), ``mark LABEL`` (capture: logged with its newest
camera frame, and in the session's control.csv), ``trial start PROTOCOL | stop`` (the trials node).
Each is checked here before it is sent (:func:`check_command`). The trials node also sends ``show``
(the animator: what a display shows, by stimulus) and ``look`` (target ``display.NAME``: the look it
draws, :meth:`display.node.DisplayNode.switch_look`); these have no command line. Exit status 0 accepted, 2 refused (or
refused here), 1 no answer within ``--wait`` seconds.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from rig import wire
from rig.cli import examples, positive
from rig.config import load_config
from rig.errors import CommandError

#: command -> the node that carries it out
TARGETS = {"behaviour": "animator", "show": "animator", "record": "capture", "mark": "capture", "trial": "trials"}
#: the longest mark label (characters)
MARK_MAX = 200
#: how long ``vfish control record`` waits for its answer by default (s): a start measures the codec
#: and the disk first, a stop drains the recorder's queue
RECORD_WAIT_S = 10.0


class Refused(CommandError):
    """A command refused, here before sending or by its target node; the message says why."""


class NoAnswer(CommandError):
    """No answer from the target node within the wait."""


@dataclass
class Answer:
    """A node's answer: ``accepted``, ``reason`` (what it did, or why not), and which ``node``."""

    accepted: bool
    reason: str
    node: str

    @property
    def ok(self) -> bool:
        return self.accepted


def check_command(config, command: str, args: dict) -> str:
    """Check a command before it is sent; returns its target node. Raises :class:`Refused` (one line)."""
    target = TARGETS.get(command)
    if target is None:
        raise Refused(f"unknown command {command!r} (known: {', '.join(c for c in TARGETS if c != 'show')})")
    if target not in config.rig.nodes:
        raise Refused(f"{command}: this rig has no {target} node ([rig] nodes: {', '.join(config.rig.nodes)})")
    if command == "behaviour":
        behaviours = list(getattr(importlib.import_module("animator.config"), "BEHAVIOURS"))
        name = args.get("name")
        if name not in behaviours + ["auto"]:
            raise Refused(f"behaviour {name!r}: unknown (known: {', '.join(behaviours)}, auto)")
        display = args.get("display")
        if display is not None and display not in config.rig.displays:
            raise Refused(f"--display {display!r}: not one of [rig] displays ({', '.join(config.rig.displays)})")
    elif command == "record":
        action, folder = args.get("action"), args.get("dir")
        if action not in ("start", "stop"):
            raise Refused(f"record {action!r}: expected start [DIR] or stop")
        if folder is not None:
            if action != "start" or not isinstance(folder, str) or not folder.strip():
                raise Refused("record: a folder goes with record start only")
            path = Path(folder).expanduser().resolve()
            if path.exists() and not path.is_dir():
                raise Refused(f"record start: {folder}: not a folder")
            args["dir"] = str(path)  # the capture node runs elsewhere: its working folder is not ours
    elif command == "mark":
        label = args.get("label", "")
        if not isinstance(label, str) or not label.strip() or "\n" in label or len(label) > MARK_MAX:
            raise Refused(f"mark: expected a label of one line, 1 to {MARK_MAX} characters")
    elif command == "trial":
        action = args.get("action")
        if action == "start":
            protocol = args.get("protocol", "")
            load = getattr(importlib.import_module("trials.protocol"), "load_protocol")
            try:
                load(protocol)
            except ValueError as exc:
                raise Refused(f"trial start: {exc}") from None
            args["protocol"] = str(Path(protocol).resolve())
        elif action != "stop":
            raise Refused(f"trial {action!r}: expected start PROTOCOL or stop")
    return target


def send_command(config, command: str, args: dict, wait_s: float = 3.0, target: str | None = None) -> Answer:
    """Check ``command``, send it to its target node and wait up to ``wait_s`` for the answer.

    Raises
    ------
    Refused
        Refused here (:func:`check_command`); a refusal by the node is an :class:`Answer`.
    NoAnswer
        No node took the command (no rig listens), or the target did not answer in time.
    """
    args = dict(args)
    target = target or check_command(config, command, args)
    rig = config.rig
    endpoints = [rig.endpoint(n) for n in rig.nodes if not n.startswith("display")]
    if rig.endpoint(target) not in endpoints:  # a display (display.NAME) answers on its own endpoint
        endpoints.append(rig.endpoint(target))
    answers = wire.Collector(endpoints, ["answer."], allow_remote=rig.allow_remote)
    try:
        ident = uuid.uuid4().hex[:12]
        t0 = time.monotonic()
        reached = wire.send_control(rig.endpoint("control"), command, args, wait_s=wait_s, allow_remote=rig.allow_remote,
                                    extra={"target": target, "id": ident})
        if reached == 0:
            raise NoAnswer(f"no running rig listens on {rig.endpoint('control')} (is it running with this config?)")
        deadline = t0 + max(wait_s, 0.5)
        while True:
            for msg in answers.receive_waiting(timeout_ms=50):
                h = msg.header
                if h.get("id") == ident:
                    return Answer(bool(h.get("accepted")), str(h.get("reason", "")), str(h.get("node", target)))
            if time.monotonic() >= deadline:
                raise NoAnswer(f"{command}: no answer from the {target} node within {wait_s:g} s (is it running?)")
    finally:
        answers.close()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish control", description="Send a command to a node of a running rig and "
                                     "show its answer: exit 0 accepted, 2 refused, 1 no answer within --wait.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="behaviour|record|mark|trial")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--config", help="the running rig's config TOML (for its endpoints)")
    common.add_argument("--wait", type=positive(float, zero=True), help="how long to wait for the answer (s, default 3; record: "
                        f"{RECORD_WAIT_S:g}, as a start measures what this machine can record first)")
    b = sub.add_parser("behaviour", parents=[common], help="switch the virtual fish's behaviour (cruise, approach, follow, court, avoid, playback, static, hover, auto)")
    b.add_argument("name", help="behaviour name")
    b.add_argument("--display", help="only the virtual fish of this display ([rig] displays; default: every display)")
    r = sub.add_parser("record", parents=[common], help="start the recording of the camera (into DIR; default [record] dir, "
                       "under vfish sim/run the session's recording/) or stop it")
    r.add_argument("action", choices=["start", "stop"])
    r.add_argument("dir", nargs="?", metavar="DIR", help="record start: the folder the recording goes into")
    m = sub.add_parser("mark", parents=[common], help="mark this moment in the session (control.csv, the capture log)")
    m.add_argument("label", help="what happened (one line)")
    t = sub.add_parser("trial", parents=[common], help="start a trial of a protocol on the trials node, or stop it")
    t.add_argument("action", choices=["start", "stop"])
    t.add_argument("protocol", nargs="?", help="trial start: the protocol file")
    examples(parser, "vfish control behaviour court --config /etc/vfish/rig.toml",
             "vfish control behaviour static --display left", "vfish control record start",
             "vfish control record start /data/fish07/recording", "vfish control record stop", "vfish control mark 'fish startled'",
             "vfish control trial start protocol.toml", "vfish control trial stop")
    args = parser.parse_args(argv)
    config = load_config(args.config)
    if args.command == "behaviour":
        payload = {"name": args.name, **({"display": args.display} if args.display else {})}
        what = f"behaviour {args.name}" + (f" on display {args.display}" if args.display else "")
    elif args.command == "record":
        if args.dir and args.action == "stop":
            raise Refused("record stop: takes no folder")
        payload, what = {"action": args.action, **({"dir": args.dir} if args.dir else {})}, f"record {args.action}"
    elif args.command == "mark":
        payload, what = {"label": args.label}, f"mark {args.label!r}"
    else:
        if args.action == "start" and not args.protocol:
            raise Refused("trial start: give the protocol file")
        payload = {"action": args.action, **({"protocol": args.protocol} if args.action == "start" else {})}
        what = f"trial {args.action}"
    try:
        wait = args.wait if args.wait is not None else RECORD_WAIT_S if args.command == "record" else 3.0
        answer = send_command(config, args.command, payload, wait_s=wait)
    except NoAnswer as exc:
        print(f"vfish control: {exc}", file=sys.stderr, flush=True)
        return 1
    if not answer.accepted:
        raise Refused(f"{what}: refused by {answer.node}: {answer.reason}")
    print(f"{what}: accepted by {answer.node}" + (f": {answer.reason}" if answer.reason else ""))
    return 0
