"""One rig per runtime directory, one publisher per ipc path: rig.lockfile and where it is used."""

import argparse
import os
import subprocess
import sys

import pytest

from rig import lockfile
from rig.cli import positive
from rig.config import load_config
from rig.errors import CommandError
from rig.launch_cli import run_main, sim_main
from rig.riglock import claim_rig


def test_claim_refuses_a_second_holder_and_names_the_first(tmp_path):
    path = tmp_path / "x.lock"
    fd = lockfile.claim(path)
    try:
        assert path.read_text() == f"{os.getpid()}\n"
        with pytest.raises(lockfile.LockBusy) as err:
            lockfile.claim(path)
        assert err.value.holder == str(os.getpid())
    finally:
        os.close(fd)
    os.close(lockfile.claim(path))  # given up with its descriptor


def test_the_lock_of_a_killed_process_is_free_again(tmp_path):
    path = tmp_path / "x.lock"
    holder = subprocess.Popen([sys.executable, "-c", f"from rig import lockfile; import time; lockfile.claim({str(path)!r}); "
                               "print('held', flush=True); time.sleep(60)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(lockfile.LockBusy, match=f"pid {holder.pid}"):
            lockfile.claim(path)
    finally:
        holder.kill()
        holder.wait()
    os.close(lockfile.claim(path))  # its pid is still in the file, but nobody holds the lock


def _config_file(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text(f'[rig]\nnodes = ["capture"]\nruntime_dir = "{tmp_path / "run"}"\n')
    return cfg


@pytest.mark.parametrize("main", [sim_main, run_main])
def test_a_second_rig_is_refused_before_it_writes_a_session(tmp_path, main):
    cfg = _config_file(tmp_path)
    held = claim_rig(load_config(str(cfg)))
    try:
        with pytest.raises(CommandError, match=rf"another rig \(pid {os.getpid()}\) is running with \[rig\] runtime_dir "
                                                rf"{tmp_path / 'run'}: stop it first"):
            main(["--config", str(cfg), "--sessions", str(tmp_path / "sessions"), "--seconds", "1", "--quiet"])
        with pytest.raises(CommandError, match="another rig"):
            main(["--config", str(cfg), "--record", str(tmp_path / "rec"), "--seconds", "1", "--quiet"])
    finally:
        os.close(held)
    assert not (tmp_path / "sessions").exists() and not (tmp_path / "rec").exists()


def test_claim_rig_names_a_runtime_dir_it_cannot_make(tmp_path):
    (tmp_path / "file").write_text("")
    cfg = tmp_path / "rig.toml"
    cfg.write_text(f'[rig]\nruntime_dir = "{tmp_path / "file" / "run"}"\n')
    with pytest.raises(CommandError, match=r"\[rig\] runtime_dir .*file/run: cannot create it"):
        claim_rig(load_config(str(cfg)))


@pytest.mark.parametrize("kind, zero, text, ok", [
    (float, False, "2.5", 2.5), (float, False, "0", None), (float, False, "-1", None), (float, False, "nan", None),
    (float, False, "inf", None), (float, True, "0", 0.0), (float, True, "-0.1", None), (int, False, "3", 3),
    (int, False, "0", None), (int, False, "2.5", None), (int, True, "0", 0), (float, False, "x", None),
])
def test_positive_argument_types(kind, zero, text, ok):
    parse = positive(kind, zero=zero)
    if ok is None:
        with pytest.raises(argparse.ArgumentTypeError, match=repr(text)):
            parse(text)
    else:
        value = parse(text)
        assert value == ok and type(value) is kind


def test_a_rig_is_refused_where_a_node_outside_a_launcher_holds_its_endpoint(tmp_path):
    from rig import wire

    cfg = _config_file(tmp_path)
    config = load_config(str(cfg))
    (tmp_path / "run").mkdir()
    node = wire.Publisher(config.rig.endpoint("capture"))  # as a capture node started by systemd would
    try:
        with pytest.raises(CommandError, match=rf"capture.sock: another process \(pid {os.getpid()}\) publishes there, a capture "
                                                r"node outside this launcher"):
            sim_main(["--config", str(cfg), "--sessions", str(tmp_path / "sessions"), "--seconds", "1", "--quiet"])
    finally:
        node.close()
    assert not (tmp_path / "sessions").exists()
    os.close(claim_rig(config))  # and free once that node has gone
