"""Named displays in the config: [rig] displays, [display.NAME] over [display], [animator.NAME] over
[animator], an endpoint per display, and the sim's displays all headless."""

import pytest

from rig.config import ConfigError, load_config
from rig.launch_cli import load_sim_config
from rig.node import nodes_in_run, topics_of

TWO = """
[rig]
runtime_dir = "/run/vfish-test"
displays = ["left", "right"]
[display]
refresh_hz = 60.0
width_px = 1920
[display.left]
refresh_hz = 144.0
mode = "window"
[animator]
behaviour = "court"
[animator.right]
behaviour = "static"
"""


@pytest.fixture
def two(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(TWO)
    return path


def test_named_tables_override_their_section_for_one_display(two):
    c = load_config(two)
    assert (c.named("display", "left").refresh_hz, c.named("display", "right").refresh_hz) == (144.0, 60.0)
    assert c.named("display", "left").width_px == 1920  # the rest from [display]
    assert (c.named("animator", "left").behaviour, c.named("animator", "right").behaviour) == ("court", "static")
    assert c.display.refresh_hz == 60.0  # [display] itself is unchanged
    assert c.named_tables("display") == {"left": {"refresh_hz": 144.0, "mode": "window"}}


def test_the_effective_config_keeps_the_named_tables(two, tmp_path):
    again = tmp_path / "again.toml"
    again.write_text(load_config(two).to_toml())
    c = load_config(again)
    assert c.named("display", "left").refresh_hz == 144.0 and c.named("animator", "right").behaviour == "static"


@pytest.mark.parametrize("text, match", [
    ('[display.side]\nrefresh_hz = 50.0\n', r"\[display.side\]: no display 'side' in \[rig\] displays \(main\)"),
    ('[rig]\ndisplays = ["left"]\n[display.left]\nrefresh_hz = 0.5\n', r"\[display.left\] refresh_hz: expected a value in \[1.0, 1000.0\]"),
    ('[rig]\ndisplays = ["left"]\n[animator.left]\nwobble = 1\n', r"\[animator.left\] wobble: unknown key"),
    ('[rig]\ndisplays = []\n', r"displays: expected at least one display name"),
    ('[rig]\ndisplays = ["left", "left"]\n', r"displays: a name appears twice"),
    ('[rig]\ndisplays = ["no good"]\n', r"displays: 'no good' is not a display name"),
])
def test_bad_display_tables_name_the_table_and_key(tmp_path, text, match):
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_config(path)


def test_a_node_topics_and_an_endpoint_per_display(two):
    c = load_config(two)
    assert nodes_in_run(c) == ["capture", "tracker", "animator", "display.left", "display.right"]
    assert topics_of("display.right", c) == (["shown.right"], ("animator", "stimulus.right"))
    assert topics_of("animator", c) == (["stimulus.left", "stimulus.right"], ("tracker", "pose"))
    assert c.rig.endpoint("display.left") == "ipc:///run/vfish-test/display.left.sock"
    assert c.rig.endpoint("display.right") == "ipc:///run/vfish-test/display.right.sock"
    tcp = load_config(None, {"rig": {"displays": ["a", "b"], "display_endpoint": "tcp://127.0.0.1:5600"}})
    assert [tcp.rig.endpoint(f"display.{d}") for d in "ab"] == ["tcp://127.0.0.1:5600", "tcp://127.0.0.1:5601"]
    one = load_config(None, {"rig": {"runtime_dir": "/run/x"}})
    assert one.rig.endpoint("display.main") == one.rig.endpoint("display") == "ipc:///run/x/display.sock"


def test_the_sim_runs_every_named_display_headless(two):
    c = load_sim_config(str(two), {}, (320, 180))
    for d in ("left", "right"):
        n = c.named("display", d)
        assert (n.mode, n.width_px, n.height_px) == ("headless", 320, 180)
    assert c.named("display", "left").refresh_hz == 144.0  # its other keys kept
