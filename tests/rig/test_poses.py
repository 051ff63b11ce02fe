"""Poses CSV: write, read back, and clear errors for malformed files; torn rows, full disks, non-finite poses."""

import errno
import json
import logging

import numpy as np
import pytest

from rig.poses import LiveRows, Pose, PosesError, PosesWriteError, PosesWriter, columns, read_poses, sidecar_path
from tests.rig.diskfull import fail_writes


def a_pose(n=8, shift=0.0):
    mid = np.stack([np.linspace(0, 100, 21) + shift, np.full(21, 5.0)], axis=1)
    return Pose(found=True, confidence=0.9, head=mid[0], tail=mid[-1], heading=np.pi, midline=mid, bones=np.zeros(n),
                length=100.0, area=1500.0)


def test_round_trip(tmp_path):
    p = tmp_path / "poses.csv"
    with PosesWriter(p, 8, sidecar={"fps": 50.0}) as w:
        w.write(0, 0.0, a_pose())
        w.write(1, 0.02, Pose.lost("no blob"))
        w.write(2, 0.04, a_pose(shift=1.5))
    t = read_poses(p)
    assert len(t) == 3 and t.n_bones == 8
    assert list(t.found) == [True, False, True]
    np.testing.assert_allclose(t.midline[2, :, 0], np.linspace(0, 100, 21) + 1.5, atol=1e-4)
    assert np.isnan(t.head[1]).all()
    assert t.sidecar["fps"] == 50.0 and t.sidecar["frames"] == 3
    assert t.pose(0).found and not t.pose(1).found


def test_header_has_the_architecture_columns():
    cols = columns(3)
    assert cols[:11] == ["frame", "t_s", "found", "confidence", "head_x", "head_y", "tail_x", "tail_y", "heading_rad", "length_px", "area_px"]
    assert cols[11] == "mid_x_00" and cols[31] == "mid_x_20" and cols[32] == "mid_y_00" and cols[-1] == "bone_rad_02"


def test_live_session_columns_epoch_after_frame_and_reason_after_found_round_trip(tmp_path):
    p = tmp_path / "poses.csv"
    with PosesWriter(p, 2, epoch=True, reason=True) as w:
        w.write(0, 0.0, a_pose(2), epoch=11)
        w.write(1, 0.01, Pose.lost("skipped"), epoch=11)
        w.write(2, 0.02, Pose.lost("dropped"), epoch=11)
        w.write(3, 0.03, Pose.lost("no blob"), epoch=11)
        w.write(0, 0.5, a_pose(2, shift=2.0), epoch=17)  # the camera restarted: frame 0 of a new epoch
    assert p.read_text().splitlines()[0].startswith("frame,epoch,t_s,found,reason,confidence,head_x,")
    assert p.read_text().splitlines()[2].startswith("1,11,0.010000,0,skipped,0.0000,,")
    t = read_poses(p)
    assert list(t.frame) == [0, 1, 2, 3, 0] and list(t.epoch) == [11, 11, 11, 11, 17]
    assert list(t.reason) == ["", "skipped", "dropped", "lost", ""]
    assert list(t.found) == [True, False, False, False, True] and list(t.confidence) == [0.9, 0.0, 0.0, 0.0, 0.9]
    np.testing.assert_allclose(t.midline[4, :, 0], np.linspace(0, 100, 21) + 2.0, atol=1e-4)
    assert t.pose(1).reason == "skipped"
    plain = read_poses(_plain(tmp_path))
    assert plain.epoch is None and plain.reason is None


def _plain(tmp_path):
    p = tmp_path / "plain.csv"
    with PosesWriter(p, 2) as w:
        w.write(0, 0.0, a_pose(2))
    return p


def test_the_epoch_is_given_exactly_when_the_file_has_its_column(tmp_path):
    with PosesWriter(tmp_path / "a.csv", 2, epoch=True) as w:
        with pytest.raises(ValueError, match="epoch: expected one"):
            w.write(0, 0.0, a_pose(2))
    with PosesWriter(tmp_path / "b.csv", 2) as w:
        with pytest.raises(ValueError, match="this file has no epoch column"):
            w.write(0, 0.0, a_pose(2), epoch=3)


