"""Every command and benchmark has --help; unknown ones are one-line errors."""

import pytest

from rig.benchreport import BENCHES
from rig.cli import COMMANDS, main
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
