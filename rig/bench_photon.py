"""``vfish bench photon --display NAME``: exposure -> light on the monitor, measured by a photodiode.

The display draws its marker (``[display] marker``: a corner square that turns white and black in turn
with each new stimulus); a photodiode taped over it feeds the trigger box, which timestamps each edge
on the camera's clock (:mod:`capture.photodiode`). Each edge is paired with the flip it saw: the latest
``shown.NAME`` at or before it whose marker turned to the edge's level, not used before, at most
:data:`MAX_LAG_S` earlier. Figures, one per paired refresh (ms):

- ``photon``: the exposure of the camera frame the stimulus descends from -> the edge;
- ``panel_lag``: ``t.shown`` -> the edge, the monitor's own lag.

On the sim (no ``--config``, or one whose camera is the sim) the rig runs with the simulated trigger
box, the display headless, and the box sees the marker's flips ``[sim] panel_lag_ms`` after
``t.shown``: the code path is tested end to end and ``panel_lag`` comes back as that setting. On a rig
(a config with a real camera and ``[capture] trigger = "serial"``) it is the lab's latency self-test.
"""

from __future__ import annotations

import argparse
import bisect
import tempfile
from pathlib import Path

import numpy as np

from rig.bench_tap import Tap
from rig.benchreport import BenchReport
from rig.cli import frame_size, positive
from rig.config import ConfigError, load_config
from rig.errors import CommandError

#: an edge more than this long after every unused flip of its level is left unpaired (s)
MAX_LAG_S = 0.25


def flips(shown, display: str) -> list[dict]:
    """The refreshes of ``shown.DISPLAY`` at which the marker changed level (the first refresh is none)."""
    out, last = [], None
    for rec in shown:
        if rec["topic"] != f"shown.{display}" or rec.get("marker") is None:
            continue
        if last is not None and rec["marker"] != last:
            out.append(rec)
        last = rec["marker"]
    return out


def pair_edges(flip_records, edges) -> tuple[list[tuple[dict, int]], int]:
    """Each edge ``(level, t_ns)`` with the latest unused flip of its level at or before it, within
    :data:`MAX_LAG_S`. Returns ``([(flip, t_edge_ns), ...], edges left unpaired)``."""
    by_level = {0: [], 1: []}
    for f in sorted(flip_records, key=lambda r: r["t"]["shown"]):
        by_level[int(f["marker"])].append(f)
    times = {lv: [f["t"]["shown"] for f in fs] for lv, fs in by_level.items()}
    used = set()
    pairs, unpaired = [], 0
    for level, t_edge in sorted(edges, key=lambda e: e[1]):
        fs, ts = by_level.get(int(level), []), times.get(int(level), [])
        i = bisect.bisect_right(ts, t_edge) - 1
        while i >= 0 and id(fs[i]) in used:
            i -= 1
        if i < 0 or t_edge - ts[i] > MAX_LAG_S * 1e9:
            unpaired += 1
            continue
        used.add(id(fs[i]))
        pairs.append((fs[i], int(t_edge)))
    return pairs, unpaired


def photon_figures(report: BenchReport, tap: Tap, display: str) -> None:
    """``photon`` and ``panel_lag`` of the run the tap recorded, with their counts."""
    fl = flips(tap.shown, display)
    edges = [e for e in tap.edges.values() if e[1] > 0]  # t_ns 0: the box's clock was not fitted yet
    pairs, unpaired = pair_edges(fl, edges)
    panel = [(t - f["t"]["shown"]) / 1e6 for f, t in pairs]
    photon = [(t - f["t"]["exposure"]) / 1e6 for f, t in pairs if "exposure" in f["t"]]
    if photon:
        report.add_figure("photon", photon)
    if panel:
        report.add_figure("panel_lag", panel)
    report.counts.update({"flips": len(fl), "edges": len(edges), "paired": len(pairs), "unpaired_edges": unpaired,
                          "paired_with_a_camera_frame": len(photon)})


def build_config(args):
    """The rig config of the bench: the sim with its trigger box unless ``--config`` names real hardware;
    the marker on for ``--display`` only."""
    base = load_config(args.config)
    display = args.display or base.rig.displays[0]
    if display not in base.rig.displays:
        raise ConfigError(f"--display {display}: not in [rig] displays ({', '.join(base.rig.displays)})")
    named = base.named_tables("display").get(display, {})
    overrides = {"display": {display: {**named, "marker": True}}}
    sim = base.capture.source == "sim"
    if sim:
        overrides["capture"] = {"source": "sim", "trigger": "sim"}
        overrides["display"].update(mode="headless", width_px=args.display_size[0], height_px=args.display_size[1])
        overrides["display"][display].update(mode="headless")
        if args.panel_lag_ms is not None:
            overrides["sim"] = {"panel_lag_ms": args.panel_lag_ms}
    elif base.capture.trigger != "serial":
        raise ConfigError(f"{args.config}: [capture] trigger = {base.capture.trigger!r}: the photodiode's edges come from "
                          "the trigger box (trigger = \"serial\")")
    return load_config(args.config, overrides), display, sim


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="vfish bench photon",
        description="Exposure -> light on a monitor, from a photodiode on the display's marker through the trigger box "
                    "(on the sim: the simulated box, [sim] panel_lag_ms).",
        epilog="example: vfish bench photon --display main --seconds 20 -o photon.json",
    )
    parser.add_argument("--display", help="the display with the photodiode (default: the first of [rig] displays)")
    parser.add_argument("--seconds", type=positive(float), default=20.0, help="how long to run (default 20)")
    parser.add_argument("--config", help="rig config TOML (default: the sim, every default)")
    parser.add_argument("--panel-lag-ms", type=positive(float, zero=True), help="the sim monitor's lag (default [sim] panel_lag_ms)")
    parser.add_argument("--display-size", type=frame_size, default=(960, 540), help="headless display pixels on the sim (default 960x540)")
    parser.add_argument("--session", help="session folder (default: a temporary one)")
    parser.add_argument("-o", "--output", help="write the JSON report here")
    args = parser.parse_args(argv)
    from rig.launcher import launch
    from rig.nodes import check_nodes

    try:
        config, display, sim = build_config(args)
        check_nodes(config, source=args.config)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    session = Path(args.session) if args.session else Path(tempfile.mkdtemp(prefix="vfish-bench-photon-"))
    tap = Tap(config)
    tap.start()
    try:
        launcher = launch(config, session, args.seconds, live=False)
    finally:
        tap.stop()
    report = BenchReport("photon", {"seconds": args.seconds, "display": display, "sim": sim, "session": str(session),
                                    "panel_lag_ms_sim": config.sim.panel_lag_ms if sim else None,
                                    "refresh_hz": config.named("display", display).refresh_hz,
                                    "marker": f"{config.named('display', display).marker_px} px, {config.named('display', display).marker_corner}"})
    photon_figures(report, tap, display)
    if "panel_lag" in report.figures:
        report.counts["panel_lag_spread_ms"] = round(float(np.ptp(report.samples["panel_lag"])), 3)
    report.emit(args.output)
    return launcher.status
