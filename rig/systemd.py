"""``vfish systemd install``: one systemd unit per node, a session unit and a target that starts the rig.

What it writes, for system units (the default) into ``--dir DIR`` or ``/etc/systemd/system``:

- ``vfish-node@.service``: a template, one instance per node (``vfish-node@tracker.service``):
  ``ExecStart = vfish node %i --config F``, ``Type=notify`` (each node says READY once the next node
  downstream has subscribed) with a watchdog the node feeds, ``Restart=on-failure`` with a start limit
  (but not after exit status 78, a wrong config: ``RestartPreventExitStatus``), logs to the journal
  (``journalctl -u vfish-node@tracker``), run as the service account (``User=``, ``--run-as``; ``Group=vfish``)
  in the rig's data folder (``WorkingDirectory=``, ``--data``), sandboxed (:data:`HARDENING`), and the
  runtime directory ``vfish`` (``/run/vfish``, group ``vfish``, mode 2770) for the ipc sockets;
- ``vfish-node@NAME.service.d/vfish.conf``: per node, the start order (each node after the one downstream
  of it, so the camera starts last), the devices it may open and its real-time knobs;
- ``vfish-node@session.service.d``: the session recorder (:mod:`rig.session_node`), started first, which
  writes one session folder per start of the target under ``DATA/sessions/``, as ``vfish run`` does;
- ``vfish.target``: wants every configured node; ``systemctl start vfish.target`` starts the rig;
- the config the units run with, ``rig.toml`` (``/etc/vfish/``, or DIR): the given config with ``[rig]
  runtime_dir`` set to the units' runtime directory, so ``vfish status --config`` and ``vfish control
  --config`` with that file find the rig.

The display runs in the lab's graphical session, as a user unit of the desktop user (into ``DIR/user`` or
``/etc/systemd/user``; enable it with ``systemctl --global enable vfish-node@display.main.service``):
``WantedBy=graphical-session.target``, ``After=``/``PartOf=`` it, so it starts when the desktop is up and
stops with it; the session's ``DISPLAY``, ``XAUTHORITY`` and ``WAYLAND_DISPLAY`` come from the user
manager's environment (GNOME and KDE import them; elsewhere run ``systemctl --user import-environment
DISPLAY XAUTHORITY WAYLAND_DISPLAY`` in the session's startup). The desktop user must be in group ``vfish``
to reach ``/run/vfish``. A window on the desktop (GLFW, fullscreen on ``[display] monitor``) rather than
KMS/DRM: it keeps the monitor's compositor, vsync and the driver's swap timing that the display's latch
measures, and works on the lab's desktop PC with any GPU; DRM would need the seat's master (no desktop
at all on that PC) and a GBM path that GLFW does not have.

With ``--user`` every unit is a user unit in ``~/.config/systemd/user`` (the runtime directory
``$XDG_RUNTIME_DIR/vfish``, the data folder ``~/vfish``).

Real-time knobs, set per node in its drop-in (edit them there; ``systemctl daemon-reload`` after):
``Nice=`` (display -10, capture, tracker, animator -5), ``CPUAffinity=`` (with 4 or more cores the
display gets the last core to itself and the tracker the one before it), ``CPUSchedulingPolicy=fifo``
(commented out in the display's drop-in: a runaway real-time process can starve the machine), and
``IOSchedulingClass=`` for the capture node when it records.

(Longer than most modules: the unit files are written out here in full, as the lab reads them.)

Longer than most modules: the unit texts, each node's sandbox and devices, and the installer that
writes and checks them are one job (what the rig's units say); split, each part would need the others'
tables.
"""

from __future__ import annotations

import argparse
import grp
import os
import pwd
import shutil
import subprocess
import sys
from pathlib import Path

from rig.cli import examples
from rig.config import load_config
from rig.errors import CommandError
from rig.node import EXIT_CONFIG, PIPELINE, nodes_in_run
from rig.nodes import check_nodes, node_available

#: the group of the runtime directory and the data folder: lab users in it reach the rig
GROUP = "vfish"
#: the service account ``--create-user`` makes
ACCOUNT = "vfish"
README_SECTION = "under-systemd"

