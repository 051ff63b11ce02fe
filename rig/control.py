"""``vfish control behaviour NAME``: switch the virtual fish's behaviour on a running rig.

Publishes one ``control.behaviour`` message on ``[rig] control_endpoint``; every node subscribed to it
(the animator acts on it; the launcher records it in the session's ``control.csv``) receives it.
"""

from __future__ import annotations

import argparse

from rig import wire
from rig.cli import examples, positive
from rig.config import load_config
from rig.errors import CommandError


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish control", description="Send a command to the nodes of a running rig.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="behaviour")
    b = sub.add_parser("behaviour", help="switch the virtual fish's behaviour (cruise, approach, follow, court, avoid, playback, static, hover)")
    b.add_argument("name", help="behaviour name")
    b.add_argument("--config", help="the running rig's config TOML (for its control endpoint)")
    b.add_argument("--wait", type=positive(float, zero=True), default=3.0, help="how long to wait for the nodes to be reachable (s)")
    examples(parser, "vfish control behaviour court --config /etc/vfish/rig.toml")
    args = parser.parse_args(argv)
    config = load_config(args.config)
    reached = wire.send_control(config.rig.endpoint("control"), "behaviour", {"name": args.name}, wait_s=args.wait,
                                allow_remote=config.rig.allow_remote)
    if reached == 0:
        raise CommandError(f"no running rig listens on {config.rig.endpoint('control')} (is it running with this config?)")
    print(f"behaviour {args.name}: sent to {reached} subscriber(s)")
    return 0
