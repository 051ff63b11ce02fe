"""animator.bench: the measurement runs and reports in the one benchmark shape (no timing asserts)."""

import json

from animator.bench import main, measure


def test_measure_gives_one_sample_per_pose():
    out = measure(5, behaviours=("cruise", "hover"))
    assert sorted(out) == ["pose_to_stimulus_cruise", "pose_to_stimulus_hover", "stimulus_cruise", "stimulus_hover"]
    assert all(v.shape == (5,) and (v > 0).all() for v in out.values())


def test_main_writes_the_report(tmp_path, capsys):
    p = tmp_path / "r.json"
    assert main(["-n", "3", "-o", str(p)]) == 0
    rep = json.loads(p.read_text())
    assert rep["bench"] == "animator" and rep["figures"]["stimulus_court"]["n"] == 3
    assert "pose_to_stimulus_follow" in capsys.readouterr().out
