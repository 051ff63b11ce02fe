"""systemd units: written for every configured node, clean under `systemd-analyze verify`, sandboxed within
the `systemd-analyze security` targets; the CLI finds the rig they start (one runtime directory), a lab
user in group vfish reaches it, and nodes started as the units start them record a session."""

import grp
import os
import pwd
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.cli import main as vfish
from rig.config import load_config
from rig.systemd import install, node_dropin, unit_nodes

ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")
needs_root = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("useradd") is None, reason="needs root and useradd")
HARDWARE = '[capture]\nsource = "v4l2"\ntrigger = "serial"\n'


def rig_config(tmp_path, section: str) -> Path:
    """A config file with ``section``; a camera other than the sim gets a calibration (the nodes need one)."""
    config = tmp_path / "rig.toml"
    if "v4l2" in section:
        from rig.calibration import save_calibration, sim_calibration_for

        save_calibration(sim_calibration_for(load_config()), tmp_path / "calibration.toml")
        section = f'[rig]\ncalibration = "{tmp_path / "calibration.toml"}"\n' + section
    config.write_text(section)
    return config


@pytest.fixture
def units(tmp_path):
    config = tmp_path / "rig.toml"
    config.write_text("[fish]\nn_bones = 6\n")
    directory = tmp_path / "units"
    assert vfish(["systemd", "install", "--config", str(config), "--dir", str(directory), "--data", str(tmp_path / "data")]) == 0
    return directory, config


def unit_settings(*texts) -> dict:
    """``Key=value`` lines of unit files (later ones win, lists collected), comments skipped."""
    settings: dict = {}
    for text in texts:
        for line in text.splitlines():
            if "=" in line and not line.startswith(("#", "[")):
                key, _, value = line.partition("=")
                settings.setdefault(key, []).append(value)
    return settings


def test_units_are_written_for_every_node(units, tmp_path):
    directory, config = units
    template = (directory / "vfish-node@.service").read_text()
    assert f"node %i --config {directory / 'rig.toml'}" in template
    for key in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "StartLimitBurst=", "RuntimeDirectory=vfish", "StandardOutput=journal",
                "RestartPreventExitStatus=78", "User=vfish\n", "Group=vfish\n", "RuntimeDirectoryMode=2770", "UMask=0007",
                f"WorkingDirectory={tmp_path / 'data'}\n", f"ReadWritePaths={tmp_path / 'data'}\n", "ProtectSystem=strict",
                "CapabilityBoundingSet=\n", "SystemCallFilter=@system-service", "RestrictAddressFamilies=AF_UNIX AF_INET AF_INET6",
                "DevicePolicy=closed", "Documentation=file://"):
        assert key in template, key
    target = (directory / "vfish.target").read_text()
    for node in ("capture", "tracker", "animator", "session"):
        assert f"vfish-node@{node}.service" in target
        assert (directory / f"vfish-node@{node}.service.d" / "vfish.conf").exists()
    assert "display" not in unit_settings(target)["Wants"][0]
    # the camera starts last: each node after the one downstream of it, every node after the recorder
    capture = (directory / "vfish-node@capture.service.d" / "vfish.conf").read_text()
    assert "After=vfish-node@tracker.service" in capture and "After=vfish-node@session.service" in capture
    # the display: a user unit of the desktop session
    (name,) = [n for n in unit_nodes(load_config(config)) if n.startswith("display")]
    display = unit_settings((directory / "user" / f"vfish-node@{name}.service").read_text())
    assert display["WantedBy"] == ["graphical-session.target"] and display["PartOf"] == ["graphical-session.target"]
    assert display["After"] == ["graphical-session.target"] and display["PassEnvironment"] == ["DISPLAY XAUTHORITY WAYLAND_DISPLAY XDG_RUNTIME_DIR"]
    assert display["ExecStart"][0].endswith(f"node {name} --config {directory / 'rig.toml'}")
    assert display["DeviceAllow"] == ["char-drm rw"] and display["ReadWritePaths"][-1] == "/run/vfish"
    installed = load_config(directory / "rig.toml")
    assert installed.rig.runtime_dir == "/run/vfish" and installed.fish.n_bones == 6


