"""``vfish bench NAME``: dispatch to the benchmark of each package (see :data:`rig.benchreport.BENCHES`)."""

from __future__ import annotations

import importlib
import sys

from rig.benchreport import BENCHES


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: vfish bench {" + ",".join(BENCHES) + "} [options] [-o report.json]\n")
        print("Every benchmark prints a table and, with -o, writes the JSON report of ARCHITECTURE.md.")
        print("vfish bench NAME --help for the options of one benchmark.")
        return 0
    name = argv[0]
    if name not in BENCHES:
        print(f"vfish bench: unknown benchmark {name!r} (known: {', '.join(BENCHES)})", file=sys.stderr)
        return 2
    module, _, func = BENCHES[name].partition(":")
    try:
        target = getattr(importlib.import_module(module), func)
    except (ImportError, AttributeError) as exc:
        print(f"vfish bench {name}: not available in this installation ({exc})", file=sys.stderr)
        return 2
    return int(target(argv[1:]) or 0)
