"""``vfish config show|check [F]``: print the effective config, or validate a config file."""

from __future__ import annotations

import argparse

from rig.cli import examples
from rig.config import load_config


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish config", description="Show the effective rig config or check a config file.")
    sub = parser.add_subparsers(dest="action", required=True, metavar="show|check")
    show = sub.add_parser("show", help="print the effective config (every key, defaults filled in) as TOML")
    show.add_argument("file", nargs="?", help="config TOML (default: every default)")
    show.add_argument("--help-lines", action="store_true", help="precede every key with its help text and range")
    check = sub.add_parser("check", help="validate a config file: unknown keys, wrong types, values out of range, "
                           "settings the nodes cannot work with (a sim fish too long for its frame)")
    check.add_argument("file", help="config TOML")
    examples(parser, "vfish config show --help-lines > rig.toml   every key with its help, to edit",
             "vfish config check rig.toml")
    args = parser.parse_args(argv)
    config = load_config(args.file)
    if args.action == "show":
        print(config.to_toml(with_help=args.help_lines), end="")
    else:
        from rig.nodes import check_nodes

        check_nodes(config, source=args.file)
        print(f"{args.file}: ok")
    return 0
