"""A session given a message stream with gaps (a publisher dropped at its high-water mark while the machine
stalled) still writes a row for every published frame, and counts every message it missed, per topic."""

import json
import types

import numpy as np

from rig.config import load_config
from rig.poses import LiveRows, Pose, read_poses
from rig.session import SessionRecord, TopicGaps


def a_pose(n=8):
    mid = np.stack([np.linspace(0, 100, 21), np.full(21, 5.0)], axis=1)
    return Pose(found=True, confidence=0.9, head=mid[0], tail=mid[-1], heading=np.pi, midline=mid, bones=np.zeros(n),
                length=100.0, area=1500.0)


def _keys(rows):
    return [(e, f, t, p.reason if not p.found else "pose") for e, f, t, p in rows]


def test_frames_whose_headers_were_not_received_get_rows_inferred_from_the_seq_gap():
    rows = LiveRows()
    out = rows.frame(1, 10, 1000, seq=0) + rows.pose(1, 10, 1000, a_pose())
    out += rows.frame(1, 11, 1100, seq=1)
    out += rows.pose(1, 13, 1300, a_pose())  # frame 13's header was lost; its pose came
    # seq 2 and 3 (frames 12 and 13) never came: the frame numbers have the same gap, so they are known
    out += rows.frame(1, 14, 1400, seq=4)
    out += rows.finish()
    assert _keys(out) == [(1, 10, 1000, "pose"), (1, 11, 1100, "skipped"), (1, 12, 1200, "missed"), (1, 13, 1300, "pose"),
                          (1, 14, 1400, "skipped")]
    assert {k: rows.counts[k] for k in ("rows", "tracked", "skipped", "missed", "inferred", "unplaced")} == {
        "rows": 5, "tracked": 2, "skipped": 2, "missed": 1, "inferred": 2, "unplaced": 0}


def test_a_seq_gap_where_the_camera_also_skipped_numbers_is_counted_not_placed():
    rows = LiveRows()
    out = rows.frame(0, 0, 0, seq=0)
    out += rows.pose(0, 3, 300, a_pose())  # one of the frames 1..4 was published, and lost: frame 3 had a pose
    out += rows.frame(0, 5, 500, seq=2)
    out += rows.finish()
    assert [(f, r) for _, f, _, r in _keys(out)] == [(0, "skipped"), (3, "pose"), (5, "skipped")]
    assert rows.counts["unplaced"] == 1 and rows.counts["inferred"] == 0


def test_a_restarted_camera_is_no_gap():
    rows = LiveRows()
    rows.frame(1, 0, 0, seq=0)
    rows.frame(1, 1, 10, seq=1)
    rows.frame(2, 0, 20, seq=0)  # a new capture start: seq and frame numbers start again
    rows.frame(2, 1, 30, seq=1)
    assert [f for _, f, _, _ in rows.finish()] == [0, 1, 0, 1]
    assert rows.counts["inferred"] == rows.counts["unplaced"] == 0


def test_topic_gaps_count_missed_messages_per_topic_and_restarts():
    gaps = TopicGaps()
    assert [gaps.add("stimulus.left", s) for s in (0, 1, 4, 5)] == [0, 0, 2, 0]
    assert [gaps.add("stimulus.right", s) for s in (7, 8, 0, 1, 3)] == [0, 0, 0, 0, 1]  # joined at 7; restarted
    summary = gaps.summary()
    assert summary["missed"] == 3 and gaps.missed("stimulus.left") == 2
    assert summary["topics"] == {"stimulus.left": {"received": 4, "missed": 2, "restarts": 0},
                                 "stimulus.right": {"received": 5, "missed": 1, "restarts": 1}}


def msg(kind, topic, seq, frame, **fields):
    return types.SimpleNamespace(kind=kind, topic=topic, header={
        "v": 1, "seq": seq, "frame": frame, "epoch": 3, "t": {"exposure": 10**12 + frame * 5_000_000}, **fields})