@pytest.mark.parametrize("cells, match", [
    ("0,x1,0.0,0,lost", "line 2: column epoch: expected a whole number, got 'x1'"),
    ("0,,0.0,0,lost", "line 2: column epoch is empty"),
    ("0,4,0.0,0,late", "line 2: column reason: expected one of lost, skipped, dropped, missed, got 'late'"),
    ("0,4,0.0,0,", "line 2: column reason: expected one of lost, skipped, dropped, missed, got ''"),
])
def test_a_bad_epoch_or_reason_cell_is_named(tmp_path, cells, match):
    header = ",".join(columns(2, epoch=True, reason=True))
    rest = ",0.0000" + "," * (len(columns(2)) - 4)
    p = _write(tmp_path, header + "\n" + cells + rest + "\n0,4,0.0,0,lost" + rest + "\n")
    with pytest.raises(PosesError, match=match):
        read_poses(p)


def test_a_found_row_with_a_reason_is_refused(tmp_path):
    good = tmp_path / "good.csv"
    with PosesWriter(good, 2, epoch=True, reason=True) as w:
        w.write(0, 0.0, a_pose(2), epoch=1)
    lines = good.read_text().splitlines()
    p = _write(tmp_path, lines[0] + "\n" + lines[1].replace(",1,,", ",1,skipped,", 1) + "\n")
    with pytest.raises(PosesError, match="line 2: column reason: expected nothing in a found row, got 'skipped'"):
        read_poses(p)


def _write(tmp_path, text):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


def test_errors_name_line_and_column(tmp_path):
    good = tmp_path / "good.csv"
    with PosesWriter(good, 2) as w:
        w.write(0, 0.0, a_pose(2))
    header, row = good.read_text().splitlines()
    cells = row.split(",")
    with pytest.raises(PosesError, match="empty file"):
        read_poses(_write(tmp_path, ""))
    with pytest.raises(PosesError, match="line 1: not a Poses CSV header"):
        read_poses(_write(tmp_path, "a,b,c\n1,2,3\n"))
    with pytest.raises(PosesError, match="line 2: expected 55 values, got 54"):
        read_poses(_write(tmp_path, header + "\n" + ",".join(cells[:-1]) + "\n"))
    bad = cells.copy()
    bad[4] = "abc"
    with pytest.raises(PosesError, match="line 2: column head_x: not a number"):
        read_poses(_write(tmp_path, header + "\n" + ",".join(bad) + "\n"))
    bad = cells.copy()
    bad[6] = ""
    with pytest.raises(PosesError, match="line 2: column tail_x is empty in a found row"):
        read_poses(_write(tmp_path, header + "\n" + ",".join(bad) + "\n"))
    bad = cells.copy()
    bad[2] = "2"
    with pytest.raises(PosesError, match="column found: expected 0 or 1"):
        read_poses(_write(tmp_path, header + "\n" + ",".join(bad) + "\n"))
    with pytest.raises(PosesError, match="no such file"):
        read_poses(tmp_path / "missing.csv")


@pytest.mark.parametrize("content", ["{not json", json.dumps([1, 2]), '{"fps": 50.0, "n_bo'])
def test_a_bad_sidecar_is_ignored_with_a_warning_naming_it(tmp_path, caplog, content):
    """The CSV has N in its header and the times in t_s: a damaged sidecar costs its metadata, not the poses."""
    p = tmp_path / "poses.csv"
    with PosesWriter(p, 2) as w:
        w.write(0, 0.0, a_pose(2))
        w.write(1, 0.02, Pose.lost("gone"))
    sidecar_path(p).write_text(content)
    with caplog.at_level(logging.WARNING, logger="rig.poses"):
        t = read_poses(p)
    assert len(t) == 2 and t.n_bones == 2 and t.sidecar == {}
    assert f"{sidecar_path(p)}: not " in caplog.text and "ignored" in caplog.text


def _three_rows(tmp_path, n=2):
    """A Poses CSV of frames 0 (found), 1 (lost), 2 (found): its bytes and its lines."""
    p = tmp_path / "good.csv"
    with PosesWriter(p, n) as w:
        w.write(0, 0.0, a_pose(n))
        w.write(1, 0.02, Pose.lost("gone"))
        w.write(2, 0.04, a_pose(n, shift=1.5))
    data = p.read_bytes()
    return data, data.split(b"\r\n")


@pytest.mark.parametrize("keep, why", [
    (-7, "expected 55 values, got 54"),             # cut just before the last cell's comma
    (-6, "column bone_rad_01 is empty in a found row"),  # cut just after it
    (16, "expected 55 values, got 4"),              # cut inside confidence
    (1, "expected 55 values, got 1"),               # only the frame's first digit
])
def test_a_torn_last_row_is_dropped_with_a_warning(tmp_path, caplog, keep, why):
    _, lines = _three_rows(tmp_path)
    p = tmp_path / "poses.csv"
    p.write_bytes(b"\r\n".join(lines[:3]) + b"\r\n" + lines[3][:keep])
    with caplog.at_level(logging.WARNING, logger="rig.poses"):
        t = read_poses(p)
    assert list(t.frame) == [0, 1] and list(t.found) == [True, False]
    assert t.midline[0, 20, 0] == pytest.approx(100.0)
    assert f"{p}: line 4: dropped a torn last row (no newline, {why})" in caplog.text