def test_only_configured_nodes(tmp_path):
    config = tmp_path / "rig.toml"
    config.write_text('[rig]\nnodes = ["capture", "tracker"]\n')
    install(str(config), tmp_path / "u", data=tmp_path / "data")
    assert "display" not in (tmp_path / "u" / "vfish.target").read_text()
    assert not (tmp_path / "u" / "user").exists()
    assert "After=vfish-node@tracker.service" not in (tmp_path / "u" / "vfish-node@tracker.service.d" / "vfish.conf").read_text()


@pytest.mark.parametrize("cores,display,tracker", [(2, None, None), (8, "CPUAffinity=7", "CPUAffinity=6")])
def test_affinity_defaults(cores, display, tracker):
    nodes = ["capture", "tracker", "animator", "display"]
    d, t = node_dropin("display", nodes, cores), node_dropin("tracker", nodes, cores)
    if display is None:
        assert "\nCPUAffinity" not in d and "\nCPUAffinity" not in t
    else:
        assert display in d and tracker in t


@pytest.mark.parametrize("section, capture", [("", ["PrivateDevices=yes"]),
                                              (HARDWARE, ["DeviceAllow=char-video4linux rw", "DeviceAllow=char-ttyACM rw"])])
def test_each_node_may_open_only_the_devices_it_needs(tmp_path, section, capture):
    config = rig_config(tmp_path, section)
    install(str(config), tmp_path / "u", data=tmp_path / "data")
    text = (tmp_path / "u" / "vfish-node@capture.service.d" / "vfish.conf").read_text()
    assert all(line in text for line in capture)
    for node in ("tracker", "animator", "session"):
        dropin = (tmp_path / "u" / f"vfish-node@{node}.service.d" / "vfish.conf").read_text()
        assert "PrivateDevices=yes" in dropin and "DeviceAllow" not in dropin


def test_bad_config_is_refused(tmp_path, capsys):
    config = tmp_path / "rig.toml"
    config.write_text("[fish]\nn_bones = -1\n")
    assert vfish(["systemd", "install", "--config", str(config), "--dir", str(tmp_path / "u")]) == 2
    assert "n_bones" in capsys.readouterr().err


def _analyze(*args, path: Path):
    env = {**os.environ, "SYSTEMD_UNIT_PATH": f"{path}:/usr/lib/systemd/user:"}
    return subprocess.run([ANALYZE, *args], cwd=path, env=env, capture_output=True, text=True, timeout=120)


@needs_analyze
def test_systemd_analyze_verify_is_clean(units):
    directory, _ = units
    names = ["vfish.target"] + [f"vfish-node@{n}.service" for n in ("capture", "tracker", "animator", "session")]
    for path, units_ in ((directory, names), (directory / "user", [p.name for p in (directory / "user").glob("*.service")])):
        proc = _analyze("verify", "--man=no", *units_, path=path)
        assert proc.returncode == 0, proc.stderr
        assert proc.stderr.strip() == "", proc.stderr  # systemd prints parse problems as warnings with status 0


@needs_analyze
@pytest.mark.parametrize("section", ["", HARDWARE], ids=["sim", "camera-and-trigger-box"])
def test_systemd_analyze_security_rates_every_unit_ok(tmp_path, section):
    """Targets: 3.0 ("OK") for the headless nodes, 5.0 for the display in the desktop session."""
    config = rig_config(tmp_path, section)
    install(str(config), tmp_path / "u", data=tmp_path / "data")
    scores = {}
    for path, name in [(tmp_path / "u", f"vfish-node@{n}.service") for n in ("capture", "tracker", "animator", "session")] + \
                      [(tmp_path / "u" / "user", p.name) for p in (tmp_path / "u" / "user").glob("*.service")]:
        proc = _analyze("security", "--offline=yes", name, path=path)
        found = re.search(r"Overall exposure level for \S+: (\d+\.\d)", proc.stdout)
        assert found, proc.stdout + proc.stderr
        scores[name.split("@")[1].split(".")[0]] = float(found.group(1))
    print(scores)
    assert all(v <= 3.0 for n, v in scores.items() if n != "display") and scores["display"] <= 5.0, scores


