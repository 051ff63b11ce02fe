"""``vfish node NAME``: run one node of the rig (what a systemd unit runs)."""

from __future__ import annotations

import importlib
import importlib.util
import sys

#: node name -> "module:main"
NODES = {
    "capture": "capture.node:main",
    "tracker": "tracker.node:main",
    "animator": "animator.node:main",
    "display": "display.node:main",
    "session": "rig.session_node:main",  # the session recorder of a rig under systemd
    "console": "console.node:main",
    "trials": "trials.node:main",
}


def node_available(name: str) -> bool:
    """Whether node ``name`` (``display.NAME`` is a display node) is in this installation."""
    module = NODES[name.partition(".")[0]].partition(":")[0]
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def check_nodes(config, names=None, source=None) -> None:
    """Run each node's ``check(config)`` (where its module has one) for ``names`` (default: ``[rig]
    nodes`` that exist in this installation): what no node could work with, found before anything
    starts (a sim fish too long for its frame, a motion file that is not there).

    Raises
    ------
    ConfigError
        The first node's complaint, after ``source`` (the config file's name) when given.
    """
    from rig.config import ConfigError

    if names is None:
        names = [n for n in config.rig.nodes if n in NODES and node_available(n)]
        if config.console.enabled and node_available("console"):  # [console] enabled, or --console
            names.append("console")
    for name in names:
        check = getattr(importlib.import_module(NODES[name].partition(":")[0]), "check", None)
        if check is None:
            continue
        try:
            check(config)
        except ConfigError as exc:
            if source is None:
                raise
            raise ConfigError(f"{source}: {exc}") from None


def console_url(config) -> str:
    """The URL of the console's page with its token, which the console package makes and keeps."""
    return getattr(importlib.import_module("console.token"), "url_for")(config)


def node_main(argv=None) -> int:
    from rig.cli import dispatch

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0].startswith("display."):  # display.NAME: the display node for display NAME
        argv = ["display", "--display", argv[0].partition(".")[2], *argv[1:]]
    return dispatch("node", NODES, argv, [
        "usage: vfish node NAME --config F\n\nRun one node of the rig in the foreground until SIGTERM/SIGINT.\n",
        "nodes: " + ", ".join(NODES),
        "vfish node NAME --help for a node's options.",
    ])


if __name__ == "__main__":
    from rig.process import die_with_parent

    die_with_parent()  # started by a launcher: die with it
    sys.exit(node_main())