#: every node's sandbox (systemd.exec(5)); ``systemd-analyze security`` rates the result (README)
HARDENING = """\
ProtectSystem=strict
ReadWritePaths={data}
PrivateTmp=yes
ProtectHome={protect_home}
NoNewPrivileges=yes
ProtectKernelTunables=yes
ProtectKernelModules=yes
ProtectKernelLogs=yes
ProtectControlGroups=yes
ProtectClock=yes
ProtectHostname=yes
ProtectProc=invisible
RestrictNamespaces=yes
RestrictSUIDSGID=yes
LockPersonality=yes
KeyringMode=private
RestrictAddressFamilies=AF_UNIX AF_INET AF_INET6
IPAddressDeny={ip_deny}
IPAddressAllow=localhost
CapabilityBoundingSet=
AmbientCapabilities=
SystemCallFilter=@system-service
SystemCallFilter=~@privileged
SystemCallErrorNumber=EPERM
SystemCallArchitectures=native
DevicePolicy=closed
UMask=0007
"""

TEMPLATE = """\
# Virtual fish: one node of the rig (the instance name is the node: capture, tracker, animator, ...).
# Written by `vfish systemd install`; start the whole rig with `systemctl{user} start vfish.target`.
[Unit]
Description=Virtual fish %i node
Documentation={doc}
PartOf=vfish.target
StartLimitIntervalSec=120
StartLimitBurst={burst}

[Service]
Type=notify
NotifyAccess=main
ExecStart={exe} node %i --config {config}
{account}WorkingDirectory={data}
Restart=on-failure
RestartPreventExitStatus={exit_config}
RestartSec=1
WatchdogSec={watchdog}
TimeoutStartSec={start_timeout}
TimeoutStopSec=5
KillSignal=SIGTERM
RuntimeDirectory=vfish
RuntimeDirectoryMode={runtime_mode}
RuntimeDirectoryPreserve=yes
CacheDirectory=vfish
Environment=PYTHONUNBUFFERED=1
Environment=LP_NUM_THREADS=1
Environment=OMP_NUM_THREADS=1
Environment=VFISH_MONITOR_TOPICS={monitor}
StandardOutput=journal
StandardError=journal
SyslogIdentifier=vfish-%i
{hardening}
[Install]
WantedBy=vfish.target
"""

DISPLAY_UNIT = """\
# Virtual fish: display {name}, fullscreen on [display] monitor of the lab's graphical session.
# Written by `vfish systemd install`; a user unit, started with the desktop session (graphical-session.target).
# DISPLAY, XAUTHORITY and WAYLAND_DISPLAY come from the user manager's environment: desktops import them;
# otherwise run `systemctl --user import-environment DISPLAY XAUTHORITY WAYLAND_DISPLAY` in the session.
[Unit]
Description=Virtual fish display {name}
Documentation={doc}
After=graphical-session.target{after}
PartOf=graphical-session.target{partof}
Requisite=graphical-session.target
StartLimitIntervalSec=0

[Service]
Type=notify
NotifyAccess=main
ExecStart={exe} node {node} --config {config}
WorkingDirectory={data}
Restart=on-failure
RestartPreventExitStatus={exit_config}
RestartSec=2
WatchdogSec={watchdog}
TimeoutStartSec={start_timeout}
TimeoutStopSec=5
PassEnvironment=DISPLAY XAUTHORITY WAYLAND_DISPLAY XDG_RUNTIME_DIR
Environment=PYTHONUNBUFFERED=1
Environment=VFISH_MONITOR_TOPICS={monitor}
StandardOutput=journal
StandardError=journal
SyslogIdentifier=vfish-{node}
Nice=-10
# Real-time scheduling for the display (needs LimitRTPRIO, or a system unit):
# CPUSchedulingPolicy=fifo
# CPUSchedulingPriority=50
{hardening}
[Install]
WantedBy=graphical-session.target
"""

TARGET = """\
# Virtual fish: the whole rig. `systemctl{user} start vfish.target` starts every node, `stop` stops them;
# each start is one session folder under {data}/sessions/.
[Unit]
Description=Virtual fish rig ({nodes})
Documentation={doc}
Wants={wants}
After={wants}

[Install]
WantedBy={wanted_by}
"""

NICE = {"capture": -5, "tracker": -5, "animator": -5, "display": -10}
#: nodes that compile code as they run, and so write memory they then execute: the tracker's numba
#: (its cache in CacheDirectory=vfish), a display's Mesa llvmpipe
JIT = ("tracker", "display")
#: the device classes (/proc/devices) a node opens, beyond /dev/null and the like
DEVICES = {"display": ["char-drm rw"]}


