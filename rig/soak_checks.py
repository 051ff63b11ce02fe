"""The exact checks at the end of ``vfish bench soak``: nothing lost, every count adding up, memory flat.

Each check reads what the run left (its session folder, the launcher's counts, the memory samples) and
returns a dict with ``ok`` (True, False, or None where it could not be made) and ``line`` (what a lab
reads: the figures and, when it fails, what is missing), beside its counts:

- :func:`frames`: every frame capture published has a row in ``poses.csv`` (tracked, skipped or
  dropped), and no gaps in a capture start's frame indices (exposures the camera dropped);
- :func:`recording`: every published frame is in the recording's timestamp CSV, and the recording read
  back holds every row (bit-exact against the sim camera's rendering, every N-th frame, when given one);
- :func:`streams`: every ``stimulus`` and ``shown`` the nodes published is a row of the session's CSVs;
- :func:`trial`: the trials node saw every tracked frame of the trial, each phase's zone times and
  untracked time add up to its length, and every switch was accepted and shown;
- :func:`memory`: each node's resident memory after warm-up, its growth (MB) and rate (MB/hour).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

#: a node's memory counts as flat when it grows at most this fast after warm-up (MB/hour) ...
MAX_GROWTH_MB_PER_HOUR = 10.0
#: ... or by at most this much in all (MB): the allocator's steps, which a short run would extrapolate
NOISE_MB = 2.0


def published_frames(session) -> dict:
    """``poses.csv``'s rows as {(epoch, frame): reason} ("" where the fish was found, else ``lost``,
    ``skipped`` or ``dropped``)."""
    from rig.poses import read_poses

    table = read_poses(Path(session) / "poses.csv")
    epochs = table.epoch if table.epoch is not None else np.zeros(len(table.frame), np.int64)
    reasons = table.reason if table.reason is not None else np.where(table.found, "", "lost")
    return {(int(e), int(f)): str(r) for e, f, r in zip(epochs, table.frame, reasons)}


def frames(rows: dict, capture: dict) -> dict:
    """Every frame capture published has a row in ``poses.csv``, and the camera delivered every exposure.

    Parameters
    ----------
    rows : dict
        :func:`published_frames`.
    capture : dict
        Capture's stage in the launcher's summary: ``counts`` over the run (``published``) and
        ``figures`` (``camera_dropped``: exposures the camera never delivered, the gaps in its frame
        indices).
    """
    published = int(capture.get("counts", {}).get("published", 0))
    camera_dropped = capture.get("figures", {}).get("camera_dropped", 0)
    by_reason = {r: 0 for r in ("tracked", "lost", "skipped", "dropped", "missed")}
    for reason in rows.values():
        by_reason["tracked" if reason == "" else reason] = by_reason.get("tracked" if reason == "" else reason, 0) + 1
    gaps = 0
    for epoch in {e for e, _ in rows}:
        idx = sorted(f for e, f in rows if e == epoch)
        gaps += (idx[-1] - idx[0] + 1) - len(idx)
    ok = published > 0 and len(rows) == published and gaps == 0
    line = (f"frames: {'PASS' if ok else 'FAIL'}: capture published {published}, poses.csv has {len(rows)} rows "
            f"({by_reason['tracked']} found, {by_reason['lost']} lost, {by_reason['skipped']} skipped, {by_reason['dropped']} dropped); "
            f"{by_reason['missed']} rows missed (the session did not receive the frame's message, its row inferred); "
            f"{gaps} frame indices missing (the camera says it dropped {camera_dropped})")
    return {"ok": ok, "line": line, "published": published, "rows": len(rows), "gaps": gaps, "camera_dropped": camera_dropped,
            **by_reason}


def recording(session, rows: dict, camera=None, verify_every: int = 1) -> dict:
    """Every published frame is in the recording (``session/recording``), and the recording reads back.

    Parameters
    ----------
    rows : dict
        :func:`published_frames` (the published frames).
    camera : sim.camera.SimCamera, optional
        The run's sim camera: frames read back are compared bit for bit with its rendering (whole
        frames entire, crops over the crop). Without one, the frames read back are only counted.
    verify_every : int
        Compare every this many frames read back (the sim's rendering costs a few ms a frame); every
        frame is read back and counted.
    """
    from rig.recording import read_csv, segments

    folder = Path(session) / "recording"
    files = segments(folder) if folder.exists() else []
    if not files:
        return {"ok": False, "line": f"recording: FAIL: no recording in {folder}", "csv_rows": 0}
    table = np.concatenate([read_csv(f.with_suffix(".csv")) for f in files])
    recorded = {(int(e), int(f)) for e, f in table[:, :2]}
    lost = sorted(set(rows) - recorded)
    read = _read_back(folder, camera, verify_every)
    ok = not lost and read["frames_read"] == len(table) and (camera is None or read["frames_verified"] == read["frames_compared"])
    line = (f"recording: {'PASS' if ok else 'FAIL'}: {len(table)} rows in the timestamp CSVs of {len(files)} segment(s), "
            f"{len(lost)} published frames not in them{' (first: ' + str(lost[:5]) + ')' if lost else ''}; "
            f"{read['frames_read']} frames read back" + (f", {read['frames_verified']} of {read['frames_compared']} compared bit-exact"
                                                         if camera is not None else ""))
    return {"ok": ok, "line": line, "segments": len(files), "csv_rows": len(table), "frames_lost": len(lost), **read}


def _read_back(folder: Path, camera, every: int) -> dict:
    from rig.video import VideoReader

    n = compared = verified = 0
    roi_frames = 0
    mismatches = []
    with VideoReader(folder) as reader:
        for f in reader:
            if f.pixels is None or f.stamp is None:
                mismatches.append(f.index)
                continue
            n += 1
            roi_frames += f.roi is not None
            if camera is None or (n - 1) % every:
                continue
            compared += 1
            want = camera.render(f.stamp[1])
            if f.roi is None:
                good = np.array_equal(f.pixels, want)
            else:
                x, y, w, h = f.roi
                good = np.array_equal(f.pixels[y:y + h, x:x + w], want[y:y + h, x:x + w])
            verified += good
            if not good and len(mismatches) < 20:
                mismatches.append(int(f.stamp[1]))
    return {"frames_read": n, "frames_compared": compared, "frames_verified": verified, "roi_frames": roi_frames,
            "mismatches": mismatches}


def _csv_rows(path: Path) -> int:
    if not path.exists():
        return 0
    with open(path, newline="") as f:
        return max(0, sum(1 for _ in f) - 1)


def streams(session, stages: dict, displays) -> dict:
    """Every ``stimulus`` the animator published and every ``shown`` of each display is a session CSV row.

    Parameters
    ----------
    stages : dict
        The launcher summary's ``stages`` (counts per node over the run).
    displays : list of str
        ``[rig] displays``.
    """
    session = Path(session)
    several = len(displays) > 1
    stimulus_rows = sum(_csv_rows(session / (f"stimulus.{d}.csv" if several else "stimulus.csv")) for d in displays)
    animator = int(stages.get("animator", {}).get("counts", {}).get("published", 0))
    shown = {}
    ok = stimulus_rows == animator and animator > 0
    for d in displays:
        published = int(stages.get(f"display.{d}", {}).get("counts", {}).get("published", 0))
        rows = _csv_rows(session / (f"shown.{d}.csv" if several else "shown.csv"))
        shown[d] = {"published": published, "rows": rows}
        ok = ok and rows == published and published > 0
    missed = _missed_by_topic(session)
    line = (f"streams: {'PASS' if ok else 'FAIL'}: animator published {animator} stimuli, {stimulus_rows} rows; "
            + ", ".join(f"display.{d} showed {v['published']}, {v['rows']} rows" for d, v in shown.items())
            + ("; the session missed (seq gaps) " + ", ".join(f"{n} {t}" for t, n in missed.items()) if missed else ""))
    return {"ok": ok, "line": line, "stimulus_published": animator, "stimulus_rows": stimulus_rows, "shown": shown,
            "missed": missed}


def _missed_by_topic(session: Path) -> dict:
    """{topic: messages the session missed} from its ``summary.json`` (``recorded``), where any were."""
    try:
        topics = json.loads((session / "summary.json").read_text()).get("recorded", {}).get("topics", {})
    except (OSError, ValueError):
        return {}
    return {t: c["missed"] for t, c in topics.items() if c.get("missed")}


def trial(session, rows: dict) -> dict:
    """The trial's counts add up (its ``trial.json``, ``trials.csv`` and ``trial_samples.csv``).

    - the trials node has a sample for every frame that was tracked (found or lost) from its first to
      its last sample: it lost no pose;
    - per phase, the time in its zones (which cover the tank) plus the untracked time is the phase's
      length, to 1 ms;
    - every display switch was accepted by the animator and reached the screen.
    """
    session = Path(session)
    path = session / "trial.json"
    if not path.exists():
        return {"ok": False, "line": f"trial: FAIL: no {path} (the trial did not finish; see logs/trials.log)"}
    summary = json.loads(path.read_text())
    with open(session / "trial_samples.csv", newline="") as f:
        samples = [int(r["frame"]) for r in csv.DictReader(f)]
    problems = []
    missing = 0
    if samples:
        epoch = summary.get("epoch") or 0
        lo, hi = min(samples), max(samples)
        tracked = {f for (e, f), reason in rows.items() if e == epoch and lo <= f <= hi and reason in ("", "lost")}
        missing = len(tracked - set(samples))
        if missing:
            problems.append(f"{missing} tracked frames without a sample")
    else:
        problems.append("no samples")
    if summary.get("frames") != len(samples):
        problems.append(f"trial.json says {summary.get('frames')} frames, trial_samples.csv has {len(samples)}")
    phases = []
    for p in summary["phases"]:
        length = p["t1_s"] - p["t0_s"]
        total = sum(p["time_in_zone_s"].values()) + p["untracked_s"]
        phases.append({"phase": p["phase"], "seconds": round(length, 3), "zones_plus_untracked_s": round(total, 3),
                       "untracked_s": p["untracked_s"], "preference_index": p["preference_index"]})
        if abs(total - length) > 1e-3:
            problems.append(f"phase {p['phase']}: zones {sum(p['time_in_zone_s'].values()):.3f} s + untracked {p['untracked_s']:.3f} s "
                            f"!= {length:.3f} s")
    switches = summary.get("switches", [])
    for s in switches:
        if s.get("answer") != "accepted" or s.get("shown_frame") is None:
            problems.append(f"switch of {s['display']} to {s['stimulus']} in {s['phase']}: answer {s.get('answer')}, "
                            f"shown at frame {s.get('shown_frame')}")
    ok = not problems
    line = (f"trial: {'PASS' if ok else 'FAIL'}: {len(samples)} samples ({missing} tracked frames missing), {len(phases)} phases "
            f"adding up, {sum(1 for s in switches if s.get('answer') == 'accepted' and s.get('shown_frame') is not None)}/{len(switches)} "
            f"switches accepted and shown" + (f"; {'; '.join(problems[:5])}" if problems else ""))
    return {"ok": ok, "line": line, "samples": len(samples), "missing": missing, "phases": phases, "switches": len(switches),
            "problems": problems}


def memory(samples: list[dict], nodes, warmup_s: float, until_s: float | None = None,
           max_mb_per_hour: float = MAX_GROWTH_MB_PER_HOUR, noise_mb: float = NOISE_MB) -> dict:
    """Each node's resident memory after warm-up: first and last MB, growth (MB, the last minus the first
    sample), rate (MB/hour, a least-squares line through the samples) and whether it is flat (rate at
    most ``max_mb_per_hour``, or growth at most ``noise_mb``).

    Parameters
    ----------
    samples : list of dict
        ``{"t_s", "<node>_rss_mb", ...}`` (:class:`rig.bench_soak.Sampler`'s rows).
    warmup_s : float
        Samples before this are left out.
    until_s : float, optional
        Samples after this are left out too (a trial's end: then its node writes its files and draws
        its picture, which is no growth of the run).
    """
    per_node, failing = {}, []
    for name in nodes:
        pts = [(r["t_s"], r[f"{name}_rss_mb"]) for r in samples
               if warmup_s <= r["t_s"] <= (until_s if until_s is not None else float("inf")) and f"{name}_rss_mb" in r]
        if len(pts) < 2:
            per_node[name] = {"samples": len(pts)}
            failing.append(f"{name} (too few samples)")
            continue
        t, mb = np.array(pts).T
        rate = float(np.polyfit(t / 3600.0, mb, 1)[0]) if t[-1] > t[0] else 0.0
        growth = float(mb[-1] - mb[0])
        flat = rate <= max_mb_per_hour or growth <= noise_mb
        per_node[name] = {"samples": len(pts), "first_mb": round(float(mb[0]), 1), "last_mb": round(float(mb[-1]), 1),
                          "max_mb": round(float(mb.max()), 1), "growth_mb": round(growth, 2), "mb_per_hour": round(rate, 2), "flat": flat}
        if not flat:
            failing.append(f"{name} +{growth:.1f} MB ({rate:.1f} MB/h)")
    ok = not failing
    line = (f"memory: {'PASS' if ok else 'FAIL'}: after {warmup_s / 60:g} min of warm-up"
            + (f" to {until_s / 60:.1f} min" if until_s is not None else "") + ", "
            + ", ".join(f"{n} {v['first_mb']:.0f}->{v['last_mb']:.0f} MB ({v['growth_mb']:+.1f} MB, {v['mb_per_hour']:+.1f} MB/h)"
                        for n, v in per_node.items() if "first_mb" in v)
            + f" (flat: <= {max_mb_per_hour:g} MB/h or <= {noise_mb:g} MB)" + (f"; growing: {', '.join(failing)}" if failing else ""))
    return {"ok": ok, "line": line, "nodes": per_node, "warmup_s": warmup_s, "until_s": until_s, "max_mb_per_hour": max_mb_per_hour,
            "noise_mb": noise_mb}