def test_a_torn_last_row_cut_inside_its_last_number_still_parses(tmp_path):
    """The one cut that cannot be told from a whole row: "0.0000" cut to "0.000" reads as that number."""
    _, lines = _three_rows(tmp_path)
    p = tmp_path / "poses.csv"
    p.write_bytes(b"\r\n".join(lines[:3]) + b"\r\n" + lines[3][:-1])
    t = read_poses(p)
    assert list(t.frame) == [0, 1, 2] and t.bones[2, 1] == 0.0


def test_a_last_row_without_its_newline_that_parses_is_kept(tmp_path, caplog):
    data, _ = _three_rows(tmp_path)
    for end in (b"", b"\r"):  # no newline at all, or cut between the \r and the \n
        p = tmp_path / "poses.csv"
        p.write_bytes(data[:-2] + end)
        t = read_poses(p)
        assert list(t.frame) == [0, 1, 2] and t.midline[2, 0, 0] == pytest.approx(1.5)
    assert "torn" not in caplog.text


def test_a_malformed_row_before_the_last_is_still_an_error(tmp_path):
    data, lines = _three_rows(tmp_path)
    bad = lines[2].replace(b"0.020000", b"0.02x000")
    p = tmp_path / "poses.csv"
    p.write_bytes(b"\r\n".join([lines[0], lines[1], bad, lines[3][:30]]))  # and a torn last row
    with pytest.raises(PosesError, match=r"poses.csv: line 3: column t_s: not a number: '0.02x000'$"):
        read_poses(p)
    bad = lines[1].split(b",")
    bad[0] = b"0.5"
    p.write_bytes(b"\r\n".join([lines[0], b",".join(bad), lines[2], lines[3]]) + b"\r\n")
    with pytest.raises(PosesError, match=r"line 2: column frame: expected a whole number, got '0.5'"):
        read_poses(p)


def test_a_literal_inf_in_a_found_row_is_named(tmp_path):
    data, lines = _three_rows(tmp_path)
    cells = lines[1].split(b",")
    cells[8] = b"inf"
    p = tmp_path / "poses.csv"
    p.write_bytes(b"\r\n".join([lines[0], b",".join(cells), lines[2]]) + b"\r\n")
    with pytest.raises(PosesError, match=r"line 2: column heading_rad is not finite \('inf'\) in a found row"):
        read_poses(p)


GEOMETRY = {  # field -> how to spoil it, and the column it names
    "head": (lambda p, v: p.head.__setitem__(1, v), "head_y"),
    "tail": (lambda p, v: p.tail.__setitem__(0, v), "tail_x"),
    "heading": (lambda p, v: setattr(p, "heading", v), "heading_rad"),
    "length": (lambda p, v: setattr(p, "length", v), "length_px"),
    "area": (lambda p, v: setattr(p, "area", v), "area_px"),
    "midline_x": (lambda p, v: p.midline.__setitem__((20, 0), v), "mid_x_20"),
    "midline_y": (lambda p, v: p.midline.__setitem__((0, 1), v), "mid_y_00"),
    "bones": (lambda p, v: p.bones.__setitem__(1, v), "bone_rad_01"),
}


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("field", sorted(GEOMETRY))
def test_a_found_pose_with_non_finite_geometry_is_written_as_not_found(tmp_path, caplog, field, value):
    """Writer and reader agree: the row is kept, not found, with its frame, time and confidence; the reason
    is in the sidecar; the other rows are untouched."""
    spoil, col = GEOMETRY[field]
    bad = a_pose(3)
    bad.head, bad.tail, bad.midline = bad.head.copy(), bad.tail.copy(), bad.midline.copy()
    spoil(bad, value)
    p = tmp_path / "poses.csv"
    with caplog.at_level(logging.WARNING, logger="rig.poses"):
        with PosesWriter(p, 3) as w:
            w.write(0, 0.0, a_pose(3))
            w.write(1, 0.01, bad)
            w.write(2, 0.02, a_pose(3, shift=2.0))
    t = read_poses(p)
    assert list(t.frame) == [0, 1, 2] and list(t.found) == [True, False, True]
    assert t.t_s[1] == pytest.approx(0.01) and t.confidence[1] == pytest.approx(0.9)
    assert np.isnan(t.midline[1]).all() and t.midline[2, 0, 0] == pytest.approx(2.0)
    reason = f"not finite: {col}={float(value)}"
    assert t.sidecar["not_finite"] == {"count": 1, "first": [[1, reason]]}
    assert f"{p}: frame 1: a found pose written as not found ({reason})" in caplog.text


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_confidence_and_time_read_back_as_written(tmp_path, value):
    """confidence and t_s are not geometry: written as they are, and read back the same."""
    p = tmp_path / "poses.csv"
    pose = a_pose(3)
    pose.confidence = value
    with PosesWriter(p, 3) as w:
        w.write(0, value, pose)
        w.write(1, 0.01, Pose.lost("gone", confidence=value))
    t = read_poses(p)
    assert list(t.found) == [True, False]
    np.testing.assert_array_equal(t.confidence, [value, value])
    np.testing.assert_array_equal(t.t_s[:1], [value])
    assert "not_finite" not in t.sidecar


