"""Nothing that arrives over a socket or from a file is unpickled, evaluated or run by a shell."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ["rig", "capture", "tracker", "animator", "display", "sim"]
FORBIDDEN = [
    (r"\bimport pickle\b|\bpickle\.loads?\(", "pickle"),
    (r"(?<![\w.])eval\(|(?<![\w.])exec\(", "eval/exec"),
    (r"shell\s*=\s*True", "a shell"),
    (r"\bos\.system\(|\bos\.popen\(", "a shell"),
    (r"\byaml\.load\(", "yaml.load"),
    (r"allow_pickle\s*=\s*True", "numpy pickles"),
]


def test_no_pickle_eval_or_shell_in_the_packages():
    hits = []
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            text = path.read_text()
            for pattern, what in FORBIDDEN:
                for m in re.finditer(pattern, text):
                    line = text[: m.start()].count("\n") + 1
                    hits.append(f"{path.relative_to(ROOT)}:{line}: {what}")
    assert hits == []


def test_only_rig_imports_zmq():
    offenders = []
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            if re.search(r"^\s*(import zmq|from zmq)", path.read_text(), flags=re.M) and pkg != "rig":
                offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []


def test_tracker_cannot_see_the_ground_truth():
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "tracker").rglob("*.py")
                 if re.search(r"^\s*(import sim|from sim)", p.read_text(), flags=re.M) and p.name != "bench.py"]
    assert offenders == []


def test_rig_imports_no_other_package_at_import_time():
    offenders = []
    for path in (ROOT / "rig").rglob("*.py"):
        for m in re.finditer(r"^(import|from) (capture|tracker|animator|display|sim)\b", path.read_text(), flags=re.M):
            offenders.append(f"{path.name}: {m.group(0)}")
    assert offenders == []
