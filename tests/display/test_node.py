"""The display node display.NAME in a thread: stimulus.NAME in, shown.NAME out, once per refresh."""

import threading

import pytest

from display.node import DisplayNode
from rig import wire
from rig.config import ConfigError, load_config
from tests.rig.support import wait_for as _wait_for


def wait_for(predicate, timeout=30.0, every=0.01):
    """A generous deadline: the shared machine can hold a node's thread up for seconds."""
    return _wait_for(predicate, timeout=timeout, every=every)

pytestmark = pytest.mark.gl

STIM = {"x_mm": 0.0, "y_mm": 0.0, "depth_mm": 0.0, "heading": 0.0, "bends": [0.0] * 7, "behaviour": "static", "t_show": 0}


def config_for(tmp_path, **rig):
    return load_config(None, {
        "rig": {"runtime_dir": str(tmp_path), "nodes": ["animator", "display"], "stats_interval_s": 0.2, **rig},
        "display": {"mode": "headless", "width_px": 64, "height_px": 36, "refresh_hz": 50.0, "marker": True},
    })


@pytest.fixture
def running(tmp_path, gl_surface):
    nodes = []

    def start(display="main", **rig):
        config = config_for(tmp_path, **rig)
        animator = wire.Publisher(config.rig.endpoint("animator"), hwm=100)
        node = DisplayNode(config, install_signals=False, display=display)
        sub = wire.Collector([config.rig.endpoint(f"display.{display}")], ["shown.", "stats."])
        thread = threading.Thread(target=node.run)
        thread.start()
        nodes.append((node, thread, animator, sub))
        return node, animator, sub

    yield start
    for node, thread, animator, sub in nodes:
        node.runtime.stop.set()
        thread.join(5)
        node.close()
        animator.close()
        sub.close()
    gl_surface.make_current()


def test_shown_every_refresh_with_the_next_latch_and_the_newest_stimulus(running):
    node, animator, sub = running()
    got = []
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or sum(m.topic == "shown.main" for m in got) >= 3)
    before = [m for m in got if m.topic == "shown.main"]
    assert all(m.header["stimulus_seq"] == -1 for m in before)  # the empty tank until the first stimulus
    for m in before:
        h = m.header
        assert h["t_latch"] < h["t_next"] and h["t_next"] > m.t["shown"]
        assert h["t_next"] - h["t_latch"] <= 20_000_000  # at most a period at 50 Hz
    # a stimulus published just before the announced latch is the one shown at that refresh
    last = before[-1].header
    wait_for(lambda: wire.now_ns() >= last["t_latch"] - 1_000_000, timeout=1.0, every=0.0002)
    sent = animator.publish("stimulus.main", dict(STIM, t_show=last["t_next"]), frame=7, t={"exposure": 1, "animated": wire.now_ns()})
    got = []
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.topic == "shown.main" and m.header["stimulus_seq"] == sent["seq"] for m in got))
    first = next(m for m in got if m.topic == "shown.main" and m.header["stimulus_seq"] == sent["seq"])
    assert first.frame == 7 and first.t["exposure"] == 1 and first.t["shown"] >= first.t["animated"]
    assert first.header["marker"] == 1  # the photodiode marker flipped for the new stimulus


def test_a_bad_stimulus_is_counted_and_the_refresh_goes_on(running):
    node, animator, sub = running()
    got = []
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.topic == "shown.main" for m in got))
    good = animator.publish("stimulus.main", STIM, frame=1, t={})
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.kind == "shown" and m.header["stimulus_seq"] == good["seq"] for m in got))
    animator.publish("stimulus.main", dict(STIM, bends=[0.0] * 3), frame=2, t={})  # decodes, cannot be drawn
    assert wait_for(lambda: node.runtime.counts["errors"] == 1)
    got = []
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or sum(m.kind == "shown" for m in got) >= 3)
    assert {m.header["stimulus_seq"] for m in got if m.kind == "shown"} == {good["seq"]}  # the good one stays up


