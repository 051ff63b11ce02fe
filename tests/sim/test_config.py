"""The [sim] config section (sim.config)."""

import dataclasses

import pytest

from rig.config import ConfigError, build_section, load_config
from sim.config import SimConfig


def test_every_key_has_a_default_and_help():
    for f in dataclasses.fields(SimConfig):
        assert f.default is not dataclasses.MISSING, f.name
        assert f.metadata.get("help"), f.name


def test_defaults_are_realistic():
    s = SimConfig()
    assert s.noise_sigma > 0 and 0 < s.fin_opacity < 0.5 and s.distractor and s.reflections
    assert s.turn_rate_hz > 0 and s.pause_rate_hz > 0 and s.rest_at_s >= 0 and s.rest_s > 0
    from sim.config import fish_length_for

    assert s.fish_length_px == 0.0 and fish_length_for(1280, 1024, s) == 200.0 and s.background_level > 128 and s.fish_contrast > 0.3  # dark on bright
    assert s.blur_sigma > 0 and s.illumination_gradient > 0


def test_section_loads_through_the_rig_config(tmp_path):
    f = tmp_path / "rig.toml"
    f.write_text('[sim]\nnoise_sigma = 2\nwave = "standing"\ndistractor = false\n')
    sim = load_config(f).sim
    assert (sim.noise_sigma, sim.wave, sim.distractor) == (2.0, "standing", False)


@pytest.mark.parametrize(
    "table, match",
    [
        ({"noise_sigma": -1.0}, "noise_sigma"),
        ({"wave": "sideways"}, "wave"),
        ({"fin_opacity": 2.0}, "fin_opacity"),
        ({"distractor": 1}, "distractor"),
        ({"colour": "red"}, "unknown key"),
    ],
)
def test_bad_values_name_the_key(table, match):
    with pytest.raises(ConfigError, match=match):
        build_section("sim", table, "rig.toml")
