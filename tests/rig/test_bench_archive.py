"""``vfish bench archive``: the recordings it makes, its report, its -j list."""

import argparse
import json

import numpy as np
import pytest

from rig import bench_archive
from rig.recording import read_csv, segments
from rig.video import VideoReader


def test_the_recordings_are_roi_with_every_frame_and_its_exposure_time(tmp_path):
    folders = bench_archive.make_recordings(tmp_path, 2, 640, 512, 50.0, 1.2, seed=4)
    assert folders == [tmp_path / "s00" / "recording", tmp_path / "s01" / "recording"]
    firsts = []
    for folder in folders:
        (segment,) = segments(folder)
        rows = read_csv(segment.with_suffix(".csv"))
        np.testing.assert_array_equal(rows[:, 1], np.arange(60))  # camera frames 0..59, none dropped
        np.testing.assert_array_equal(rows[:, 3], 10**12 + np.arange(60) * 20_000_000)  # exposures 20 ms apart
        with VideoReader(folder) as reader:
            assert reader.mode == "roi"
            frames = list(reader)
        assert [f.stamp[1] for f in frames] == list(range(60))
        assert all(f.pixels is not None and f.pixels.shape == (512, 640) for f in frames)
        whole = [f.stamp[1] for f in frames if f.roi is None]
        assert whole == [0, 50]  # a keyframe every second (keyframe_s = 1), crops between
        firsts.append(frames[0].pixels)
    assert not np.array_equal(firsts[0], firsts[1])  # a seed each


def test_the_bench_tracks_every_frame_with_each_job_count_and_the_same_csvs(tmp_path):
    out = tmp_path / "report.json"
    assert bench_archive.main(["--recordings", "3", "--seconds", "0.3", "--size", "320x256", "--fps", "50",
                               "-j", "1,2", "--no-progress", "--dir", str(tmp_path / "work"), "-o", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["bench"] == "archive" and report["params"]["recordings"] == 3 and report["params"]["jobs"] == [1, 2]
    assert set(report["figures"]) == {"j1", "j2"}
    assert all(f["unit"] == "frames/s" and f["n"] == 1 and f["p50"] > 0 for f in report["figures"].values())
    assert report["ratios"]["j2/j1"] == pytest.approx(report["figures"]["j2"]["p50"] / report["figures"]["j1"]["p50"])
    assert report["counts"]["frames"] == 3 * 15 and report["counts"]["csv_identical"] is True and report["counts"]["csv_differ"] == []
    assert report["counts"]["cpu_s_j1"] > 0 and report["counts"]["cpu_s_j2"] > 0
    poses = tmp_path / "work" / "poses"
    assert sorted(p.name for p in (poses / "j2-0").glob("*.csv")) == ["s00__recording.csv", "s01__recording.csv",
                                                                    "s02__recording.csv"]


@pytest.mark.parametrize("text, want", [("1,2", [1, 2]), ("2", [2]), ("1,2,4,2", [1, 2, 4])])
def test_job_lists(text, want):
    assert bench_archive.jobs_list(text) == want


@pytest.mark.parametrize("text", ["", "0,1", "a", "1,-2"])
def test_bad_job_lists_are_refused(text):
    with pytest.raises(argparse.ArgumentTypeError, match="job counts"):
        bench_archive.jobs_list(text)


def test_runs_whose_csvs_differ_name_the_files():
    ref = {"a.csv": b"1", "b.csv": b"2", "c.csv": b"3"}
    assert bench_archive.differing(dict(ref), ref) == []
    assert bench_archive.differing({"a.csv": b"1", "b.csv": b"X", "d.csv": b"4"}, ref) == ["b.csv", "c.csv", "d.csv"]
