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
}


def node_available(name: str) -> bool:
    module = NODES[name].partition(":")[0]
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def node_main(argv=None) -> int:
    from rig.cli import dispatch

    return dispatch("node", NODES, sys.argv[1:] if argv is None else argv, [
        "usage: vfish node NAME --config F\n\nRun one node of the rig in the foreground until SIGTERM/SIGINT.\n",
        "nodes: " + ", ".join(NODES),
        "vfish node NAME --help for a node's options.",
    ])


if __name__ == "__main__":
    sys.exit(node_main())
