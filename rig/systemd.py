"""``vfish systemd install``: one systemd unit per node and a target that starts the whole rig.

What it writes (into ``--dir DIR``, or the system's unit folder ``/etc/systemd/system``, or with
``--user`` ``~/.config/systemd/user``):

- ``vfish-node@.service``: a template, one instance per node (``vfish-node@tracker.service``):
  ``ExecStart = vfish node %i --config F``, ``Type=notify`` (each node says READY once the next node
  downstream has subscribed) with a watchdog the node feeds, ``Restart=on-failure`` with a start limit
  (but not after exit status 78, a wrong config: ``RestartPreventExitStatus``),
  logs to the journal (``journalctl -u vfish-node@tracker``), and the runtime directory ``vfish`` for the
  ipc sockets (``$RUNTIME_DIRECTORY``, which the nodes use).
- ``vfish-node@NAME.service.d/vfish.conf``: per node, the start order (each node after the one downstream
  of it, so the camera starts last) and its real-time knobs.
- ``vfish.target``: wants every configured node; ``systemctl start vfish.target`` starts the rig,
  ``systemctl stop vfish.target`` stops it.

Real-time knobs, set per node in its drop-in (edit them there; ``systemctl daemon-reload`` after):

- ``Nice=``: lower is more CPU priority; defaults: display -10, tracker and capture -5, animator -5.
- ``CPUAffinity=``: pin a node to cores. With 4 or more cores the display gets the last core to itself
  and the tracker the one before it; with fewer, nothing is pinned.
- ``CPUSchedulingPolicy=fifo`` and ``CPUSchedulingPriority=``: real-time scheduling (needs root or
  ``LimitRTPRIO``); off by default because a runaway real-time process can starve the machine. Written
  commented out in the display's drop-in.
- ``IOSchedulingClass=``/``IOSchedulingPriority=`` for the capture node when it records.
The display in window mode needs the graphical session: run ``--user`` units in the logged-in session of
the lab PC, or set ``Environment=DISPLAY=:0`` (and ``XAUTHORITY``) in its drop-in for system units.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

from rig.config import load_config
from rig.errors import CommandError
from rig.node import EXIT_CONFIG, PIPELINE
from rig.nodes import check_nodes

TEMPLATE = """\
# Virtual fish: one node of the rig (the instance name is the node: capture, tracker, animator, display).
# Written by `vfish systemd install`; start the whole rig with `systemctl{user} start vfish.target`.
[Unit]
Description=Virtual fish %i node
Documentation=file://{doc}
PartOf=vfish.target
StartLimitIntervalSec=120
StartLimitBurst={burst}

[Service]
Type=notify
NotifyAccess=main
ExecStart={exe} node %i --config {config}
Restart=on-failure
RestartPreventExitStatus={exit_config}
RestartSec=1
WatchdogSec={watchdog}
TimeoutStartSec={start_timeout}
TimeoutStopSec=5
KillSignal=SIGTERM
RuntimeDirectory=vfish
RuntimeDirectoryPreserve=yes
Environment=PYTHONUNBUFFERED=1
Environment=LP_NUM_THREADS=1
Environment=OMP_NUM_THREADS=1
StandardOutput=journal
StandardError=journal
SyslogIdentifier=vfish-%i
NoNewPrivileges=yes

[Install]
WantedBy=vfish.target
"""

TARGET = """\
# Virtual fish: the whole rig. `systemctl{user} start vfish.target` starts every node, `stop` stops them.
[Unit]
Description=Virtual fish rig ({nodes})
Wants={wants}
After={wants}

