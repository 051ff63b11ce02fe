"""``vfish status``: live stats of a running rig, refreshed in place.

Subscribes to every node's ``stats.*`` and shows, per node: up or down (no stats for 3 intervals),
rate, skipped, errors, latency p50/p99 over the last seconds, the camera's drops, restarts of the
upstream, and node-specific figures such as disk left for the recording.
"""

from __future__ import annotations

import argparse
import sys
import time

from rig import wire
from rig.cli import positive
from rig.config import load_config
from rig.node import nodes_in_run


def format_table(stats: dict, seen: dict, now: float, interval: float, nodes) -> str:
    lines = [f"{'node':<14}{'state':<7}{'rate/s':>8}{'skipped':>9}{'errors':>8}{'p50 ms':>9}{'p99 ms':>9}  other"]
    # a node kind with named instances (display.left, display.right) has a row per instance
    rows = []
    for node in nodes:
        rows += sorted(n for n in stats if n.partition(".")[0] == node and n != node) or [node]
    for name in rows:
        s = stats.get(name)
        up = s is not None and now - seen.get(name, 0) < 3 * interval
        if s is None:
            lines.append(f"{name:<14}{'down':<7}")
            continue
        c, f = s["counts"], s["figures"]
        lat = f.get("latency_ms", {})
        other = []
        for key in ("camera_dropped", "lost", "missed", "disk_free_mb", "record_dropped", "behaviour"):
            if key in f:
                other.append(f"{key}={f[key]}")
        other += [f"{k}={v}" for k, v in f.items() if k.startswith("behaviour.")]  # one per display
        p50 = f"{lat['p50']:9.2f}" if lat.get("n") else f"{'-':>9}"
        p99 = f"{lat['p99']:9.2f}" if lat.get("n") else f"{'-':>9}"
        lines.append(f"{name:<14}{'up' if up else 'down':<7}{s['rates'].get('processed_hz', 0):8.1f}{c.get('skipped', 0):9d}"
                     f"{c.get('errors', 0) + c.get('errors_wire', 0):8d}{p50}{p99}  {' '.join(other)}")
    return "\n".join(lines)


def no_rig_message(config, nodes, waited_s: float) -> str:
    """What ``vfish status`` says when no node of the rig answered: where it listened, and for how long."""
    endpoints = [config.rig.endpoint(n) for n in nodes]
    where = config.rig.resolved_runtime_dir()
    if all(e.startswith(f"ipc://{where}/") for e in endpoints):
        place = f"in the runtime directory {where}"
    else:
        place = "on " + ", ".join(endpoints)
    return (f"no rig is running: no stats from {', '.join(nodes)} within {waited_s:g} s {place}; "
            "is it running with this config (--config)?")


EXAMPLES = """examples:
  vfish status --config /etc/vfish/rig.toml          refreshed in place until Ctrl-C
  vfish status --config rig.toml --once --wait 5     one table after listening 5 s (exit 1: no rig)"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish status", description="Live stats of a running rig, refreshed in place (Ctrl-C to quit).",
                                     epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", help="the running rig's config TOML (for its endpoints; the one `vfish systemd install` "
                                         "wrote, for a rig under systemd)")
    parser.add_argument("--once", action="store_true", help="print one table after --wait seconds and exit")
    parser.add_argument("--wait", type=positive(float, zero=True), default=2.5,
                        help="how long to listen for the first stats before saying no rig is running; with --once, "
                             "how long to listen before the table (s, default 2.5)")
    args = parser.parse_args(argv)
    config = load_config(args.config)
    nodes = nodes_in_run(config)
    sub = wire.Collector([config.rig.endpoint(n) for n in nodes], ["stats."], allow_remote=config.rig.allow_remote)
    stats, seen = {}, {}
    interval = config.rig.stats_interval_s
    interactive = sys.stdout.isatty() and not args.once
    start = time.monotonic()
    last = 0.0
    try:
        while True:
            for msg in sub.receive_waiting(timeout_ms=100):
                stats[msg.header["name"]] = msg.header
                seen[msg.header["name"]] = time.monotonic()
            now = time.monotonic()
            if not stats:
                if now - start >= args.wait:  # nothing answered: say so once, not a table of "down" forever
                    print(f"vfish status: {no_rig_message(config, nodes, args.wait)}", file=sys.stderr)
                    return 1
                continue
            if args.once:
                if now - start >= args.wait:
                    print(format_table(stats, seen, now, interval, nodes))
                    return 0
                continue
            if now - last >= interval:
                last = now
                table = format_table(stats, seen, now, interval, nodes)
                if interactive:
                    sys.stdout.write("\033[H\033[J" + table + "\n")
                else:
                    print(table + "\n")
                sys.stdout.flush()
    except KeyboardInterrupt:
        return 0
    finally:
        sub.close()
