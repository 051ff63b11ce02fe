"""The tracker's layout contracts: it never imports the sim (it must not see the ground truth), and its
pipeline uses only the public functions of its steps."""

import ast
from pathlib import Path

TRACKER = Path(__file__).resolve().parents[2] / "tracker"


def _imports(path):
    """(module, names) of every import statement in a file."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.module or "", [a.name for a in node.names]))
    return out


def test_no_tracker_module_imports_the_sim():
    modules = sorted(TRACKER.glob("*.py"))
    assert len(modules) > 10
    offenders = [f"{p.name}: {m}" for p in modules for m, _ in _imports(p) if m == "sim" or m.startswith("sim.")]
    assert offenders == []


def test_the_layout_check_sees_an_import_of_the_sim(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from sim.camera import SimCamera\n    import sim.truth as t\n")
    assert [m for m, _ in _imports(bad)] == ["sim.camera", "sim.truth"]


def test_the_pipeline_imports_no_private_names():
    private = [(m, n) for m, names in _imports(TRACKER / "pipeline.py") for n in names if n.startswith("_")]
    assert private == []