def node_devices(name: str, config) -> list[str]:
    """``DeviceAllow=`` values of a node: the camera and the trigger box's serial port for capture (only
    for the sources that open them), the GPU for a display; nothing for the others."""
    if name == "capture":
        allowed = []
        if config.capture.source == "v4l2":
            allowed.append("char-video4linux rw")
        if config.capture.trigger == "serial":
            allowed += ["char-ttyACM rw", "char-ttyUSB rw", "char-ttyS rw"]
        return allowed
    return DEVICES.get(name.partition(".")[0], [])


def node_dropin(name: str, nodes: list[str], cores: int, config=None, session: bool = False) -> str:
    """The drop-in of one node: start order, the devices it may open and its real-time knobs."""
    kind = name.partition(".")[0]
    lines = [f"# Virtual fish {name} node: start order, devices and real-time knobs (see `vfish systemd install --help`).", "[Unit]"]
    pipeline = [n for n in nodes if n.partition(".")[0] in PIPELINE]
    if name in pipeline:
        i = pipeline.index(name)
        downstream = [n for n in pipeline[i + 1:] if n.partition(".")[0] != kind][:1]
        if downstream and downstream[0].partition(".")[0] == "display":
            downstream = [n for n in pipeline if n.startswith("display")]
        for d in downstream:
            lines += [f"After=vfish-node@{d}.service", f"Wants=vfish-node@{d}.service"]
    if session:
        lines.append("After=vfish-node@session.service")  # the recorder listens before any node starts
    lines += ["", "[Service]", f"Nice={NICE.get(kind, 0)}"]
    if cores >= 4 and kind == "display":
        lines.append(f"CPUAffinity={cores - 1}")
    elif cores >= 4 and kind == "tracker":
        lines.append(f"CPUAffinity={cores - 2}")
    elif cores >= 4:
        lines.append(f"CPUAffinity=0-{cores - 3}")
    else:
        lines.append("# CPUAffinity=1   (with 4 or more cores the display gets the last core to itself)")
    devices = node_devices(name, config) if config is not None else DEVICES.get(kind, [])
    lines += [f"DeviceAllow={d}" for d in devices]
    if not devices:
        lines.append("PrivateDevices=yes")  # a /dev of its own; /dev/shm (the frame ring) stays shared
    if kind == "display":
        lines += ["# Real-time scheduling for the display (needs root or LimitRTPRIO):",
                  "# CPUSchedulingPolicy=fifo", "# CPUSchedulingPriority=50"]
    else:
        lines.append("RestrictRealtime=yes")
    if kind not in JIT:
        lines.append("MemoryDenyWriteExecute=yes")
    if kind == "capture":
        lines += ["IOSchedulingClass=best-effort", "IOSchedulingPriority=0"]
    if kind == "console":
        lines.append("StateDirectory=vfish")  # the console's token outlives a restart ([rig] state_dir)
    if kind == "console" and config is not None and config.console.allow_remote:
        lines.append("IPAddressDeny=")  # the page is served beyond loopback, as [console] allow_remote says
    return "\n".join(lines) + "\n"


def unit_nodes(config) -> list[str]:
    """The units' node names, as the launcher runs them (:func:`rig.node.nodes_in_run`): ``[rig] nodes`` of
    this installation, a ``display.NAME`` per name of ``[rig] displays``, trials where the rig has it, and
    the console where ``[console] enabled``."""
    names = nodes_in_run(config)
    if getattr(getattr(config, "console", None), "enabled", False) and "console" not in names:
        names.append("console")
    return [n for n in names if node_available(n)]


def vfish_executable() -> str:
    """The absolute path of the ``vfish`` command of this installation."""
    candidate = Path(sys.executable).parent / "vfish"
    if candidate.exists():
        return str(candidate)
    found = shutil.which("vfish")
    if not found:
        raise CommandError("cannot find the vfish command of this installation (install the package first)")
    return str(Path(found).resolve())


def documentation() -> str:
    """``Documentation=``: the README's systemd section where the README is installed, and systemd's pages."""
    readme = Path(__file__).resolve().parents[1] / "README.md"
    pages = "man:systemd.exec(5) man:systemd.service(5)"
    return f"file://{readme}#{README_SECTION} {pages}" if readme.exists() else pages


