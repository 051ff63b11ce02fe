"""``vfish eval poses.csv truth.csv [-o report.json]``: tracking accuracy against ground truth.

Per frame: midline mean point error (px and % of the true body length), head and tail error (px),
whether head and tail are swapped (a flip: the reversed midline lies closer to the truth), and the
mean absolute bone angle error. Summary: detection rate, means and p50/p95, flip frames and flip
events. The truth sidecar's generator parameters (the difficulty) are copied into the report.

Points are (x, y) in image coordinates (pixels, x right, y down); angles in radians in the files,
degrees in the report.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from rig.body import wrap_angle
from rig.cli import examples
from rig.errors import VfishError
from rig.poses import PoseTable, read_poses


class EvalError(VfishError):
    """The two files cannot be compared (different N, no common frames)."""


def _pct(a, q):
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else None


def _mean(a):
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


def per_frame_errors(midline, truth_midline, bones, truth_bones):
    """Per-frame errors of found poses against the truth.

    Parameters
    ----------
    midline, truth_midline : ndarray (F, K, 2)
        Tracked and true midlines (snout first), image px.
    bones, truth_bones : ndarray (F, N)
        Bone angles (rad).

    Returns
    -------
    dict of ndarray (F,)
        ``midline_px`` (mean point distance), ``head_px``, ``tail_px``, ``flipped`` (bool: the reversed
        midline is closer to the truth), ``bone_deg`` (mean absolute wrapped bone angle error).
    """
    m = np.asarray(midline, dtype=float)
    t = np.asarray(truth_midline, dtype=float)
    if m.shape != t.shape or m.ndim != 3 or m.shape[2] != 2:
        raise ValueError(f"midline and truth_midline must both have shape (F, K, 2), got {m.shape} and {t.shape}")
    b = np.asarray(bones, dtype=float)
    tb = np.asarray(truth_bones, dtype=float)
    if b.shape != tb.shape:
        raise ValueError(f"bones and truth_bones must have the same shape, got {b.shape} and {tb.shape}")
    d = np.hypot(*(m - t).transpose(2, 0, 1))
    d_rev = np.hypot(*(m[:, ::-1] - t).transpose(2, 0, 1))
    return {
        "midline_px": d.mean(axis=1),
        "head_px": d[:, 0],
        "tail_px": d[:, -1],
        "flipped": d_rev.mean(axis=1) < d.mean(axis=1),
        "bone_deg": np.degrees(np.abs(wrap_angle(b - tb))).mean(axis=1),
    }


def table_from_poses(poses, n_bones, sidecar=None, frames=None, fps=1.0) -> PoseTable:
    """A PoseTable from a list of rig.poses.Pose (for evaluating in memory, without CSV files).

    Parameters
    ----------
    poses : list of Pose
    n_bones : int
    sidecar : dict, optional
    frames : sequence of int, optional
        Frame index of each pose (default 0, 1, ...).
    fps : float
        For ``t_s`` = frame / fps.
    """
    n = len(poses)
    k = 21
    frame = np.arange(n) if frames is None else np.asarray(frames, dtype=np.int64)
    if frame.shape != (n,):
        raise ValueError(f"frames must have {n} values, got {frame.shape}")
    nan2 = np.full((n, 2), np.nan)
    tab = PoseTable(
        frame=frame.astype(np.int64), t_s=frame / float(fps), found=np.array([bool(p.found) for p in poses], dtype=bool),
        confidence=np.array([float(p.confidence) for p in poses]), head=nan2.copy(), tail=nan2.copy(),
        heading=np.full(n, np.nan), length=np.full(n, np.nan), area=np.full(n, np.nan),
        midline=np.full((n, k, 2), np.nan), bones=np.full((n, int(n_bones)), np.nan), sidecar=dict(sidecar or {}),
    )
    for i, p in enumerate(poses):
        if not p.found:
            continue
        tab.head[i], tab.tail[i] = p.head, p.tail
        tab.heading[i], tab.length[i], tab.area[i] = p.heading, p.length, p.area
        tab.midline[i] = np.asarray(p.midline, dtype=float).reshape(k, 2)
        b = np.asarray(p.bones, dtype=float).reshape(-1)
        if b.size != int(n_bones):
            raise ValueError(f"pose {i} has {b.size} bones, expected {n_bones}")
        tab.bones[i] = b
    return tab


def evaluate(poses: PoseTable, truth: PoseTable) -> dict:
    """Summary accuracy of tracked poses against ground truth, matched by frame index.

    Parameters
    ----------
    poses, truth : rig.poses.PoseTable

    Returns
    -------
    dict
        JSON-ready report: ``frames``, ``detection_rate``, ``midline_px`` / ``midline_pct`` / ``head_px`` /
        ``tail_px`` / ``bone_deg`` summaries (mean, p50, p95, max), ``flip_frames``, ``flip_events``,
        ``per_frame`` lists and ``difficulty`` (the truth sidecar).

    Raises
    ------
    EvalError
        When the numbers of bones differ or no frame is common to both.
    """
    if poses.n_bones != truth.n_bones:
        raise EvalError(f"poses have N = {poses.n_bones} bones, the truth N = {truth.n_bones}: track with --bones {truth.n_bones}")
    index = {int(f): i for i, f in enumerate(poses.frame)}
    common = [(index[int(f)], j) for j, f in enumerate(truth.frame) if int(f) in index]
    if not common:
        raise EvalError("no frame index is common to the poses and the truth")
    pi = np.array([c[0] for c in common])
    tj = np.array([c[1] for c in common])
    visible = truth.found[tj]
    found = poses.found[pi] & visible
    n_visible = int(visible.sum())
    sel_p, sel_t = pi[found], tj[found]
    err = per_frame_errors(poses.midline[sel_p], truth.midline[sel_t], poses.bones[sel_p], truth.bones[sel_t])
    length = truth.length[sel_t]
    pct = 100.0 * err["midline_px"] / np.where(length > 0, length, np.nan)
    flipped = err["flipped"]
    events = int(flipped[0]) + int(np.sum(flipped[1:] & ~flipped[:-1])) if flipped.size else 0

    def summary(a):
        return {"mean": _mean(a), "p50": _pct(a, 50), "p95": _pct(a, 95), "max": _pct(a, 100)}

    ok = ~flipped
    report = {
        "frames": len(common),
        "frames_visible": n_visible,
        "frames_found": int(found.sum()),
        "detection_rate": float(found.sum() / n_visible) if n_visible else None,
        "false_detections": int((poses.found[pi] & ~visible).sum()),
        "midline_px": summary(err["midline_px"]),
        "midline_pct": summary(pct),
        "head_px": summary(err["head_px"]),
        "tail_px": summary(err["tail_px"]),
        "bone_deg": summary(err["bone_deg"]),
        "midline_px_unflipped": summary(err["midline_px"][ok]),
        "flip_frames": int(flipped.sum()),
        "flip_events": events,
        "n_bones": int(truth.n_bones),
        "preset": truth.sidecar.get("preset"),
        "difficulty": dict(truth.sidecar),
        "per_frame": {
            "frame": [int(f) for f in truth.frame[sel_t]],
            "midline_px": [round(float(v), 4) for v in err["midline_px"]],
            "head_px": [round(float(v), 4) for v in err["head_px"]],
            "tail_px": [round(float(v), 4) for v in err["tail_px"]],
            "bone_deg": [round(float(v), 4) for v in err["bone_deg"]],
            "flipped": [bool(v) for v in flipped],
            "missed": [int(f) for f in truth.frame[tj[visible & ~poses.found[pi]]]],
        },
    }
    return report


def format_report(report: dict) -> str:
    """The report as readable text (no per-frame lists)."""

    def num(v, unit=""):
        return "-" if v is None else f"{v:.3f}{unit}"

    lines = [] if not report.get("preset") else [f"preset {report['preset']}"]
    lines += [
        f"frames {report['frames']}  visible {report['frames_visible']}  found {report['frames_found']}  "
        f"detection {num(None if report['detection_rate'] is None else 100 * report['detection_rate'], ' %')}",
    ]
    for key, label, unit in [
        ("midline_px", "midline mean error", " px"),
        ("midline_pct", "midline mean error", " % BL"),
        ("head_px", "head error", " px"),
        ("tail_px", "tail error", " px"),
        ("bone_deg", "bone angle error", " deg"),
    ]:
        s = report[key]
        lines.append(f"{label:<20} mean {num(s['mean'], unit)}  p50 {num(s['p50'], unit)}  p95 {num(s['p95'], unit)}  max {num(s['max'], unit)}")
    lines.append(f"head/tail flips: {report['flip_frames']} frames in {report['flip_events']} events")
    diff = report.get("difficulty") or {}
    keys = ["source", "seed", "noise_sigma", "fin_opacity", "caudal_opacity", "wave", "freq_hz", "amplitude", "distractor"]
    shown = [f"{k}={diff[k]}" for k in keys if k in diff]
    if shown:
        lines.append("difficulty: " + " ".join(shown))
    return "\n".join(lines)


def main(argv=None) -> int:
    """``vfish eval``: print the accuracy report and optionally write it as JSON."""
    parser = argparse.ArgumentParser(prog="vfish eval", description="Tracking accuracy of a Poses CSV against ground truth.")
    parser.add_argument("poses", help="tracked Poses CSV (vfish track)")
    parser.add_argument("truth", help="ground-truth Poses CSV (vfish synth --truth)")
    parser.add_argument("-o", "--output", help="write the report (with per-frame errors) as JSON here")
    examples(parser, "vfish synth -o clip.mkv --truth truth.csv && vfish track clip.mkv -o poses.csv",
             "vfish eval poses.csv truth.csv -o report.json")
    args = parser.parse_args(argv)
    poses = read_poses(args.poses)
    truth = read_poses(args.truth)
    # vfish synth's truth names its generator in the sidecar, vfish track's poses their [tracker] settings
    if "generator" in poses.sidecar and "generator" not in truth.sidecar and "tracker" in truth.sidecar:
        raise EvalError(f"{args.poses} is ground truth (from {poses.sidecar['generator']}) and {args.truth} is tracked "
                        "poses: the order is vfish eval POSES TRUTH")
    report = evaluate(poses, truth)
    report["poses"] = str(args.poses)
    report["truth"] = str(args.truth)
    print(format_report(report))
    if args.output:
        out = Path(args.output)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=1, allow_nan=False, default=_json_default) + "\n")
    return 0


def _json_default(v):
    if isinstance(v, (np.floating,)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


if __name__ == "__main__":
    sys.exit(main())
