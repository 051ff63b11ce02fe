"""``vfish bench soak --trial``: a short soak of the whole rig as a lab runs it, its checks and its files."""

import json

import pytest

from console.browser import chromium_paths

pytestmark = pytest.mark.slow

PROTOCOL = "examples/binary_choice.toml"


def test_a_short_trial_soak_checks_every_frame_stimulus_and_trial_count(tmp_path, capsys):
    """Thirty seconds of vfish trial --sim with two displays, recording and (where chromium is) the
    console page open: the report's checks are made on what the run left, and their counts agree with
    the session's files (whether every check passes depends on the machine keeping up)."""
    from rig.bench_soak import main

    config = tmp_path / "rig.toml"
    config.write_text(f'[rig]\nruntime_dir = "{tmp_path / "run"}"\nstate_dir = "{tmp_path / "state"}"\n')
    console = None not in chromium_paths()
    shots = tmp_path / "shots"
    argv = ["--trial", PROTOCOL, "--record", "--minutes", "0.5", "--warmup", "0.1", "--every", "1", "--shot-every", "10",
            "--config", str(config), "--session", str(tmp_path / "s"), "-o", str(tmp_path / "soak.json")]
    status = main(argv + (["--console", "--shots", str(shots)] if console else []))
    report = json.loads((tmp_path / "soak.json").read_text())
    counts = report["counts"]
    assert status == (0 if counts["passed"] else 1)
    names = [line.split(":", 1)[0] for line in counts["checks"]]
    assert names == ["memory", "frames", "streams", "recording", "trial"] + (["console"] if console else [])
    out = capsys.readouterr().out
    assert all(line in out for line in counts["checks"])
    frames, rec, streams = counts["check_frames"], counts["check_recording"], counts["check_streams"]
    session = tmp_path / "s"
    assert frames["rows"] == sum(1 for _ in open(session / "poses.csv")) - 1
    assert frames["rows"] == frames["tracked"] + frames["lost"] + frames["skipped"] + frames["dropped"]
    assert rec["frames_read"] == rec["csv_rows"] > 0 and rec["frames_verified"] == rec["frames_compared"] > 0
    assert streams["stimulus_rows"] == sum(sum(1 for _ in open(session / f"stimulus.{d}.csv")) - 1 for d in ("left", "right"))
    assert counts["check_trial"]["samples"] == sum(1 for _ in open(session / "trial_samples.csv")) - 1
    assert report["params"]["trial"]["displays"] == ["left", "right"] and report["params"]["record_mode"] == "roi"
    assert (session / "soak_samples.csv").read_text().startswith("t_s,capture_rss_mb,capture_cpu_percent,")
    if console:
        page = counts["console_page"]
        assert page["shots"] and all((shots / f["file"].rsplit("/", 1)[1]).exists() for f in page["shots"])


def test_shots_without_the_console_is_refused_in_one_line(tmp_path):
    from rig.bench_soak import main
    from rig.errors import CommandError

    with pytest.raises(CommandError, match="--shots: the screenshots are of the console's page: add --console"):
        main(["--shots", str(tmp_path / "shots"), "--minutes", "1"])
    assert not (tmp_path / "shots").exists()
