"""Poses CSV: write, read back, and clear errors for malformed files."""

import json

import numpy as np
import pytest

from rig.poses import Pose, PosesError, PosesWriter, columns, read_poses, sidecar_path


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


def test_bad_sidecar(tmp_path):
    p = tmp_path / "poses.csv"
    with PosesWriter(p, 2) as w:
        w.write(0, 0.0, a_pose(2))
    sidecar_path(p).write_text("{not json")
    with pytest.raises(PosesError, match="poses.json: not valid JSON"):
        read_poses(p)
    sidecar_path(p).write_text(json.dumps([1, 2]))
    with pytest.raises(PosesError, match="expected a JSON object"):
        read_poses(p)