def test_the_cli_and_the_units_resolve_the_same_runtime_directory(units, monkeypatch):
    """`vfish status --config rig.toml` in a shell, and a node in the unit's environment (systemd sets
    $RUNTIME_DIRECTORY from RuntimeDirectory=), find the same sockets."""
    directory, _ = units
    settings = unit_settings((directory / "vfish-node@.service").read_text())
    unit_runtime = Path("/run") / settings["RuntimeDirectory"][0]
    config = load_config(directory / "rig.toml")
    for name in ("RUNTIME_DIRECTORY", "XDG_RUNTIME_DIR"):
        monkeypatch.delenv(name, raising=False)
    shell = config.rig.endpoint("capture")
    monkeypatch.setenv("RUNTIME_DIRECTORY", str(unit_runtime))
    assert config.rig.endpoint("capture") == shell == f"ipc://{unit_runtime}/capture.sock"


def test_user_units_use_the_user_runtime_directory(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "xdg"))
    config = tmp_path / "rig.toml"
    config.write_text("")
    install(str(config), tmp_path / "u", user=True, data=tmp_path / "data", config_dir=tmp_path / "u")
    assert load_config(tmp_path / "u" / "rig.toml").rig.runtime_dir == str(tmp_path / "xdg" / "vfish")
    template = (tmp_path / "u" / "vfish-node@.service").read_text()
    assert "User=" not in template and "RuntimeDirectoryMode=0700" in template
    (unit,) = (tmp_path / "u").glob("vfish-node@display*.service")
    display = unit_settings(unit.read_text())
    assert display["PartOf"] == ["graphical-session.target vfish.target"] and display["WantedBy"] == ["graphical-session.target"]
    assert display["RuntimeDirectory"] == ["vfish"]  # writable under ProtectSystem=strict: it binds its socket there
    names = [p.name for p in (tmp_path / "u").iterdir() if p.name.endswith((".service", ".target"))]
    if ANALYZE:
        proc = _analyze("verify", "--man=no", *names, path=tmp_path / "u")
        assert proc.returncode == 0 and proc.stderr.strip() == "", proc.stderr


def _as_user(uid: int, gid: int, groups: list[int], umask: int, fn) -> int:
    """Run ``fn()`` in a forked child as another user; returns its exit status (0: fn was true, 3: false)."""
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            os.setgroups(groups)
            os.setgid(gid)
            os.setuid(uid)
            os.umask(umask)
            code = 0 if fn() else 3
        except BaseException:
            import traceback

            traceback.print_exc()
        finally:
            os._exit(code)
    return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])


