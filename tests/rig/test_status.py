"""`vfish status` says when no rig is running (with or without --once, after --wait), and a closed pipe
ends any command quietly."""

import subprocess
import sys

import pytest

from rig.cli import main as vfish
from rig.config import load_config
from rig.node import nodes_in_run


@pytest.fixture
def empty_rig(tmp_path):
    config = tmp_path / "rig.toml"
    config.write_text(f'[rig]\nruntime_dir = "{tmp_path / "run"}"\n')
    return config


@pytest.mark.parametrize("once", [True, False])
def test_status_without_a_rig_says_so_after_wait(empty_rig, tmp_path, capsys, once):
    assert vfish(["status", "--config", str(empty_rig), "--wait", "0.2", *(["--once"] if once else [])]) == 1
    out, err = capsys.readouterr()
    assert out == ""
    nodes = ", ".join(nodes_in_run(load_config(empty_rig)))  # capture, tracker, animator, display.main
    assert err == (f"vfish status: no rig is running: no stats from {nodes} within 0.2 s "
                   f"in the runtime directory {tmp_path / 'run'}; is it running with this config (--config)?\n")


def test_a_closed_pipe_ends_quietly(tmp_path):
    # the reader goes away before the command writes: what `vfish config show | head -1` does at worst
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "config", "show", "--help-lines"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(60) == 141
    assert err == b""


@pytest.mark.parametrize("argv", [["sim"], ["run"], ["track"], ["eval"], ["learn"], ["render"], ["status"], ["control"],
                                  ["config"], ["systemd", "install"], ["synth"], ["node", "session"]])
def test_the_main_commands_show_an_example(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        vfish([*argv, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert f"\nexamples:\n  vfish {argv[0]}" in out or "\nexamples:\n  vfish synth" in out, out


def test_bench_lists_examples(capsys):
    assert vfish(["bench", "--help"]) == 0
    assert "examples:\n  vfish bench latency" in capsys.readouterr().out
