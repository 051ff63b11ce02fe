"""``vfish bench NAME``: dispatch to the benchmark of each package (see :data:`rig.benchreport.BENCHES`)."""

from __future__ import annotations

import sys

from rig.benchreport import BENCHES
from rig.cli import dispatch


def main(argv=None) -> int:
    return dispatch("bench", BENCHES, sys.argv[1:] if argv is None else argv, [
        "usage: vfish bench {" + ",".join(BENCHES) + "} [options] [-o report.json]\n",
        "Every benchmark prints a table and, with -o, writes the JSON report of ARCHITECTURE.md.",
        "vfish bench NAME --help for the options of one benchmark.\n",
        "examples:\n  vfish bench latency --seconds 20 -o latency.json\n  vfish bench track --help",
    ])