def test_a_named_display_takes_its_own_stream_and_config(running):
    node, animator, sub = running("right", displays=["left", "right"])
    assert node.name == "display.right"
    assert animator.wait_for_subscribers("stimulus.right")  # no stimulus lost to a slow joiner
    got = []
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.topic == "shown.right" for m in got))
    animator.publish("stimulus.left", STIM, frame=3, t={})
    mine = animator.publish("stimulus.right", STIM, frame=4, t={})
    got = []
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.kind == "shown" and m.frame == 4 for m in got))
    shown = [m for m in got if m.kind == "shown"]
    assert {m.topic for m in shown} == {"shown.right"} and 3 not in {m.frame for m in shown}
    assert any(m.header["stimulus_seq"] == mine["seq"] for m in shown)
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.topic == "stats.display.right" and "missed.right" in m.header["figures"] for m in got))


def test_a_display_not_in_rig_displays_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match=r"display 'side': not in \[rig\] displays \(main\)"):
        DisplayNode(config_for(tmp_path), install_signals=False, display="side")


def test_control_look_switches_what_the_display_draws_from_the_next_refresh(running, tmp_path):
    """The trials node's control.look: the looks load once, the display draws the one named from the
    next refresh on and says so in shown.NAME; a look it does not have is refused in one line."""
    import cv2
    import numpy as np

    from rig.control import send_command

    red = np.zeros((20, 100, 4), np.uint8)
    red[..., 2], red[..., 3] = 255, 255  # BGRA: a red fish
    cv2.imwrite(str(tmp_path / "red.png"), red)
    node, animator, sub = running()
    config = node.config
    got = []
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.topic == "shown.main" for m in got))
    assert all(m.header["look"] == "" for m in got if m.kind == "shown")  # the display's own
    looks = {"red": {"texture": str(tmp_path / "red.png")}, "big": {"length_mm": 60.0, "tint": [1.0, 0.8, 0.6]}}
    answer = send_command(config, "look", {"looks": looks}, wait_s=30, target="display.main")  # at a trial's start
    assert answer.accepted and answer.reason == "looks loaded: big, red", answer
    answer = send_command(config, "look", {"look": "red", "looks": looks, "phase": "choice 1"}, wait_s=30, target="display.main")
    assert answer.accepted and answer.reason == "look red from the next refresh (phase choice 1)", answer  # loaded once
    assert node.presenter.scene.look == "red" and set(node.presenter.scene.looks) == {"", "red", "big"}
    got = []
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.kind == "shown" and m.header["look"] == "red" for m in got))
    answer = send_command(config, "look", {"look": "blue"}, wait_s=30, target="display.main")
    assert not answer.accepted and answer.reason == "no look 'blue' (loaded: red, big)", answer
    assert node.presenter.scene.look == "red"
    answer = send_command(config, "look", {"look": ""}, wait_s=30, target="display.main")
    assert answer.accepted and node.presenter.scene.look == ""
    bad = send_command(config, "look", {"look": "x", "looks": {"x": {"texture": str(tmp_path / "none.png")}}}, wait_s=30,
                       target="display.main")
    assert not bad.accepted and bad.reason == f"look 'x': {tmp_path / 'none.png'}: no such look's texture image file", bad


def test_a_look_for_a_stimulus_waits_for_that_stimulus(running):
    """control.look with ``stimulus``: the look changes at the refresh that draws the first stimulus of
    that name (the animator's switch), not before, so fish and look change together."""
    from rig.control import send_command

    node, animator, sub = running()
    assert animator.wait_for_subscribers("stimulus.main")
    animator.publish("stimulus.main", dict(STIM, stimulus="still"), frame=10, t={})
    got = []
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.kind == "shown" and m.frame == 10 for m in got))
    looks = {"dim": {"tint": [0.5, 0.5, 0.5]}}
    answer = send_command(node.config, "look", {"look": "dim", "looks": looks, "stimulus": "courting"}, wait_s=30, target="display.main")
    assert answer.accepted and answer.reason == "look dim with the first stimulus courting; loaded now: dim", answer
    animator.publish("stimulus.main", dict(STIM, stimulus="still"), frame=11, t={})
    got = []
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.kind == "shown" and m.frame == 11 for m in got))
    assert node.presenter.scene.look == "" and all(m.header["look"] == "" for m in got if m.kind == "shown")
    animator.publish("stimulus.main", dict(STIM, stimulus="courting"), frame=12, t={})
    got = []
    assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.kind == "shown" and m.frame == 12 for m in got))
    assert {m.header["look"] for m in got if m.kind == "shown" and m.frame == 12} == {"dim"}  # from its first refresh
    assert all(m.header["look"] == "" for m in got if m.kind == "shown" and m.frame == 11)
