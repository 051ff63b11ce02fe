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
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: vfish node NAME --config F\n\nRun one node of the rig in the foreground until SIGTERM/SIGINT.\n")
        print("nodes: " + ", ".join(NODES))
        print("vfish node NAME --help for a node's options.")
        return 0
    name = argv[0]
    if name not in NODES:
        print(f"vfish node: unknown node {name!r} (known: {', '.join(NODES)})", file=sys.stderr)
        return 2
    module, _, func = NODES[name].partition(":")
    try:
        target = getattr(importlib.import_module(module), func)
    except ImportError as exc:
        print(f"vfish node {name}: not available in this installation ({exc})", file=sys.stderr)
        return 2
    return int(target(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(node_main())