def test_a_session_with_lost_messages_has_every_published_frame_a_row_and_says_what_it_missed(tmp_path):
    config = load_config()
    rec = SessionRecord(tmp_path / "s", config)
    stim = {"t_show": 1, "x_mm": 0.0, "y_mm": 0.0, "depth_mm": 0.0, "heading": 0.0, "behaviour": "swim", "bends": []}
    found = a_pose(config.fish.n_bones).to_fields()
    lost = {2, 3, 6}  # frame headers dropped at the publisher (seq gaps)
    for f in range(8):
        if f not in lost:
            rec.add(msg("frame", "frame", f, f))
        if f in (0, 3, 5):
            rec.add(msg("pose", "pose", (0, 3, 5).index(f), f, **found))
        if f != 4:  # stimulus seq 4 lost
            rec.add(msg("stimulus", "stimulus", f, f, **stim))
    poses = rec.pose_summary()
    recorded = rec.recorded_summary()
    rec.close()
    t = read_poses(tmp_path / "s" / "poses.csv")
    assert list(t.frame) == list(range(8))
    assert list(t.reason) == ["", "skipped", "missed", "", "skipped", "", "missed", "skipped"]
    np.testing.assert_allclose(t.t_s, np.arange(8) * 0.005)  # the missed frames' exposures interpolated
    assert {k: poses[k] for k in ("rows", "with_pose", "skipped", "missed", "inferred", "unplaced")} == {
        "rows": 8, "with_pose": 3, "skipped": 3, "missed": 2, "inferred": 3, "unplaced": 0}
    assert recorded["topics"] == {"frame": {"received": 5, "missed": 3, "restarts": 0},
                                  "pose": {"received": 3, "missed": 0, "restarts": 0},
                                  "stimulus": {"received": 7, "missed": 1, "restarts": 0}}
    assert recorded["missed"] == 4
    with open(tmp_path / "s" / "stimulus.csv") as f:
        assert [int(line.split(",")[1]) for line in f.readlines()[1:]] == [0, 1, 2, 3, 5, 6, 7]


def test_the_summary_json_counts_what_the_session_missed(tmp_path, monkeypatch):
    monkeypatch.setattr("rig.report.write_report", lambda *a, **k: None)
    rec = SessionRecord(tmp_path / "s", load_config())
    for seq in (0, 1, 5):
        rec.add(msg("frame", "frame", seq, seq))
    rec.write_summary({"stages": {}}, "ok")
    rec.close()
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["recorded"]["topics"]["frame"] == {"received": 3, "missed": 3, "restarts": 0}


def test_the_record_channel_keeps_every_message_a_stalled_reader_would_lose_on_the_live_endpoint(tmp_path):
    """A burst far past the live high-water mark (4) and the kernel's socket buffers, sent while neither reader
    reads (a stalled launcher): the record channel's reader still gets every message, in order; the live
    endpoint's reader gets a gap, counted."""
    from rig import wire

    endpoint = f"ipc://{tmp_path}/capture.sock"
    context = wire.new_context()
    pub = wire.Publisher(endpoint, hwm=4, context=context, record=True)
    record = wire.Collector([wire.record_endpoint(endpoint)], ["stimulus"], context=context)
    live = wire.Collector([endpoint], ["stimulus"], hwm=4, context=context)
    try:
        assert pub.wait_for_subscribers("stimulus", 2, timeout_s=30)
        n = 5000
        stimulus = {"x_mm": 0.0, "y_mm": 0.0, "depth_mm": 0.0, "heading": 0.0, "behaviour": "swim", "t_show": 1,
                    "bends": [0.0] * 200}  # 5000 of about 2 kB: more than any socket buffer holds
        for i in range(n + 1):
            pub.publish("stimulus.main", stimulus, frame=i, t={"show": i})
        got = []
        while not got or got[-1].frame < n:
            got += record.receive_waiting(timeout_ms=1000)
        assert [m.frame for m in got] == list(range(n + 1)) and pub.record_dropped == 0
        seen = []
        while True:
            batch = live.receive_waiting(timeout_ms=500)
            if not batch:
                break
            seen += batch
        assert len(seen) < n and live.counters["stimulus.main"].skipped > 0
    finally:
        for sock in (record, live, pub):
            sock.close()
        wire.close_context(context)
    assert not (tmp_path / "capture.sock.record").exists()
