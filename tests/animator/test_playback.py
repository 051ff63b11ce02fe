"""animator.playback: replaying a session's stimulus.csv (the yoked control)."""

import math

import pytest

from animator.behaviour import Animator
from animator.config import AnimatorConfig
from animator.playback import PlaybackError, read_stimulus
from rig.config import FishConfig

HEADER = "t_show_ns,frame,x_mm,y_mm,depth_mm,heading,behaviour," + ",".join(f"bend_{i:02d}" for i in range(7))


def write_session(folder, rows, header=HEADER):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "stimulus.csv").write_text(header + "\n" + "\n".join(rows) + ("\n" if rows else ""))
    return folder


def row(t_ns, frame, x, depth, heading, bend, behaviour="cruise"):
    return f"{t_ns},{frame},{x},0.0,{depth},{heading},{behaviour}," + ",".join([str(bend)] * 7)


def three_rows():
    # 0.0 s, 0.1 s, 0.2 s; the heading crosses pi (unwrapped for interpolation)
    return [row(1_000_000_000, 0, 0.0, 10.0, 3.0, 0.0), row(1_100_000_000, 1, 10.0, 20.0, -3.0, 0.1, "court"),
            row(1_200_000_000, 2, 20.0, 20.0, -3.0, 0.2, "court")]


def test_read_and_interpolate(tmp_path):
    tr = read_stimulus(write_session(tmp_path / "s", three_rows()), n_bends=7)
    assert tr.duration_s == pytest.approx(0.2)
    s = tr.at(0.05, loop=False)
    assert s["x_mm"] == pytest.approx(5.0) and s["depth_mm"] == pytest.approx(15.0)
    assert s["heading"] == pytest.approx(math.pi, abs=1e-9) or s["heading"] == pytest.approx(-math.pi, abs=1e-9)
    assert s["bends"] == pytest.approx([0.05] * 7) and s["behaviour"] == "cruise"
    assert tr.at(0.25, loop=True)["x_mm"] == pytest.approx(5.0)
    assert tr.at(5.0, loop=False)["x_mm"] == pytest.approx(20.0)


@pytest.mark.parametrize("rows, header, match", [
    (["1,0,0,0,0,0,cruise,0,0,0,0,0,0,0"], HEADER, "at least 2 stimulus rows"),
    (three_rows()[:1] + ["x,1,0,0,0,0,cruise,0,0,0,0,0,0,0"], HEADER, "line 3: column t_show_ns: not a number"),
    (three_rows()[:1] + ["2000000000,1,0,0,0,0,cruise,0,0"], HEADER, "line 3: expected 14 values, got 9"),
    (three_rows()[1:2] + three_rows()[:1], HEADER, "line 3: t_show_ns goes back in time"),
    (three_rows()[:1] * 3, HEADER, "stimuli for at least 2 refreshes, got 1"),
    (three_rows(), "t,frame,x_mm", "line 1: expected columns"),
    (three_rows(), HEADER.replace("bend_03", "bend_3"), "bend columns must be"),
])
def test_malformed_files_say_where(tmp_path, rows, header, match):
    with pytest.raises(PlaybackError, match=match):
        read_stimulus(write_session(tmp_path / "s", rows, header))


def test_several_stimuli_for_one_refresh_keep_the_newest(tmp_path):
    rows = three_rows()
    rows.insert(1, row(1_000_000_000, 0, 99.0, 10.0, 3.0, 0.0))  # a second stimulus for the first refresh
    tr = read_stimulus(write_session(tmp_path / "s", rows), n_bends=7)
    assert tr.at(0.0, loop=False)["x_mm"] == pytest.approx(99.0) and tr.duration_s == pytest.approx(0.2)


def test_a_real_session_of_the_loop_replays(tmp_path):
    """The stimulus.csv that `vfish sim` writes is what playback reads (the animator publishes one
    stimulus per refresh and one per new pose, so refreshes repeat)."""
    from rig.config import load_config
    from rig.session import SessionRecord
    from rig.wire import Message

    config = load_config()
    rec = SessionRecord(tmp_path / "session", config)
    for i, t in enumerate([10, 10, 20, 20, 20, 30]):
        header = {"v": 1, "seq": i, "frame": i, "t": {}, "x_mm": float(i), "y_mm": 0.0, "depth_mm": 5.0, "heading": 0.0,
                  "bends": [0.01] * 7, "behaviour": "cruise", "t_show": t * 1_000_000}
        rec.add(Message("stimulus", header))
    rec.close()
    tr = read_stimulus(tmp_path / "session", n_bends=7)
    assert tr.duration_s == pytest.approx(0.02)
    assert tr.at(0.0, loop=False)["x_mm"] == pytest.approx(1.0) and tr.at(0.01, loop=False)["x_mm"] == pytest.approx(4.0)


def test_missing_file_and_wrong_chain(tmp_path):
    with pytest.raises(PlaybackError, match="stimulus.csv: no such file"):
        read_stimulus(tmp_path / "nowhere")
    with pytest.raises(PlaybackError, match="7 bend columns, the \\[fish\\] chain has 4"):
        read_stimulus(write_session(tmp_path / "s", three_rows()), n_bends=4)


def test_playback_behaviour_replays_the_stream(tmp_path):
    session = write_session(tmp_path / "s", three_rows())
    a = Animator(AnimatorConfig(playback_session=str(session), playback_loop=False), FishConfig())
    a.stimulus(10**9)
    a.set_behaviour("playback")
    t0 = 7 * 10**9
    s0 = a.stimulus(t0)
    s1 = a.stimulus(t0 + 150_000_000)
    assert (s0["x_mm"], s0["behaviour"]) == (0.0, "playback")
    assert s1["x_mm"] == pytest.approx(15.0) and s1["bends"] == pytest.approx([0.15] * 7)
    # switching away carries on from where the recording was
    a.set_behaviour("hover")
    s2 = a.stimulus(t0 + 160_000_000)
    assert abs(s2["x_mm"] - 15.0) < 1.0


def test_playback_without_a_readable_session(tmp_path):
    a = Animator(AnimatorConfig(playback_session=str(tmp_path / "missing")), FishConfig())
    with pytest.raises(PlaybackError, match="no such file"):
        a.set_behaviour("playback")
    assert a.behaviour == "cruise"


@pytest.mark.parametrize("cut", [5, 40])
def test_a_torn_last_row_is_dropped_with_a_warning(tmp_path, caplog, cut):
    """A full disk or a kill leaves the last row without its newline: the rows before it still play."""
    folder = write_session(tmp_path / "s", three_rows())
    text = (folder / "stimulus.csv").read_text()
    (folder / "stimulus.csv").write_text(text + row(1_300_000_000, 3, 30.0, 20.0, -3.0, 0.3)[:cut])
    with caplog.at_level("WARNING", logger="animator.playback"):
        tr = read_stimulus(folder, n_bends=7)
    assert tr.duration_s == pytest.approx(0.2)
    assert any("torn last row" in r.getMessage() and "line 5" in r.getMessage() for r in caplog.records)


def test_a_bad_row_that_is_not_the_last_is_still_an_error(tmp_path):
    rows = three_rows()
    rows.insert(1, rows[1][:20])
    with pytest.raises(PlaybackError, match="line 3: expected 14 values"):
        read_stimulus(write_session(tmp_path / "s", rows), n_bends=7)
