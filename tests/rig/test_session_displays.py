"""The session record of a rig with several displays: one stimulus and shown CSV per display."""

import csv

from rig.config import load_config
from rig.session import SessionRecord
from rig.wire import Message


def stimulus(display, seq, x):
    return Message(f"stimulus.{display}", {"v": 1, "seq": seq, "frame": seq, "epoch": 0, "t": {"animated": 10 + seq},
                                           "t_show": 100 + seq, "x_mm": x, "y_mm": 0.0, "depth_mm": 5.0, "heading": 0.0,
                                           "bends": [0.0] * 7, "behaviour": "static"})


def shown(display, seq):
    return Message(f"shown.{display}", {"v": 1, "seq": seq, "frame": seq, "epoch": 0, "t": {"shown": 200 + seq},
                                        "stimulus_seq": seq, "refresh": seq + 1, "missed": 0})


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_several_displays_get_a_file_each(tmp_path):
    rec = SessionRecord(tmp_path / "s", load_config(None, {"rig": {"displays": ["left", "right"]}}))
    for m in (stimulus("left", 0, -10.0), stimulus("right", 0, 10.0), stimulus("left", 1, -11.0), shown("left", 0), shown("right", 0)):
        rec.add(m)
    rec.close()
    assert [r["x_mm"] for r in rows(tmp_path / "s" / "stimulus.left.csv")] == ["-10.0", "-11.0"]
    assert [r["x_mm"] for r in rows(tmp_path / "s" / "stimulus.right.csv")] == ["10.0"]
    assert [r["t_shown_ns"] for r in rows(tmp_path / "s" / "shown.right.csv")] == ["200"]
    assert not (tmp_path / "s" / "stimulus.csv").exists()


def test_one_display_keeps_stimulus_csv(tmp_path):
    rec = SessionRecord(tmp_path / "s", load_config(None))
    rec.add(stimulus("main", 0, 3.0))
    rec.add(shown("main", 0))
    rec.close()
    assert [r["x_mm"] for r in rows(tmp_path / "s" / "stimulus.csv")] == ["3.0"]
    assert rows(tmp_path / "s" / "shown.csv")[0]["stimulus_seq"] == "0"