def test_the_sidecar_is_replaced_atomically_and_a_failed_rewrite_keeps_the_last(tmp_path, monkeypatch):
    """The disk fills while the sidecar is rewritten at close: the CSV and the previous sidecar stay readable."""
    p = tmp_path / "poses.csv"
    w = PosesWriter(p, 3, sidecar={"source": "clip.mkv", "fps": 100.0})
    for i in range(20):
        w.write(i, i / 100, a_pose(3))
    w.sidecar["failed_frames"] = list(range(0, 20000, 7))
    state = fail_writes(monkeypatch, "poses.json", budget=100)
    with pytest.raises(PosesWriteError, match=r"poses.json: cannot write the sidecar; the previous one is kept "
                                              r"\(No space left on device\)$") as info:
        w.close()
    assert info.value.errno == errno.ENOSPC and isinstance(info.value, OSError) and state["failed"] == 1
    t = read_poses(p)
    assert len(t) == 20 and t.sidecar == {"source": "clip.mkv", "fps": 100.0, "n_bones": 3, "frames": 0}
    assert sorted(x.name for x in tmp_path.iterdir()) == ["poses.csv", "poses.json"]


def test_the_sidecar_follows_the_rows_flushed_every_sidecar_s(tmp_path):
    p = tmp_path / "poses.csv"
    with PosesWriter(p, 3, flush_every=2, sidecar_s=0.0) as w:
        for i in range(5):
            w.write(i, i / 100, a_pose(3))
            assert json.loads(sidecar_path(p).read_text())["frames"] == (i + 1) // 2 * 2
        w.flush()
        assert json.loads(sidecar_path(p).read_text())["frames"] == 5
    with PosesWriter(p, 3, flush_every=2, sidecar_s=None) as w:
        for i in range(5):
            w.write(i, i / 100, a_pose(3))
        assert json.loads(sidecar_path(p).read_text())["frames"] == 0  # only on open and close
    assert json.loads(sidecar_path(p).read_text())["frames"] == 5


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT, errno.EIO])
def test_a_failed_csv_write_is_one_line_naming_the_file(tmp_path, monkeypatch, code):
    p = tmp_path / "poses.csv"
    state = fail_writes(monkeypatch, "poses.csv", budget=3000, errno=code)
    w = PosesWriter(p, 3)
    with pytest.raises(PosesWriteError) as info:
        for i in range(100):
            w.write(i, i / 100, a_pose(3))
    msg = str(info.value)
    assert msg == f"{p}: cannot write ({__import__('os').strerror(code)})" and info.value.errno == code
    assert isinstance(info.value, OSError) and "\n" not in msg and state["failed"] == 1
    state["budget"] = 10**9  # room again: close writes the sidecar, the rows so far read back
    w.close()
    t = read_poses(p)
    assert 0 < len(t) < 100 and list(t.frame) == list(range(len(t)))


def test_creating_the_csv_on_a_full_disk_is_one_line(tmp_path, monkeypatch):
    fail_writes(monkeypatch, "poses.csv", budget=0)
    with pytest.raises(PosesWriteError, match=r"poses.csv: cannot write \(No space left on device\)$"):
        PosesWriter(tmp_path / "poses.csv", 3)


def test_in_a_with_block_the_first_failure_is_raised_and_the_close_failure_logged(tmp_path, monkeypatch, caplog):
    p = tmp_path / "poses.csv"
    fail_writes(monkeypatch, ("poses.csv", "poses.json"), budget=5000)
    with caplog.at_level(logging.WARNING, logger="rig.poses"):
        with pytest.raises(PosesWriteError, match=r"poses.csv: cannot write \(No space left on device\)$"):
            with PosesWriter(p, 3) as w:
                for i in range(100):
                    w.write(i, i / 100, a_pose(3))
    assert "poses.json: cannot write the sidecar; the previous one is kept" in caplog.text
    assert w._file.closed


