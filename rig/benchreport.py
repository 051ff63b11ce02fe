"""The one shape of every benchmark report (ARCHITECTURE.md, Benchmarks).

``{"bench": NAME, "machine": {...}, "params": {...}, "figures": {FIGURE: {"unit", "n", "p50", "p95",
"p99", "max"}}, "counts": {...}, "ratios": {"A/B": ...}}``. Ratios compare figures measured in the same
run, the only comparison that holds on a shared, noisy machine.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

_VERSIONED = ["numpy", "scipy", "opencv-contrib-python-headless", "pyzmq", "msgpack", "moderngl", "vfish"]


def machine_info() -> dict:
    """CPU model, core count, Python and library versions of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {}
    for name in _VERSIONED:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "versions": versions,
    }


def figure(samples, unit: str = "ms") -> dict:
    """Summary of a list of samples: n, p50, p95, p99, max (and mean) in ``unit``."""
    a = np.asarray(list(samples), dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"unit": unit, "n": 0, "p50": None, "p95": None, "p99": None, "max": None, "mean": None}
    p50, p95, p99 = np.percentile(a, [50, 95, 99])
    return {
        "unit": unit,
        "n": int(a.size),
        "p50": float(p50),
        "p95": float(p95),
        "p99": float(p99),
        "max": float(a.max()),
        "mean": float(a.mean()),
    }


class BenchReport:
    """Collects a benchmark's figures, counts and ratios; prints a table and writes the JSON."""

    def __init__(self, bench: str, params: dict | None = None):
        self.bench = bench
        self.params = dict(params or {})
        self.figures: dict = {}
        self.counts: dict = {}
        self.ratios: dict = {}
        self.samples: dict = {}

    def add_figure(self, name: str, samples, unit: str = "ms") -> dict:
        self.samples[name] = np.asarray(list(samples), dtype=float)
        self.figures[name] = figure(self.samples[name], unit)
        return self.figures[name]

    def add_ratio(self, numerator: str, denominator: str, stat: str = "p50") -> float | None:
        """``numerator/denominator`` of one statistic of two figures of this run."""
        a = self.figures.get(numerator, {}).get(stat)
        b = self.figures.get(denominator, {}).get(stat)
        value = float(a / b) if a is not None and b else None
        self.ratios[f"{numerator}/{denominator}"] = value
        return value

    def to_dict(self) -> dict:
        return {
            "bench": self.bench,
            "machine": machine_info(),
            "params": self.params,
            "figures": self.figures,
            "counts": self.counts,
            "ratios": self.ratios,
        }

    def table(self) -> str:
        lines = [f"bench {self.bench}  " + "  ".join(f"{k}={v}" for k, v in self.params.items())]
        lines.append(f"{'figure':<24}{'unit':>6}{'n':>8}{'p50':>10}{'p95':>10}{'p99':>10}{'max':>10}")

        def num(v):
            return f"{v:10.3f}" if v is not None else f"{'-':>10}"

        for name, f in self.figures.items():
            lines.append(
                f"{name:<24}{f['unit']:>6}{f['n']:>8}{num(f['p50'])}{num(f['p95'])}{num(f['p99'])}{num(f['max'])}"
            )
        for name, v in self.counts.items():
            lines.append(f"count {name}: {v}")
        for name, v in self.ratios.items():
            lines.append(f"ratio {name}: {v:.3f}" if v is not None else f"ratio {name}: -")
        return "\n".join(lines)

    def emit(self, output=None) -> None:
        """Print the table and, with ``output``, write the JSON report there."""
        print(self.table())
        if output:
            self.write(output)
            print(f"wrote {output}")

    def write(self, path) -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_dict(), indent=2) + "\n")


#: bench name -> "module:function"; each takes argv and returns an exit status
BENCHES = {
    "wire": "rig.bench_wire:main",
    "latency": "rig.bench_latency:main",
    "photon": "rig.bench_photon:main",
    "track": "tracker.bench:main",
    "render": "display.bench:main",
    "soak": "rig.bench_soak:main",
    "sim": "sim.bench:main",
    "record": "capture.recorder:bench_main",
    "archive": "rig.bench_archive:main",
}
