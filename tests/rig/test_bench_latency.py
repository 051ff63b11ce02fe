"""vfish bench latency's own parts: the hog processes and the backlog counts (the whole bench is run by hand)."""

import os
from pathlib import Path

import numpy as np
import pytest

from rig.bench_latency import add_backlog_counts, start_hogs, stop_hogs
from rig.benchreport import BenchReport
from tests.rig.support import wait_for


def test_the_backlog_counts_compare_the_p95_of_the_first_and_last_thirds_of_the_run():
    report = BenchReport("latency", {})
    add_backlog_counts(report, np.array([10.0] * 30 + [11.0] * 30 + [20.0] * 30))
    assert report.counts["end_to_end_p95_first_third_ms"] == 10.0
    assert report.counts["end_to_end_p95_last_third_ms"] == 20.0


def _allowed_cores(pid: int) -> str:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("Cpus_allowed_list:"):
            return line.split(":", 1)[1].strip()
    return ""


def _busy(pid: int) -> bool:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return fields[0] == "R"


def test_each_hog_is_busy_on_a_core_of_its_own():
    cores = sorted(os.sched_getaffinity(0))
    procs, pinned = start_hogs(1)
    try:
        assert pinned == [cores[-1]]
        assert wait_for(lambda: _allowed_cores(procs[0].pid) == str(cores[-1]), 10)
        assert wait_for(lambda: _busy(procs[0].pid), 10)
    finally:
        stop_hogs(procs)
    assert procs[0].poll() is not None
    with pytest.raises(SystemExit, match="only"):
        start_hogs(len(cores) + 1)
