"""vfish bench photon: the marker's flips, and each photodiode edge paired with the flip it saw."""

import pytest

from rig.bench_photon import MAX_LAG_S, flips, pair_edges

MS = 1_000_000


def shown(t, marker, display="main", exposure=None):
    tt = {"shown": t}
    if exposure is not None:
        tt["exposure"] = exposure
    return {"topic": f"shown.{display}", "seq": 0, "epoch": 0, "frame": 0, "t": tt, "stimulus_seq": 0, "marker": marker}


def test_flips_are_the_refreshes_where_the_marker_changed():
    recs = [shown(0, 0), shown(16, 0), shown(33, 1), shown(50, 1), shown(66, 0), shown(70, 1, display="other"),
            shown(83, 1), {**shown(90, None)}]
    assert [r["t"]["shown"] for r in flips(recs, "main")] == [33, 66, 83]
    assert flips(recs, "other") == []  # one refresh: no flip yet


def test_each_edge_takes_the_latest_unused_flip_of_its_level():
    fl = [shown(100 * MS, 1), shown(117 * MS, 0), shown(133 * MS, 1), shown(150 * MS, 0)]
    edges = [(1, 108 * MS), (0, 125 * MS), (1, 141 * MS), (0, 158 * MS),
             (1, 142 * MS),  # a second rising edge for the same flip: the earlier flip is used already
             (0, 150 * MS + int(MAX_LAG_S * 1e9) + 1)]  # too late for any flip
    pairs, unpaired = pair_edges(fl, edges)
    assert [(f["t"]["shown"], t) for f, t in pairs] == [(100 * MS, 108 * MS), (117 * MS, 125 * MS), (133 * MS, 141 * MS),
                                                          (150 * MS, 158 * MS)]
    assert unpaired == 2


def test_an_edge_before_every_flip_is_unpaired():
    pairs, unpaired = pair_edges([shown(10 * MS, 1)], [(1, 5 * MS), (0, 20 * MS)])
    assert pairs == [] and unpaired == 2