def create_account(data: Path) -> None:
    """Make the ``vfish`` group and the ``vfish`` system account (home: the data folder, no login), where
    they are missing (useradd/groupadd: needs root)."""
    try:
        if not _group_exists(GROUP):
            subprocess.run(["groupadd", "--system", GROUP], check=True, capture_output=True, text=True)
        if not _user_exists(ACCOUNT):
            subprocess.run(["useradd", "--system", "--gid", GROUP, "--home-dir", str(data), "--no-create-home",
                            "--shell", "/usr/sbin/nologin", "--comment", "Virtual fish rig", ACCOUNT],
                           check=True, capture_output=True, text=True)
    except FileNotFoundError as exc:
        raise CommandError(f"--create-user: {exc.filename} is not installed") from None
    except subprocess.CalledProcessError as exc:
        raise CommandError(f"--create-user: {' '.join(exc.cmd)} failed: {(exc.stderr or '').strip() or exc.returncode}") from None


def _user_exists(name: str) -> bool:
    try:
        pwd.getpwnam(name)
        return True
    except KeyError:
        return False


def _group_exists(name: str) -> bool:
    try:
        grp.getgrnam(name)
        return True
    except KeyError:
        return False


def prepare_data(data: Path, run_as: str | None) -> None:
    """Create the data folder; with a service account that exists, owned by it and group ``vfish``,
    mode 2770 (lab users in the group read the sessions; new files keep the group)."""
    try:
        data.mkdir(parents=True, exist_ok=True)
        if run_as and os.geteuid() == 0 and _user_exists(run_as) and _group_exists(GROUP):
            os.chown(data, pwd.getpwnam(run_as).pw_uid, grp.getgrnam(GROUP).gr_gid)
            os.chmod(data, 0o2770)
    except OSError as exc:
        raise CommandError(f"--data {data}: cannot create it ({exc.strerror or exc})") from None


