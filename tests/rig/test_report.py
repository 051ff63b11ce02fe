"""The session a biologist reads: summary.json with the wall clock, the status and the span of each figure,
and report.html with its plots; a run without frames leaves its status and no empty streams."""

import datetime as dt
import json
import types

import numpy as np
import pytest

from rig.config import load_config
from rig.report import binned, stats_rates
from rig.session import SessionRecord
from rig.session_summary import Clock, readable, run_status

MID = [[5.0 * i, 0.0] for i in range(21)]
T0 = 10**12


def msg(kind, header):
    return types.SimpleNamespace(kind=kind, topic=kind, header={"v": 1, "epoch": 7, **header})


def pose(i, found=True):
    t = dict(exposure=T0 + i * 10**7, captured=T0 + i * 10**7 + 10**6, tracked=T0 + i * 10**7 + 3 * 10**6)
    geometry = dict(head=[10.0 + i, 20.0], tail=[110.0 + i, 20.0], heading=3.1, midline=MID, bones=[0.1] * 8, length=100.0, area=500.0)
    return msg("pose", dict(seq=i, frame=i, t=t, found=found, confidence=0.9 if found else 0.0, reason="" if found else "lost",
                            **(geometry if found else dict.fromkeys(geometry))))


def stats(name, pid, processed, skipped=0):
    return msg("stats", dict(seq=0, frame=-1, t={}, name=name, pid=pid, counts=dict(processed=processed, skipped=skipped), figures={}))


def test_binned_gives_median_and_p99_per_second_in_time_order_with_gaps():
    times = np.array([2.5, 0.1, 0.2, 0.3, 2.1])
    values = np.array([8.0, 1.0, 2.0, 3.0, 6.0])
    centres, p50, p99 = binned(times, values)
    assert centres.tolist() == [0.5, 1.5, 2.5]  # the empty second is there, as a gap
    assert p50.tolist()[::2] == [2.0, 7.0] and np.isnan(p50[1]) and np.isnan(p99[1])
    assert p99[::2] == pytest.approx([2.98, 7.98])
    assert [a.size for a in binned(np.empty(0), np.empty(0))] == [0, 0, 0]


def test_stats_rates_are_per_interval_and_a_restarted_process_counts_from_zero(tmp_path):
    lines = [{"name": "tracker", "pid": 1, "t_received_ns": 0, "counts": {"processed": 10, "skipped": 1}},
             {"name": "tracker", "pid": 1, "t_received_ns": 10**9, "counts": {"processed": 30, "skipped": 1}},
             {"name": "tracker", "pid": 2, "t_received_ns": 2 * 10**9, "counts": {"processed": 5, "skipped": 0}}]
    path = tmp_path / "stats.jsonl"
    path.write_text("\n".join(map(json.dumps, lines)) + "\n{torn")
    t, processed, skipped = stats_rates(path)["tracker"]
    assert t.tolist() == [0.0, 1.0, 2.0] and processed.tolist() == [10, 20, 5] and skipped.tolist() == [1, 0, 0]


def test_summary_says_when_how_the_clocks_convert_and_the_span_of_each_figure():
    clock = Clock()
    summary = {"duration_s": 10.123456, "camera_fps_achieved": 199.876, "latency_ms": {"tracker": {"n": 3, "p50": 1.23456, "p95": 2.0,
               "p99": 3.0, "max": 4.56789}}, "stages": {"tracker": {"counts": {"processed": 3}, "figures": {"lost": 0,
               "latency_ms": {"n": 2, "p50": 9.87654, "p99": 10.0, "max": 11.0}}}}}
    out = readable(summary, clock, "ok", 3, ended_ns=clock.monotonic_ns + 12 * 10**9)
    assert list(out)[:5] == ["status", "started", "ended", "clock", "frames"] and out["status"] == "ok"
    started, ended = (dt.datetime.fromisoformat(out[k]) for k in ("started", "ended"))
    assert (ended - started).total_seconds() == pytest.approx(12.0, abs=0.002) and started.tzinfo is not None
    # any monotonic time of the CSVs converts: the start's monotonic ns plus the offset is the start's wall clock
    wall = (out["clock"]["monotonic_ns_at_start"] + out["clock"]["offset_ns"]) / 1e9
    assert wall == pytest.approx(started.timestamp(), abs=0.001)
    assert out["duration_s"] == 10.123 and out["camera_fps_achieved"] == 199.9
    assert out["latency_ms"] == {"tracker": {"n": 3, "p50": 1.23, "p95": 2.0, "p99": 3.0, "max": 4.57}}
    assert "whole run" in out["latency_ms_span"]
    stage = out["stages"]["tracker"]
    assert stage["figures"] == {"lost": 0}  # the node's own window is no longer beside the run's figures
    assert stage["latency_ms_last_5s"] == {"span": "the node's last stats message: its last 5 s only", "n": 2, "p50": 9.88,
                                           "p99": 10.0, "max": 11.0}


@pytest.mark.parametrize("args, status", [
    ({}, "no frames: the run stopped before its first camera frame"),
    ({"frames": 5}, "ok"),
    ({"frames": 5, "error": KeyboardInterrupt()}, "ok"),
    ({"failed_node": "tracker", "reason": "tracker: no GL"}, "failed: node tracker failed: tracker: no GL"),
    ({"error": RuntimeError("node(s) display not ready after 50 s")}, "failed: node(s) display not ready after 50 s"),
    ({"frames": 5, "stop_failures": {"capture": 1}}, "failed: node capture did not stop cleanly (status 1)"),
    ({"frames": 5, "stop_failures": {"capture": -9}}, "failed: node capture had to be killed: it did not stop within 2 s of SIGTERM"),
])
def test_run_status_is_ok_or_says_what_failed(args, status):
    assert run_status(**args) == status


def test_a_record_without_messages_leaves_no_streams_and_its_status(tmp_path):
    d = tmp_path / "s"
    rec = SessionRecord(d, load_config())
    out = rec.write_summary({"duration_s": 0.0, "stages": {}, "latency_ms": {}}, "failed: node capture failed: no camera")
    rec.close()
    assert sorted(p.name for p in d.iterdir()) == ["config.toml", "logs", "report.html", "summary.json", "version.txt"]
    assert json.loads((d / "summary.json").read_text())["status"] == out["status"] == "failed: node capture failed: no camera"
    assert "failed: node capture failed: no camera" in (d / "report.html").read_text()


def test_the_report_has_each_plot_of_a_session(tmp_path):
    d = tmp_path / "s"
    rec = SessionRecord(d, load_config())
    for i in range(50):
        rec.add(pose(i, found=i % 10 != 3))
        if i % 10 == 0:
            rec.add(stats("tracker", 1, i))
    out = rec.write_summary({"duration_s": 0.5, "nodes": ["tracker"], "stages": {"tracker": {"counts": {"processed": 50}}},
                             "latency_ms": {"tracker": {"n": 50, "p50": 2.0, "p95": 2.0, "p99": 2.0, "max": 2.0}}}, "ok")
    rec.close()
    assert "report" not in out  # drawn without an error
    page = (d / "report.html").read_text()
    for png in ("latency_time.png", "latency_hist.png", "frames.png", "path.png"):
        assert (d / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f'src="{png}"' in page
    assert "<td>tracker</td><td>50</td><td>2.00</td>" in page
    # two stages (capture, tracker) of 50 frames each, against the frames' exposure times
    assert [len(rec.series.samples[s]) for s in ("capture", "tracker", "animator")] == [50, 50, 0]
    assert rec.series.samples["tracker"][1] == (T0 + 10**7, 2.0)