@needs_root
def test_a_lab_user_in_group_vfish_reaches_a_rig_run_by_the_service_account(tmp_path):
    """--create-user makes the vfish account and group; a node of the account binds its socket in a
    runtime directory as systemd makes it (RuntimeDirectoryMode=2770, UMask=0007), and a second user,
    in group vfish, connects to it. A user outside the group cannot."""
    import select
    import tempfile

    from rig import wire

    made = []
    lab, outsider = f"vfl{os.getpid() % 100000}", f"vfo{os.getpid() % 100000}"
    had_account = _exists(pwd.getpwnam, "vfish")
    had_group = _exists(grp.getgrnam, "vfish")
    base = Path(tempfile.mkdtemp(prefix="vfish-runtime-test-"))  # beside /run/vfish's place: reachable by every user
    stop_capture = None
    try:
        os.chmod(base, 0o755)
        config = tmp_path / "rig.toml"
        config.write_text("")
        assert vfish(["systemd", "install", "--config", str(config), "--dir", str(tmp_path / "u"), "--data", str(tmp_path / "data"),
                      "--create-user"]) == 0
        made += [("user", "vfish")] if not had_account else []
        made += [("group", "vfish")] if not had_group else []
        gid = grp.getgrnam("vfish").gr_gid
        for name, extra in ((lab, ["-G", "vfish"]), (outsider, [])):
            subprocess.run(["useradd", "--system", "--no-create-home", *extra, name], check=True, capture_output=True)
            made.insert(0, ("user", name))
        account = pwd.getpwnam("vfish")
        assert account.pw_gid == gid and account.pw_shell.endswith("nologin")
        runtime = base / "vfish"  # as systemd makes /run/vfish for the units
        runtime.mkdir()
        os.chown(runtime, account.pw_uid, gid)
        os.chmod(runtime, 0o2770)
        def bind_as(uid, user_gid, groups, umask, endpoint):
            """A publisher bound at ``endpoint`` by another user, until the returned stop() (a forked child)."""
            ready_r, ready_w = os.pipe()
            done_r, done_w = os.pipe()

            def publish():
                os.close(ready_r)
                pub = wire.Publisher(endpoint)
                os.write(ready_w, b"1")
                os.read(done_r, 1)  # until the test is done with it
                pub.close()
                return True

            child = os.fork()
            if child == 0:
                os._exit(_as_user(uid, user_gid, groups, umask, publish))
            os.close(ready_w)
            assert select.select([ready_r], [], [], 60)[0] and os.read(ready_r, 1) == b"1", f"{endpoint} was not bound"

            def stop():
                os.write(done_w, b"x")
                return os.waitstatus_to_exitcode(os.waitpid(child, 0)[1])

            return stop

        stop_capture = bind_as(account.pw_uid, gid, [], 0o007, f"ipc://{runtime}/capture.sock")
        sock = runtime / "capture.sock"
        assert sock.stat().st_gid == gid and sock.stat().st_mode & 0o060 == 0o060  # group vfish may connect

        def connect(path=sock):
            import socket

            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
                try:
                    s.connect(str(path))
                    return True
                except PermissionError:
                    return False

        lab_user, out_user = pwd.getpwnam(lab), pwd.getpwnam(outsider)
        assert _as_user(lab_user.pw_uid, lab_user.pw_gid, [gid], 0o022, connect) == 0
        assert _as_user(out_user.pw_uid, out_user.pw_gid, [], 0o022, connect) == 3
        # `vfish control` of the lab user (umask 022) binds the control socket: the account's nodes connect
        # to it, and the next one to bind it (here the account) takes its lock after it
        control = f"ipc://{runtime}/control.sock"
        stop_control = bind_as(lab_user.pw_uid, lab_user.pw_gid, [gid], 0o022, control)
        assert _as_user(account.pw_uid, gid, [], 0o007, lambda: connect(runtime / "control.sock")) == 0
        assert stop_control() == 0
        assert _as_user(account.pw_uid, gid, [], 0o007, lambda: wire.Publisher(control).close() is None) == 0
        assert stop_capture() == 0
        stop_capture = None
    finally:
        if stop_capture is not None:
            stop_capture()
        for kind, name in made:
            subprocess.run(["userdel" if kind == "user" else "groupdel", name], capture_output=True)
        shutil.rmtree(base, ignore_errors=True)


def _exists(lookup, name) -> bool:
    try:
        lookup(name)
        return True
    except KeyError:
        return False


def _unit_command(unit_text: str, instance: str) -> tuple[list[str], dict, str]:
    """ExecStart, the environment and the working directory a unit gives a node."""
    settings = unit_settings(unit_text)
    command = settings["ExecStart"][0].replace("%i", instance).split()
    env = dict(value.split("=", 1) for value in settings.get("Environment", []))
    return command, env, settings["WorkingDirectory"][0]