def install(config_path: str, directory: Path, user: bool = False, cores: int | None = None, run_as: str | None = None,
            data: Path | None = None, config_dir: Path | None = None, user_directory: Path | None = None) -> list[Path]:
    """Write the units and the config they run with; returns the files written.

    Parameters
    ----------
    config_path : str
        The rig config; the units run with a copy of it (``rig.toml`` in ``config_dir``) whose ``[rig]
        runtime_dir`` is the units' runtime directory.
    directory : Path
        Where the units go (the display's user units, for system units, go to ``user_directory``).
    user : bool
        User units (the runtime directory is ``$XDG_RUNTIME_DIR/vfish``) instead of system units.
    run_as : str, optional
        The service account of system units (default ``vfish``); ignored with ``user``.
    data : Path, optional
        The rig's data folder: ``WorkingDirectory=``, the only folder the nodes may write, the sessions.
    """
    config_file = Path(config_path).resolve()
    config = load_config(config_file)  # refuse to install a config that does not load
    check_nodes(config, source=config_file)  # or that a node cannot work with (a missing motion file)
    nodes = unit_nodes(config)
    cores = (os.cpu_count() or 1) if cores is None else cores
    if user:
        runtime = Path(os.environ.get("XDG_RUNTIME_DIR") or f"/run/user/{os.getuid()}") / "vfish"
        data = data or Path.home() / "vfish"
        config_dir = config_dir or Path(os.environ.get("XDG_CONFIG_HOME", Path.home() / ".config")) / "vfish"
        account, runtime_mode = "", "0700"
    else:
        runtime = Path("/run/vfish")
        data = data or Path("/var/lib/vfish/data")
        config_dir = config_dir or Path("/etc/vfish")
        run_as = run_as or ACCOUNT
        groups = _device_groups(config)
        account = f"User={run_as}\nGroup={GROUP}\n" + (f"SupplementaryGroups={groups}\n" if groups else "")
        runtime_mode = "2770"
        user_directory = user_directory or (directory / "user" if directory != Path("/etc/systemd/system") else Path("/etc/systemd/user"))
    data = Path(data).resolve()
    rig_keys = {"runtime_dir": str(runtime), "calibration": str(Path(config.rig.calibration).resolve())}
    if not user and not config.rig.state_dir:  # the console's StateDirectory=vfish, for `vfish console --config`
        rig_keys["state_dir"] = "/var/lib/vfish"
    installed = config.replace("rig", **rig_keys)
    _check_in(data, installed, config_file)
    u = " --user" if user else ""
    exe = vfish_executable()
    # the program (a virtualenv in a home folder) or the data folder there: the home folders stay readable
    in_home = any(_under_home(q) for q in (Path(exe), Path(__file__).resolve(), data, config_dir))
    hardening = HARDENING.format(data=data, ip_deny="" if config.rig.allow_remote else "any",
                                 protect_home="read-only" if user or in_home else "yes")
    hardening = hardening.replace("IPAddressDeny=\n", "")
    common = dict(doc=documentation(), exe=exe, config=config_dir / "rig.toml", data=data, exit_config=EXIT_CONFIG,
                  watchdog=10, start_timeout=int(config.rig.ready_timeout_s + 30), monitor="pose,stimulus,shown")
    directory.mkdir(parents=True, exist_ok=True)
    config_dir.mkdir(parents=True, exist_ok=True)
    written = []

    def write(path: Path, text: str) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        written.append(path)

    write(config_dir / "rig.toml", f"# Written by `vfish systemd install` from {config_file}: the config the units run with.\n"
          f"# Edit it here, then `systemctl{u} restart vfish.target`. `vfish status --config {config_dir / 'rig.toml'}` "
          "finds the rig.\n" + installed.to_toml())
    write(directory / "vfish-node@.service", TEMPLATE.format(
        user=u, account=account, runtime_mode=runtime_mode, hardening=hardening,
        burst=max(1, config.rig.restart_limit + 2), **common))
    displays = [n for n in nodes if n.partition(".")[0] == "display"]
    headless = [n for n in nodes if n not in displays] + ["session"]  # the units of vfish.target
    for name in headless:
        text = session_dropin() if name == "session" else node_dropin(name, nodes if user else headless, cores, config, session=True)
        write(directory / f"vfish-node@{name}.service.d" / "vfish.conf", text)
    for name in displays:  # a unit of its own (it overrides the template): a user unit of the desktop session
        text = DISPLAY_UNIT.format(name=name.partition(".")[2] or "main", node=name, hardening=display_sandbox(hardening, runtime, user),
                                   after=" vfish-node@session.service" if user else "", partof=" vfish.target" if user else "", **common)
        write((directory if user else user_directory) / f"vfish-node@{name}.service", text)
    wants = " ".join(f"vfish-node@{n}.service" for n in headless)
    write(directory / "vfish.target", TARGET.format(user=u, nodes=", ".join(nodes), wants=wants, doc=common["doc"], data=data,
                                                    wanted_by="default.target" if user else "multi-user.target"))
    return written


def _check_in(data: Path, config, source: Path) -> None:
    """The nodes' config checks as the units will run them: in the data folder (``WorkingDirectory=``),
    where a relative path of the config (a motion file, a texture) is looked up."""
    data.mkdir(parents=True, exist_ok=True)
    here = os.getcwd()
    os.chdir(data)
    try:
        check_nodes(config, source=f"{source} (run by the units in {data}: give its paths absolute, or relative to it)")
    finally:
        os.chdir(here)


def session_dropin() -> str:
    """The session recorder's drop-in: it starts first and has no device, no real-time need."""
    return ("# Virtual fish session recorder: one session folder per start of vfish.target (rig.session_node).\n"
            "[Unit]\nDescription=Virtual fish session recorder\n\n[Service]\nPrivateDevices=yes\nRestrictRealtime=yes\n"
            "MemoryDenyWriteExecute=yes\n")


def display_sandbox(hardening: str, runtime: Path, user: bool) -> str:
    """The display's sandbox: every node's, less what a window on the desktop needs: the X11 socket in
    /tmp (no PrivateTmp), the GPU (char-drm), an XAUTHORITY in the home folder (read-only), the runtime
    directory it binds its socket in (a system rig's /run/vfish), and LLVM's JIT in Mesa (no
    MemoryDenyWriteExecute)."""
    lines = []
    for line in hardening.splitlines():
        if line.startswith(("PrivateTmp=", "ProtectHome=", "DevicePolicy=")):
            continue
        lines.append(line)
    lines += ["ProtectHome=read-only", "DevicePolicy=closed", "DeviceAllow=char-drm rw"]
    if user:  # the rig's runtime directory, $XDG_RUNTIME_DIR/vfish, as the other user units have it
        lines += ["RuntimeDirectory=vfish", "RuntimeDirectoryPreserve=yes"]
    else:  # a system rig's /run/vfish, reached through group vfish
        lines.append(f"ReadWritePaths={runtime}")
    return "\n".join(lines) + "\n"


