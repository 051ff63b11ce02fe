"""Every command and benchmark has --help; unknown ones are one-line errors."""

import argparse
import re

import pytest

from rig.benchreport import BENCHES
from rig.cli import COMMANDS, frame_size, main
from rig.nodes import NODES


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_has_help(name, capsys):
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"]) if name not in ("bench", "node") else (_ for _ in ()).throw(SystemExit(main([name, "--help"])))
    assert exc.value.code == 0
    assert len(capsys.readouterr().out) > 50


@pytest.mark.parametrize("name", sorted(BENCHES))
def test_every_bench_has_help(name, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", name, "--help"])
    assert exc.value.code == 0
    assert "usage: vfish bench" in capsys.readouterr().out


@pytest.mark.parametrize("name", sorted(NODES))
def test_every_node_has_help(name, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["node", name, "--help"])
    assert exc.value.code == 0


def test_top_level_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in COMMANDS)


def test_unknown_command(capsys):
    assert main(["fly"]) == 2
    assert "unknown command 'fly'" in capsys.readouterr().err


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("vfish ")


@pytest.mark.parametrize("text, ok", [
    ("1280x1024", (1280, 1024)), ("640X480", (640, 480)), ("16x16384", (16, 16384)), ("15x100", None),
    ("100x16385", None), ("0x0", None), ("-640x480", None), ("big", None), ("640x", None), ("1x2x3", None),
])
def test_frame_size_argument_type(text, ok):
    if ok is None:
        with pytest.raises(argparse.ArgumentTypeError, match=re.escape(repr(text))):
            frame_size(text)
    else:
        assert frame_size(text) == ok


@pytest.mark.parametrize("argv, option", [
    (["sim", "--fps", "0"], "--fps"),
    (["sim", "--size", "8x8"], "--size"),
    (["status", "--once", "--wait", "-1"], "--wait"),
    (["control", "behaviour", "mirror", "--wait", "-1"], "--wait"),
    (["bench", "sim", "--frames", "0"], "--frames"),
    (["bench", "sim", "--threads", "0"], "--threads"),
    (["bench", "render", "--frames", "0"], "--frames"),
    (["bench", "render", "--warmup", "-1"], "--warmup"),
    (["bench", "record", "--seconds", "-1"], "--seconds"),
    (["bench", "record", "--minutes", "0"], "--minutes"),
    (["bench", "record", "--size", "0x0"], "--size"),
    (["bench", "wire", "--size", "big"], "--size"),
    (["bench", "track", "--length", "0"], "--length"),
    (["bench", "track", "--size", "10x10"], "--size"),
    (["bench", "soak", "--size", "x"], "--size"),
    (["bench", "latency", "--size", "5x5"], "--size"),
])
def test_commands_refuse_a_bad_number_or_size_with_one_line(argv, option, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"error: argument {option}" in err


def test_animator_bench_refuses_no_poses(capsys):
    from animator.bench import main as animator_bench

    with pytest.raises(SystemExit) as exc:
        animator_bench(["-n", "0"])
    assert exc.value.code == 2 and "argument -n" in capsys.readouterr().err
