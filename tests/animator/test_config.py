"""animator.config: the [animator] section."""

import dataclasses

import pytest

from animator.config import BEHAVIOURS, AnimatorConfig
from rig.config import ConfigError, build_section, load_config


def test_every_key_has_a_default_and_help():
    cfg = AnimatorConfig()
    for f in dataclasses.fields(cfg):
        assert f.metadata.get("help"), f.name
    assert cfg.behaviour in BEHAVIOURS and cfg.generator == "auto"


def test_loads_through_the_rig_config(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text("[animator]\nbehaviour = \"court\"\nmax_speed_bl_s = 3\nrules = true\n")
    c = load_config(p).animator
    assert c.behaviour == "court" and c.max_speed_bl_s == 3.0 and c.rules is True


@pytest.mark.parametrize("table, match", [
    ({"behaviour": "dance"}, "behaviour: expected one of"),
    ({"near_behaviour": "sleep"}, "near_behaviour: expected one of"),
    ({"max_speed_bl_s": -1.0}, "max_speed_bl_s: expected a value in"),
    ({"transition": 0.3}, "transition: expected a value in"),
    ({"min_depth_mm": 50.0, "max_depth_mm": 10.0}, "min_depth_mm: expected <= max_depth_mm"),
    ({"min_freq_hz": 5.0, "max_freq_hz": 1.0}, "min_freq_hz: expected <= max_freq_hz"),
    ({"speed": 1.0}, "unknown key"),
    ({"run_min_beats": 3.0}, "renamed: min_beats"),
    ({"body_frame": "run"}, "removed: the body frame follows the swimming course"),
    ({"behaviour": "playback"}, "behaviour: 'playback' needs playback_session"),
    ({"rules": True, "lost_behaviour": "playback"}, "lost_behaviour: 'playback' needs playback_session"),
])
def test_bad_values_name_the_key(table, match):
    with pytest.raises(ConfigError, match=match):
        build_section("animator", table, "f.toml")