def _device_groups(config) -> str:
    """The groups the capture node's devices belong to on Debian (video: cameras; dialout: serial ports)."""
    groups = []
    if config.capture.source == "v4l2":
        groups.append("video")
    if config.capture.trigger == "serial":
        groups.append("dialout")
    return " ".join(g for g in groups if _group_exists(g))


def _under_home(path: Path) -> bool:
    return any(path == Path(h) or Path(h) in path.parents for h in ("/home", "/root", "/run/user"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish systemd", description=__doc__.split("\n\n")[0],
                                     epilog="The generated files document the real-time knobs (Nice, CPUAffinity, "
                                            "CPUSchedulingPolicy) in each node's drop-in.")
    sub = parser.add_subparsers(dest="action", required=True, metavar="install")
    p = sub.add_parser("install", help="write the units: a template per node, the session recorder and vfish.target",
                       description="Write systemd units for the rig's nodes, the session recorder and vfish.target, and "
                       "the config they run with (its [rig] runtime_dir set, for vfish status and control).")
    p.add_argument("--config", required=True, help="the rig config TOML; the units run with a copy of it (rig.toml)")
    p.add_argument("--user", action="store_true", help="user units (~/.config/systemd/user) instead of system units")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--run-as", metavar="NAME", help=f"the service account system units run as (default {ACCOUNT}; group {GROUP})")
    who.add_argument("--create-user", action="store_true", help=f"create the {ACCOUNT} account and group (needs root) and run as it")
    p.add_argument("--data", metavar="DIR", type=Path, help="the rig's data folder: working directory, sessions (default "
                   "/var/lib/vfish/data, with --user ~/vfish)")
    p.add_argument("--dir", help="write the units (and rig.toml) here instead of the system's folders (packaging, tests)")
    examples(p, "vfish systemd install --config rig.toml --create-user     system units run as vfish",
             "vfish systemd install --config rig.toml --user             user units of this account",
             "systemctl daemon-reload && systemctl enable --now vfish.target",
             "systemctl --global enable vfish-node@display.main.service  the display, with the desktop session",
             "vfish status --config /etc/vfish/rig.toml")
    args = parser.parse_args(argv)
    if args.user and (args.run_as or args.create_user):
        raise CommandError("--run-as and --create-user are for system units; user units run as their user")
    if args.dir:
        directory = Path(args.dir)
    elif args.user:
        directory = Path(os.environ.get("XDG_CONFIG_HOME", Path.home() / ".config")) / "systemd" / "user"
    else:
        directory = Path("/etc/systemd/system")
    data = args.data or (Path.home() / "vfish" if args.user else Path("/var/lib/vfish/data"))
    run_as = None if args.user else (ACCOUNT if args.create_user else args.run_as or ACCOUNT)
    try:
        if args.create_user:
            create_account(data)
        written = install(args.config, directory, user=args.user, run_as=run_as, data=data,
                          config_dir=Path(args.dir) if args.dir else None)
        prepare_data(data, run_as)
    except PermissionError as exc:
        raise CommandError(f"cannot write to {exc.filename or directory} ({exc.strerror}); run as root, or use --user or --dir") from None
    for path in written:
        print(f"wrote {path}")
    if run_as and not _user_exists(run_as):
        print(f"vfish systemd: note: the service account {run_as} does not exist yet: --create-user makes it "
              f"(or useradd --system --gid {GROUP} {run_as})", file=sys.stderr)
    ctl = "systemctl --user" if args.user else "systemctl"
    print(f"next: {ctl} daemon-reload && {ctl} enable --now vfish.target   (logs: journalctl{' --user' if args.user else ''} -u 'vfish-node@*')")
    displays = [p.name for p in written if p.name.startswith("vfish-node@display")]
    if displays and not args.user:
        print(f"      systemctl --global enable {' '.join(displays)}   (the display, in the desktop session; "
              f"desktop users join group {GROUP})")
    return 0
