"""systemd units: written for every configured node, and clean under `systemd-analyze verify`."""

import os
import shutil
import subprocess

import pytest

from rig.cli import main as vfish
from rig.systemd import install, node_dropin


@pytest.fixture
def units(tmp_path):
    config = tmp_path / "rig.toml"
    config.write_text("[fish]\nn_bones = 6\n")
    directory = tmp_path / "units"
    assert vfish(["systemd", "install", "--config", str(config), "--dir", str(directory)]) == 0
    return directory, config


def test_units_are_written_for_every_node(units):
    directory, config = units
    template = (directory / "vfish-node@.service").read_text()
    assert f"node %i --config {config.resolve()}" in template
    for key in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "StartLimitBurst=", "RuntimeDirectory=vfish", "StandardOutput=journal",
                "RestartPreventExitStatus=78"):
        assert key in template
    target = (directory / "vfish.target").read_text()
    for node in ("capture", "tracker", "animator", "display"):
        assert f"vfish-node@{node}.service" in target
        assert (directory / f"vfish-node@{node}.service.d" / "vfish.conf").exists()
    # the camera starts last: each node after the one downstream of it
    assert "After=vfish-node@tracker.service" in (directory / "vfish-node@capture.service.d" / "vfish.conf").read_text()


def test_only_configured_nodes(tmp_path):
    config = tmp_path / "rig.toml"
    config.write_text('[rig]\nnodes = ["capture", "tracker"]\n')
    install(str(config), tmp_path / "u")
    assert "display" not in (tmp_path / "u" / "vfish.target").read_text()
    assert "After=" not in (tmp_path / "u" / "vfish-node@tracker.service.d" / "vfish.conf").read_text()


@pytest.mark.parametrize("cores,display,tracker", [(2, None, None), (8, "CPUAffinity=7", "CPUAffinity=6")])
def test_affinity_defaults(cores, display, tracker):
    nodes = ["capture", "tracker", "animator", "display"]
    d, t = node_dropin("display", nodes, cores), node_dropin("tracker", nodes, cores)
    if display is None:
        assert "\nCPUAffinity" not in d and "\nCPUAffinity" not in t
    else:
        assert display in d and tracker in t


def test_bad_config_is_refused(tmp_path, capsys):
    config = tmp_path / "rig.toml"
    config.write_text("[fish]\nn_bones = -1\n")
    assert vfish(["systemd", "install", "--config", str(config), "--dir", str(tmp_path / "u")]) == 2
    assert "n_bones" in capsys.readouterr().err


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verify_is_clean(units):
    directory, _ = units
    env = {**os.environ, "SYSTEMD_UNIT_PATH": f"{directory}:"}
    names = ["vfish.target"] + [f"vfish-node@{n}.service" for n in ("capture", "tracker", "animator", "display")]
    proc = subprocess.run(["systemd-analyze", "verify", "--man=no", *names], cwd=directory, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip() == "", proc.stderr  # systemd prints parse problems as warnings with status 0


def test_install_refuses_a_config_a_node_cannot_work_with(tmp_path, capsys):
    config = tmp_path / "rig.toml"
    config.write_text('[animator]\nmotion_file = "/nonexistent/motion.json"\n')
    assert vfish(["systemd", "install", "--config", str(config), "--dir", str(tmp_path / "units")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(config) in err and "no such motion file" in err
    assert not (tmp_path / "units").exists()
