"""Config loading: defaults, validation errors that name file, key and expectation, show/check."""

from pathlib import Path

import pytest

from rig.config import ConfigError, SECTIONS, load_config
from rig.cli import main as vfish

EXAMPLE = Path(__file__).resolve().parents[2] / "config" / "example.toml"


def write(tmp_path, text):
    p = tmp_path / "rig.toml"
    p.write_text(text)
    return p


def test_defaults_without_a_file():
    c = load_config()
    assert c.fish.n_bones == 8 and abs(c.fish.fractions.sum() - 1) < 1e-12
    assert c.capture.source == "sim" and c.capture.fps == 200.0
    assert c.rig.endpoint("capture").startswith("ipc://")


def test_every_section_loads_with_defaults():
    c = load_config()
    for name in SECTIONS:
        assert getattr(c, name) is not None


def test_values_from_a_file(tmp_path):
    c = load_config(write(tmp_path, "[fish]\nn_bones = 4\nbone_fractions = [1, 1, 2, 4]\n[rig]\ncapture_endpoint = 'tcp://127.0.0.1:7000'\n"))
    assert c.fish.n_bones == 4
    assert list(c.fish.fractions) == [0.125, 0.125, 0.25, 0.5]
    assert c.rig.endpoint("capture") == "tcp://127.0.0.1:7000"


@pytest.mark.parametrize("text,match", [
    ("[fish]\nbones = 8\n", r"rig.toml: \[fish\] bones: unknown key"),
    ("[fishes]\n", r"\[fishes\]: unknown section"),
    ("[fish]\nn_bones = 'eight'\n", r"\[fish\] n_bones: expected an integer, got 'eight'"),
    ("[fish]\nn_bones = 0\n", r"\[fish\] n_bones: expected a value in \[1, 64\], got 0"),
    ("[fish]\nlength_mm = true\n", r"\[fish\] length_mm: expected a number"),
    ("[fish]\nn_bones = 3\nbone_fractions = [1, 2]\n", r"\[fish\] bone_fractions: expected 3 values"),
    ("[fish]\nbone_fractions = 'equal'\n", r"\[fish\] bone_fractions: expected a list of numbers"),
    ("[rig]\nlog_level = 'loud'\n", r"\[rig\] log_level: expected one of 'debug', 'info', 'warning', 'error', got 'loud'"),
    ("[rig]\nnodes = ['capture', 'projector']\n", r"unknown node 'projector'"),
    ("[capture]\nfps = -1\n", r"\[capture\] fps: expected a value in"),
    ("fish = 3\n", r"fish: expected a \[fish\] table"),
    ("[fish\n", r"not valid TOML"),
])
def test_errors_name_file_key_and_expectation(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_config(write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "nope.toml")


def test_not_utf8(tmp_path):
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe[fish]")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(p)


def test_show_round_trips(tmp_path, capsys):
    assert vfish(["config", "show"]) == 0
    text = capsys.readouterr().out
    again = load_config(write(tmp_path, text))
    assert again.to_dict() == load_config().to_dict()


def test_check_reports_one_line(tmp_path, capsys):
    bad = write(tmp_path, "[fish]\nn_bones = 100\n")
    assert vfish(["config", "check", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "n_bones" in err and str(bad) in err


@pytest.mark.parametrize("text, message", [
    ("[sim]\nfish_length_px = 4000\n", "sim camera: fish_length_px 4000 is too long for a tank of 1152x922 px"),
    ("[capture]\nwidth = 320\nheight = 240\n[sim]\nfish_length_px = 200\n", "fish_length_px 200 is too long for a tank of 288x216 px"),
    ('[capture]\nsource = "file"\nfile = "/nonexistent/clip.avi"\n', "[capture] file: /nonexistent/clip.avi: no such file"),
    ('[capture]\nsource = "file"\n', "[capture] file: no file given"),
    ('[animator]\nmotion_file = "/nonexistent/motion.json"\n', "[animator] /nonexistent/motion.json: no such motion file"),
    ('[display]\ntexture = "/nonexistent/molly.png"\n', "[display] /nonexistent/molly.png: no such texture image file"),
    ('[display]\nbackground_image = "/nonexistent/sand.png"\n', "[display] /nonexistent/sand.png: no such background image file"),
    ('[display]\nside_silhouette = "/nonexistent/side.png"\n', "[display] /nonexistent/side.png: no such silhouette image file"),
])
def test_check_asks_the_nodes_what_they_cannot_work_with(tmp_path, capsys, text, message):
    """Settings that load but that no node can run with (they only show with two sections together)."""
    bad = write(tmp_path, text)
    assert vfish(["config", "check", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err and str(bad) in err


@pytest.mark.parametrize("text", ["[sim]\nfish_length_px = 300\n", '[capture]\nsource = "file"\nfile = "{data}"\n'])
def test_check_passes_configs_the_nodes_can_work_with(tmp_path, capsys, text):
    clip = tmp_path / "clip.png"
    clip.write_bytes(b"not decoded by the check")
    ok = write(tmp_path, text.format(data=clip))
    assert vfish(["config", "check", str(ok)]) == 0
    assert capsys.readouterr().out.strip() == f"{ok}: ok"


def test_example_config_is_true_to_the_code(capsys):
    """The example in the repo is exactly what `vfish config show --help-lines` prints."""
    assert vfish(["config", "show", "--help-lines"]) == 0
    assert EXAMPLE.read_text() == capsys.readouterr().out
    load_config(EXAMPLE)
