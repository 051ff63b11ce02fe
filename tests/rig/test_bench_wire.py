"""vfish bench wire: both transports measured in one run, the ring's share split out, exact accounting."""

import json

from rig import bench_wire


def test_a_short_run_reports_ours_and_bare_with_the_rings_breakdown(tmp_path, capsys):
    out = tmp_path / "wire.json"
    assert bench_wire.main(["--frames", "60", "--blocks", "2", "--size", "160x128", "--slow-frames", "40", "-o", str(out)]) == 0
    report = json.loads(out.read_text())
    figures, counts = report["figures"], report["counts"]
    assert report["bench"] == "wire" and report["params"]["transport"] == "ipc" and report["params"]["frames"] == 60
    ours, bare = figures["ours"], figures["bare_pyzmq"]
    assert ours["n"] + counts["ours_dropped"] + counts["ours_not_received"] >= 60 and bare["n"] + counts["bare_not_received"] == 60
    # ours through the ring is the header's way plus the copy: both parts for every timed frame
    assert figures["ours_header"]["n"] == figures["ours_copy"]["n"] == ours["n"]
    assert figures["ours_header"]["p50"] <= ours["p50"] and figures["ours_copy"]["p50"] <= ours["p50"]
    assert report["ratios"]["ours/bare_pyzmq"] == ours["p50"] / bare["p50"]
    # the slowed subscriber: everything it did not process is counted as skipped, nothing else
    assert counts["slow_accounting_exact"] and counts["slow_processed"] > 0
    assert "ours" in capsys.readouterr().out
