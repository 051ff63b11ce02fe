"""The preset battery as a test: every ``vfish synth`` preset, offline (as ``vfish track``) and live (as the
node), tracked in memory against its truth (:mod:`tests.tracker.battery`).

Short clips keep it fast enough for CI: 150 frames 2 apart (1.5 s of swimming; the resting preset 14 apart,
through its 6 s rest and the swim after it). The slow test is the report's table: 2000 frames of each
(about 40 minutes, so it runs only with ``VFISH_BATTERY=1``, not in CI). Issue 19's targets:
detection >= 99.5 %, no head/tail flip from the first frame on, midline mean <= 1.0 px at 1280x1024 (fish
220 px) and <= 0.5 px at 640x480 (fish 70 px), head p95 <= 2 px and <= 1 px. A target not met yet is an
listed in NOT_MET with what was measured; the slow test fails on a miss not listed, and on a listed one that is
met now (so the list comes off).
"""

import os

import pytest

from sim import presets
from tests.tracker import battery

FRAMES, STEP = 150, 2
FULL = 2000
STEPS = {"resting": 14}
TARGETS = {"1280x1024": (1.0, 2.0), "640x480": (0.5, 1.0)}

#: (size, preset, tracker) -> what the 2000-frame clips measured where a target is not met
NOT_MET = {}  # (the larva at 1280x1024, 3.06 px while debris joined its tail's blob: 0.58 px since it is cut away)
#: a frame size where every preset is known to miss (None: none; the snout tip from the difference's
#: mass, tracker.ends.snout_tip, brought the 70 px fish's head p95 from 1.11-1.41 px to 0.40-0.79 px)
SMALL_FISH_MISSES = None


def _report(preset, size, tracker):
    r = battery.run(preset, size, FRAMES, STEPS.get(preset, STEP), offline=tracker == "offline")
    assert r["preset"] == preset and r["frames"] == FRAMES
    return r


@pytest.mark.parametrize("tracker", ["offline", "live"])
@pytest.mark.parametrize("preset", presets.names())
def test_every_preset_is_found_without_flips_at_640x480(preset, tracker):
    r = _report(preset, "640x480", tracker)
    assert r["detection_rate"] >= 0.995
    assert r["flip_frames"] == 0
    assert r["midline_px"]["mean"] <= 1.0  # 1.4 % of the body


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("VFISH_BATTERY"), reason="the 2000-frame battery takes about 40 minutes: "
                    "VFISH_BATTERY=1 runs it")
@pytest.mark.parametrize("size", list(TARGETS))
def test_the_issue_targets(size):
    failures = []
    for preset in presets.names():
        for tracker in ("offline", "live"):
            r = battery.run(preset, size, FULL, offline=tracker == "offline")
            mid, head = TARGETS[size]
            ok = r["detection_rate"] >= 0.995 and r["flip_frames"] == 0 and r["midline_px"]["mean"] <= mid and r["head_px"]["p95"] <= head
            known = (size, preset, tracker) in NOT_MET or size == SMALL_FISH_MISSES
            if ok == known:  # a miss that is not known, or a known miss that is met now
                failures.append(f"{preset} {tracker}: detection {r['detection_rate']:.4f} flips {r['flip_frames']} "
                                f"midline {r['midline_px']['mean']:.3f} head p95 {r['head_px']['p95']:.3f} "
                                + ("(listed as not met: take it off)" if ok else "(a target missed)"))
    assert failures == []