[Install]
WantedBy={wanted_by}
"""

NICE = {"capture": -5, "tracker": -5, "animator": -5, "display": -10}


def node_dropin(name: str, nodes: list[str], cores: int) -> str:
    """The drop-in of one node: start order and real-time knobs."""
    lines = [f"# Virtual fish {name} node: start order and real-time knobs (see `vfish systemd install --help`).", "[Unit]"]
    i = nodes.index(name)
    if i + 1 < len(nodes):
        downstream = f"vfish-node@{nodes[i + 1]}.service"
        lines += [f"After={downstream}", f"Wants={downstream}"]
    lines += ["", "[Service]", f"Nice={NICE.get(name, 0)}"]
    if cores >= 4 and name == "display":
        lines.append(f"CPUAffinity={cores - 1}")
    elif cores >= 4 and name == "tracker":
        lines.append(f"CPUAffinity={cores - 2}")
    elif cores >= 4:
        lines.append(f"CPUAffinity=0-{cores - 3}")
    else:
        lines.append("# CPUAffinity=1   (with 4 or more cores the display gets the last core to itself)")
    if name == "display":
        lines += ["# Real-time scheduling for the display (needs root or LimitRTPRIO):",
                  "# CPUSchedulingPolicy=fifo", "# CPUSchedulingPriority=50",
                  "# For system units, the display needs the graphical session:", "# Environment=DISPLAY=:0"]
    if name == "capture":
        lines += ["IOSchedulingClass=best-effort", "IOSchedulingPriority=0"]
    return "\n".join(lines) + "\n"


def vfish_executable() -> str:
    """The absolute path of the ``vfish`` command of this installation."""
    candidate = Path(sys.executable).parent / "vfish"
    if candidate.exists():
        return str(candidate)
    found = shutil.which("vfish")
    if not found:
        raise CommandError("cannot find the vfish command of this installation (install the package first)")
    return str(Path(found).resolve())


def install(config_path: str, directory: Path, user: bool = False, cores: int | None = None) -> list[Path]:
    """Write the units into ``directory``; returns the files written."""
    config_file = Path(config_path).resolve()
    config = load_config(config_file)  # refuse to install a config that does not load
    nodes = [n for n in PIPELINE if n in config.rig.nodes]
    check_nodes(config, source=config_file)  # or that a node cannot work with (a missing motion file)
    cores = (os.cpu_count() or 1) if cores is None else cores
    directory.mkdir(parents=True, exist_ok=True)
    u = " --user" if user else ""
    written = []
    template = directory / "vfish-node@.service"
    template.write_text(TEMPLATE.format(
        user=u, doc=Path(__file__).resolve(), exe=vfish_executable(), config=config_file,
        burst=max(1, config.rig.restart_limit + 2), watchdog=10,
        start_timeout=int(config.rig.ready_timeout_s + 30), exit_config=EXIT_CONFIG,
    ))
    written.append(template)
    for name in nodes:
        dropin = directory / f"vfish-node@{name}.service.d"
        dropin.mkdir(exist_ok=True)
        (dropin / "vfish.conf").write_text(node_dropin(name, nodes, cores))
        written.append(dropin / "vfish.conf")
    wants = " ".join(f"vfish-node@{n}.service" for n in nodes)
    target = directory / "vfish.target"
    target.write_text(TARGET.format(user=u, nodes=", ".join(nodes), wants=wants,
                                    wanted_by="default.target" if user else "multi-user.target"))
    written.append(target)
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish systemd", description=__doc__.split("\n\n")[0],
                                     epilog="The generated files document the real-time knobs (Nice, CPUAffinity, "
                                            "CPUSchedulingPolicy) in each node's drop-in.")
    sub = parser.add_subparsers(dest="action", required=True, metavar="install")
    p = sub.add_parser("install", help="write the units: a template per node and vfish.target")
    p.add_argument("--config", required=True, help="the rig config TOML the nodes will run with (made absolute)")
    p.add_argument("--user", action="store_true", help="user units (~/.config/systemd/user) instead of system units")
    p.add_argument("--dir", help="write the units here instead of the system's unit folder (packaging, tests)")
    args = parser.parse_args(argv)
    if args.dir:
        directory = Path(args.dir)
    elif args.user:
        directory = Path(os.environ.get("XDG_CONFIG_HOME", Path.home() / ".config")) / "systemd" / "user"
    else:
        directory = Path("/etc/systemd/system")
    try:
        written = install(args.config, directory, user=args.user)
    except PermissionError as exc:
        raise CommandError(f"cannot write to {directory} ({exc.strerror}); run as root, or use --user or --dir") from None
    for path in written:
        print(f"wrote {path}")
    ctl = "systemctl --user" if args.user else "systemctl"
    print(f"next: {ctl} daemon-reload && {ctl} enable --now vfish.target   (logs: journalctl{' --user' if args.user else ''} -u 'vfish-node@*')")
    return 0
