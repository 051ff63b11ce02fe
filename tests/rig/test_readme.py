"""The README's two commands are the ones that set up and run the loop and the tests; CI runs the second."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def readme_commands():
    return re.findall(r"```\n(.+?)\n```", (ROOT / "README.md").read_text())[:2]


def test_readme_opens_with_the_two_commands():
    sim, tests = readme_commands()
    assert sim.startswith("bash scripts/bootstrap.sh && ") and "vfish sim" in sim
    assert tests.startswith("bash scripts/bootstrap.sh && ") and "pytest" in tests


def test_ci_runs_the_readmes_test_command_and_nothing_else():
    _, tests = readme_commands()
    lines = [l for l in (ROOT / ".ci" / "run").read_text().splitlines() if l and not l.startswith("#")]
    assert lines[-1] == tests
    assert all(l.startswith(("set ", "cd ")) for l in lines[:-1])


def test_every_command_in_the_readme_table_exists():
    from rig.cli import COMMANDS

    table = re.findall(r"^\| `vfish (\w+)", (ROOT / "README.md").read_text(), flags=re.M)
    assert set(table) == set(COMMANDS)
