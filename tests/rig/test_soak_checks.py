"""The soak's end-of-run checks (rig/soak_checks.py) on hand-built session files and samples."""

import json

import pytest

from rig import soak_checks


def test_frames_pass_when_every_published_frame_has_a_row_and_no_index_is_missing():
    rows = {(3, 0): "", (3, 1): "skipped", (3, 2): "lost", (3, 3): "dropped", (3, 4): ""}
    got = soak_checks.frames(rows, {"counts": {"published": 5}, "figures": {"camera_dropped": 0}})
    assert got["ok"] is True
    assert (got["tracked"], got["lost"], got["skipped"], got["dropped"], got["gaps"]) == (2, 1, 1, 1, 0)
    assert got["line"].startswith("frames: PASS: capture published 5, poses.csv has 5 rows (2 found, 1 lost, 1 skipped, 1 dropped)")


@pytest.mark.parametrize("rows, published, why", [
    ({(3, 0): "", (3, 1): ""}, 3, "a published frame without a row"),
    ({(3, 0): "", (3, 2): ""}, 2, "an exposure the camera dropped: a gap in the indices"),
])
def test_frames_fail_on_a_frame_without_a_row_or_a_gap(rows, published, why):
    got = soak_checks.frames(rows, {"counts": {"published": published}, "figures": {"camera_dropped": 1}})
    assert got["ok"] is False, why
    assert got["line"].startswith("frames: FAIL") and "(the camera says it dropped 1)" in got["line"]


def _csv(path, header, n):
    path.write_text(header + "\n" + "".join(f"{i},x\n" for i in range(n)))


def test_streams_count_every_stimulus_and_shown_row_per_display(tmp_path):
    for d, n in (("left", 4), ("right", 6)):
        _csv(tmp_path / f"stimulus.{d}.csv", "t_show_ns,frame", n)
        _csv(tmp_path / f"shown.{d}.csv", "t_shown_ns,frame", n - 1)
    stages = {"animator": {"counts": {"published": 10}}, "display.left": {"counts": {"published": 3}},
              "display.right": {"counts": {"published": 5}}}
    got = soak_checks.streams(tmp_path, stages, ["left", "right"])
    assert got["ok"] is True and got["stimulus_rows"] == 10
    assert got["shown"] == {"left": {"published": 3, "rows": 3}, "right": {"published": 5, "rows": 5}}
    stages["display.right"]["counts"]["published"] = 6  # a shown the session did not write
    assert soak_checks.streams(tmp_path, stages, ["left", "right"])["ok"] is False


def _trial(tmp_path, samples, frames=None, untracked=1.0, answer="accepted"):
    (tmp_path / "trial_samples.csv").write_text("frame,t_s,head_x_mm,head_y_mm\n" + "".join(f"{f},0,1,1\n" for f in samples))
    summary = {"epoch": 3, "frames": len(samples) if frames is None else frames,
               "phases": [{"phase": "choice 1", "t0_s": 10.0, "t1_s": 20.0, "untracked_s": untracked, "preference_index": 0.5,
                           "time_in_zone_s": {"left_choice": 6.0, "right_choice": 2.0, "neutral": 1.0}}],
               "switches": [{"phase": "choice 1", "display": "left", "stimulus": "courting", "answer": answer, "shown_frame": 12}]}
    (tmp_path / "trial.json").write_text(json.dumps(summary))


def test_trial_counts_add_up(tmp_path):
    rows = {(3, 0): "", (3, 1): "", (3, 2): "skipped", (3, 3): "lost", (3, 4): "", (3, 5): ""}  # frame 0: before the trial
    _trial(tmp_path, [1, 3, 4, 5])
    got = soak_checks.trial(tmp_path, rows)
    assert got["ok"] is True, got["problems"]
    assert got["phases"] == [{"phase": "choice 1", "seconds": 10.0, "zones_plus_untracked_s": 10.0, "untracked_s": 1.0,
                              "preference_index": 0.5}]
    assert got["line"] == "trial: PASS: 4 samples (0 tracked frames missing), 1 phases adding up, 1/1 switches accepted and shown"


@pytest.mark.parametrize("kwargs, problem", [
    ({"samples": [1, 4, 5]}, "1 tracked frames without a sample"),  # frame 3 (lost) never reached the trials node
    ({"samples": [1, 3, 4, 5], "frames": 5}, "trial.json says 5 frames, trial_samples.csv has 4"),
    ({"samples": [1, 3, 4, 5], "untracked": 1.5}, "phase choice 1: zones 9.000 s + untracked 1.500 s != 10.000 s"),
    ({"samples": [1, 3, 4, 5], "answer": "refused: no such stimulus"}, "switch of left to courting in choice 1: answer refused"),
])
def test_trial_names_what_does_not_add_up(tmp_path, kwargs, problem):
    rows = {(3, 0): "", (3, 1): "", (3, 2): "skipped", (3, 3): "lost", (3, 4): "", (3, 5): ""}
    _trial(tmp_path, **kwargs)
    got = soak_checks.trial(tmp_path, rows)
    assert got["ok"] is False
    assert any(p.startswith(problem) for p in got["problems"]), got["problems"]


def test_trial_without_trial_json_fails_naming_the_file(tmp_path):
    got = soak_checks.trial(tmp_path, {})
    assert got["ok"] is False and f"no {tmp_path / 'trial.json'}" in got["line"]


def test_memory_after_warm_up_flat_and_growing_nodes():
    """Samples every 60 s for an hour after a 60 s warm-up: the tracker holds 100 MB (a 1.5 MB step
    inside the noise), the display grows 0.5 MB a minute (30 MB/h)."""
    samples = [{"t_s": 0.0, "tracker_rss_mb": 50.0, "display_rss_mb": 10.0}]  # the warm-up, left out
    for k in range(1, 62):
        samples.append({"t_s": 60.0 * k, "tracker_rss_mb": 100.0 + (1.5 if k > 30 else 0.0), "display_rss_mb": 200.0 + 0.5 * (k - 1)})
    got = soak_checks.memory(samples, ["tracker", "display"], warmup_s=60.0)
    tracker, display = got["nodes"]["tracker"], got["nodes"]["display"]
    assert (tracker["first_mb"], tracker["last_mb"], tracker["growth_mb"], tracker["flat"]) == (100.0, 101.5, 1.5, True)
    assert display["growth_mb"] == 30.0 and display["mb_per_hour"] == pytest.approx(30.0) and display["flat"] is False
    assert got["ok"] is False and got["line"].startswith("memory: FAIL") and "growing: display +30.0 MB (30.0 MB/h)" in got["line"]
    assert soak_checks.memory(samples, ["tracker"], warmup_s=60.0)["ok"] is True


def test_memory_of_a_node_without_samples_after_warm_up_fails():
    got = soak_checks.memory([{"t_s": 10.0, "tracker_rss_mb": 80.0}], ["tracker"], warmup_s=60.0)
    assert got["ok"] is False and "tracker (too few samples)" in got["line"]


def test_recording_missing_is_a_failure_naming_the_folder(tmp_path):
    got = soak_checks.recording(tmp_path, {(0, 0): ""})
    assert got["ok"] is False and got["line"] == f"recording: FAIL: no recording in {tmp_path / 'recording'}"