def test_nodes_started_as_the_units_start_them_are_all_up_and_record_a_session(tmp_path, monkeypatch):
    """User units with $XDG_RUNTIME_DIR in tmp: each node started with its unit's command line, environment
    and working directory (and $RUNTIME_DIRECTORY as systemd sets it); `vfish status --config F --once`
    with the installed config shows all four up; stopped, the session recorder leaves its folder."""
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "xdg"))
    config = tmp_path / "rig.toml"
    config.write_text('[capture]\nsource = "sim"\nwidth = 320\nheight = 256\nfps = 50\n[sim]\nfish_length_px = 60\n'
                      '[display]\nmode = "headless"\nwidth_px = 320\nheight_px = 180\n[rig]\nready_timeout_s = 20\nstats_interval_s = 0.5\n')
    units = tmp_path / "units"
    install(str(config), units, user=True, data=tmp_path / "data", config_dir=units)
    installed = units / "rig.toml"
    nodes = unit_nodes(load_config(installed))
    template = (units / "vfish-node@.service").read_text()
    runtime = tmp_path / "xdg" / "vfish"
    procs = {}
    try:
        for name in ["session", *reversed(nodes)]:  # the recorder first, then downstream first, as the units' After= order
            unit = units / f"vfish-node@{name}.service"
            command, env, cwd = _unit_command(unit.read_text() if unit.exists() else template, name)
            Path(cwd).mkdir(parents=True, exist_ok=True)
            env = {**os.environ, **env, "RUNTIME_DIRECTORY": str(runtime), "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
            env.pop("NOTIFY_SOCKET", None)
            procs[name] = subprocess.Popen(command, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 90
        while True:  # until every node is up (each says so in its stats), or the deadline
            proc = subprocess.run([sys.executable, "-m", "rig.cli", "status", "--config", str(installed), "--once", "--wait", "2"],
                                  capture_output=True, text=True, timeout=60)
            rows = {line.split()[0]: line.split()[1] for line in proc.stdout.splitlines()[1:] if line.strip()}
            if proc.returncode == 0 and len(rows) == 4 and set(rows.values()) == {"up"}:
                break
            dead = {n: (p.poll(), p.stderr.read()[-3000:]) for n, p in procs.items() if p.poll() is not None}
            assert not dead and time.monotonic() < deadline, (proc.stdout, proc.stderr, dead)
        assert sorted(rows) == sorted(nodes) and sorted(n.partition(".")[0] for n in rows) == ["animator", "capture", "display", "tracker"]
    finally:
        for p in procs.values():
            p.send_signal(signal.SIGTERM)
        codes = {n: p.wait(30) for n, p in procs.items()}
    assert codes == {n: 0 for n in procs}, {n: procs[n].stderr.read()[-2000:] for n in procs}
    (folder,) = (tmp_path / "data" / "sessions").iterdir()
    summary = __import__("json").loads((folder / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["frames"] > 0
    assert summary["stages"]["capture"]["counts"]["published"] > 0
    assert (folder / "poses.csv").exists() and (folder / "report.html").exists()


def test_a_relative_path_the_units_would_not_find_is_refused_at_install(tmp_path, monkeypatch, capsys):
    """The units run in the data folder: a motion file given relative to where install ran is not there."""
    from rig import body
    from rig.motion import motion_from_wave, save_motion

    monkeypatch.chdir(tmp_path)
    save_motion(tmp_path / "motion.json", motion_from_wave(body.StandingWave(freq_hz=5.0)).raw)
    config = tmp_path / "rig.toml"
    config.write_text('[animator]\nmotion_file = "motion.json"\n')
    assert vfish(["systemd", "install", "--config", str(config), "--dir", str(tmp_path / "u"), "--data", str(tmp_path / "data")]) == 2
    err = capsys.readouterr().err
    assert f"run by the units in {tmp_path / 'data'}" in err and "motion" in err and err.count("\n") == 1


def test_only_nodes_that_compile_no_code_deny_writable_executable_memory(tmp_path):
    """numba in the tracker maps the code it compiled executable: MemoryDenyWriteExecute would stop it."""
    config = tmp_path / "rig.toml"
    config.write_text("")
    install(str(config), tmp_path / "u", data=tmp_path / "data")
    for node, denied in (("capture", True), ("tracker", False), ("animator", True), ("session", True)):
        text = (tmp_path / "u" / f"vfish-node@{node}.service.d" / "vfish.conf").read_text()
        assert ("MemoryDenyWriteExecute=yes" in text) is denied, node
    assert "CacheDirectory=vfish" in (tmp_path / "u" / "vfish-node@.service").read_text()