def _keys(rows):
    return [(e, f, p.reason if not p.found else "pose") for e, f, _, p in rows]


def test_live_rows_give_every_published_frame_a_row_in_order_with_why_it_has_no_pose():
    rows = LiveRows()
    out = []
    out += rows.frame(3, 0, 1000)
    out += rows.pose(3, 0, 1000, a_pose())
    for f in (1, 2, 3):
        out += rows.frame(3, f, 1000 + f)
    # the tracker took frame 3 (2 and 3 waited together); frame 1's slot was rewritten before it read it
    out += rows.pose(3, 3, 1003, a_pose(), dropped=[1])
    assert _keys(out) == [(3, 0, "pose"), (3, 1, "dropped"), (3, 2, "skipped"), (3, 3, "pose")]
    assert rows.counts == {"rows": 4, "tracked": 2, "skipped": 1, "dropped": 1, "missed": 0, "late": 0, "inferred": 0, "unplaced": 0}


def test_a_pose_that_comes_before_an_earlier_frames_header_waits_for_its_own():
    """A subscriber takes from the frame and pose sockets in turn: pose 5 may come before header 4."""
    rows = LiveRows()
    assert _keys(rows.frame(1, 3, 3)) == []
    assert _keys(rows.pose(1, 5, 5, a_pose())) == []  # frame 5's header is not in: 4 may still come
    assert _keys(rows.frame(1, 4, 4)) == []
    assert _keys(rows.frame(1, 5, 5)) == [(1, 3, "skipped"), (1, 4, "skipped"), (1, 5, "pose")]
    assert _keys(rows.frame(1, 6, 6)) == []  # waits for a pose, or the hold
    assert _keys(rows.finish()) == [(1, 6, "skipped")]


def test_frames_without_a_pose_go_out_after_the_hold_and_a_restarted_camera_comes_after():
    rows = LiveRows()
    s = 1_000_000_000
    rows.frame(1, 0, 0)
    assert _keys(rows.frame(1, 1, 1 * s)) == []
    assert _keys(rows.frame(1, 2, 3 * s)) == [(1, 0, "skipped")]  # more than 2 s older than the newest
    assert _keys(rows.pose(1, 0, 0, a_pose())) == [] and rows.counts["late"] == 1  # its row went out: not again
    assert _keys(rows.frame(2, 0, 4 * s)) == [(1, 1, "skipped")]  # the camera restarted: frame 0 of a later epoch
    assert _keys(rows.pose(2, 0, 4 * s, a_pose())) == [(1, 2, "skipped"), (2, 0, "pose")]


def test_without_a_frame_stream_every_pose_is_a_row_as_it_comes():
    rows = LiveRows()
    assert _keys(rows.pose(0, 7, 7, a_pose())) == [(0, 7, "pose")]
    assert _keys(rows.pose(0, 9, 9, Pose.lost("no blob"))) == [(0, 9, "no blob")]


def test_a_live_session_has_a_row_per_published_frame_and_its_summary_says_why_some_have_no_pose(tmp_path):
    import types

    from rig.config import load_config
    from rig.session import SessionRecord

    def msg(kind, frame, **fields):
        return types.SimpleNamespace(kind=kind, topic=kind, header={"v": 1, "seq": frame, "frame": frame, "epoch": 42,
                                                                     "t": {"exposure": 10**12 + frame * 5_000_000}, **fields})

    found = a_pose().to_fields()
    rec = SessionRecord(tmp_path / "s", load_config())
    for f in range(6):
        rec.add(msg("frame", f))
        if f in (0, 3, 5):  # the tracker took these; it found frame 1's slot rewritten
            rec.add(msg("pose", f, **found, **({"dropped_frames": [1]} if f == 3 else {})))
    rec.add(msg("frame", 6))  # published as the run ended: no pose
    summary = rec.pose_summary()
    rec.close()
    t = read_poses(tmp_path / "s" / "poses.csv")
    assert list(t.frame) == [0, 1, 2, 3, 4, 5, 6] and set(t.epoch) == {42}
    assert list(t.reason) == ["", "dropped", "skipped", "", "skipped", "", "skipped"]
    np.testing.assert_allclose(t.t_s, np.arange(7) * 0.005)
    assert {k: summary[k] for k in ("rows", "with_pose", "skipped", "dropped")} == {"rows": 7, "with_pose": 3, "skipped": 3, "dropped": 1}
    assert "vfish track on the recording gives every frame" in summary["note"]
