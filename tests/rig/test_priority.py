"""Each node started by the launcher takes the priority of its systemd unit (rig.systemd.NICE)."""

import os
import subprocess
import sys

from rig.process import node_env
from rig.systemd import NICE


def test_each_node_gets_its_units_nice_value():
    env = {"PATH": "/bin"}
    assert node_env(env, "display.left")["VFISH_NICE"] == str(NICE["display"]) == "-10"
    assert node_env(env, "display.main")["VFISH_NICE"] == "-10"
    for name in ("capture", "tracker", "animator"):
        assert node_env(env, name)["VFISH_NICE"] == "-5"
    # nodes off the loop's path keep the launcher's priority, even where the caller's env had one
    assert "VFISH_NICE" not in node_env({**env, "VFISH_NICE": "-5"}, "console")
    assert "VFISH_NICE" not in node_env(env, "trials")
    assert env == {"PATH": "/bin"}  # the launcher's own env is not changed


def test_off_keeps_every_node_at_the_launchers_priority():
    env = {"VFISH_NICE": "off"}
    assert node_env(env, "display.main") == {"VFISH_NICE": "off"}
    assert node_env(env, "tracker") == {"VFISH_NICE": "off"}


def _taken(vfish_nice: str):
    """(what take_priority returned, the process's nice after) in a child of this process."""
    code = ("import os; from rig.node import take_priority; "
            "print(take_priority(), os.getpriority(os.PRIO_PROCESS, 0))")
    env = {**os.environ, "VFISH_NICE": vfish_nice}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    got, now = out.stdout.split()
    return (None if got == "None" else int(got)), int(now)


def test_a_node_never_lowers_its_priority():
    base = os.getpriority(os.PRIO_PROCESS, 0)
    assert _taken(str(base + 1)) == (base, base)
    assert _taken(str(base)) == (base, base)
    assert _taken("off") == (None, base)
    assert _taken("") == (None, base)


def test_a_node_raises_its_priority_where_it_may():
    base = os.getpriority(os.PRIO_PROCESS, 0)
    got = _taken(str(base - 2))
    if os.geteuid() == 0:  # root may raise a priority
        assert got == (base - 2, base - 2)
    else:  # without RLIMIT_NICE, the node runs on at the launcher's priority
        assert got in ((None, base), (base - 2, base - 2))
