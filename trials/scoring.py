"""Association time: per phase and zone, how long the live fish's head was where (ARCHITECTURE.md, Trials).

Input is one sample per camera frame: its exposure time (s from the trial's start) and the head point
in tank mm (NaN where the fish was not tracked). Each frame stands for the time until the next frame
(or the phase's end), at most :func:`max_gap_s` (a longer gap, frames dropped or skipped, is untracked
beyond that), so dropped frames do not bias the times: a short gap in the tracking (up to 0.5 s, in
which the fish swims about a body length at most) is bridged by the frame before it. Per phase and zone:

- ``time_in_zone_s``: the time of the frames whose head is in the zone;
- ``entries``: how often the head came into the zone: a frame inside after a tracked frame outside, or
  the phase's first tracked frame inside (an untracked stretch does not end a visit);
- ``first_entry_s``: from the phase's start to its first entry (empty: none);
- ``distance_mm``: the path the head swam (between consecutive tracked frames), ``mean_speed_mm_s`` that
  over the tracked time; ``untracked_s``: the phase's time without a tracked head (lost, skipped or
  never seen frames); these three are the phase's, repeated on its rows;
- ``preference_index`` = (t_A - t_B) / (t_A + t_B), t_A the time in the zones of the displays that
  show stimulus A in the phase (by stimulus, not side); empty where the phase does not show both or the
  fish visited neither.
"""

from __future__ import annotations

import numpy as np

from trials.zones import Zone, membership

#: the columns of trials.csv (ARCHITECTURE.md, Files: Trials)
COLUMNS = ("trial", "phase", "zone", "display", "stimulus", "time_in_zone_s", "entries", "first_entry_s", "distance_mm",
           "mean_speed_mm_s", "preference_index", "untracked_s")


def score_phase(t_s, head_mm, period_s: float, phase, zones: list[Zone], pair=(), trial: int = 1) -> list[dict]:
    """The rows of trials.csv for one phase.

    Parameters
    ----------
    t_s : array (n,)
        Exposure times (s from the trial's start) of the frames, in order.
    head_mm : array (n, 2)
        Head points in tank mm, NaN where untracked.
    period_s : float
        The camera's frame period (s).
    phase : trials.protocol.PhaseRun
        Its times select the frames (t0 <= t < t1); its ``show`` names each zone's stimulus.
    zones : list of Zone
    pair : (A, B)
        The stimuli of the preference index.
    """
    t = np.asarray(t_s, float)
    head = np.asarray(head_mm, float).reshape(-1, 2)
    sel = (t >= phase.t0) & (t < phase.t1)
    t, head = t[sel], head[sel]
    weight = frame_weights(t, phase.t1, period_s)
    found = np.all(np.isfinite(head), axis=1)
    inside = membership(zones, head)
    tracked_s = float(weight[found].sum())
    untracked = max(0.0, phase.seconds - tracked_s)
    hf = head[found]
    distance = float(np.sum(np.linalg.norm(np.diff(hf, axis=0), axis=1))) if len(hf) > 1 else 0.0
    speed = distance / tracked_s if tracked_s > 0 else 0.0
    times = {}
    rows = []
    for j, z in enumerate(zones):
        zin = inside[found, j]
        before = np.r_[False, zin[:-1]]
        entries_at = np.flatnonzero(zin & ~before)
        time_in = float(weight[found][zin].sum())
        times[z.name] = time_in
        first = float(t[found][entries_at[0]] - phase.t0) if len(entries_at) else None
        rows.append({"trial": trial, "phase": phase.name, "zone": z.name, "display": z.display,
                     "stimulus": phase.show.get(z.display, "") if z.display else "",
                     "time_in_zone_s": time_in, "entries": int(len(entries_at)), "first_entry_s": first,
                     "distance_mm": distance, "mean_speed_mm_s": speed, "untracked_s": untracked})
    pi = preference_index(rows, pair)
    for r in rows:
        r["preference_index"] = pi
    return rows


def max_gap_s(period_s: float) -> float:
    """The longest time one frame stands for: 4 camera periods, at least 0.5 s."""
    return max(4.0 * period_s, 0.5)


def frame_weights(t_s, t_end: float, period_s: float) -> np.ndarray:
    """The time (s) each frame stands for: until the next frame (the last: until ``t_end``, at most one
    period), at most :func:`max_gap_s`."""
    t = np.asarray(t_s, float)
    if t.size == 0:
        return np.zeros(0)
    nxt = np.r_[t[1:], min(t_end, t[-1] + period_s)]
    return np.clip(nxt - t, 0.0, max_gap_s(period_s))


def preference_index(rows: list[dict], pair) -> float | None:
    """(t_A - t_B) / (t_A + t_B) over a phase's rows (by stimulus), or None (see the module docstring)."""
    if len(pair) != 2:
        return None
    a, b = pair
    shown = {r["stimulus"] for r in rows if r["display"]}
    if a not in shown or b not in shown:
        return None
    ta = sum(r["time_in_zone_s"] for r in rows if r["display"] and r["stimulus"] == a)
    tb = sum(r["time_in_zone_s"] for r in rows if r["display"] and r["stimulus"] == b)
    return (ta - tb) / (ta + tb) if ta + tb > 0 else None


def score_trial(t_s, head_mm, period_s: float, phases, zones, pair=(), trial: int = 1) -> list[dict]:
    """:func:`score_phase` for every phase of a trial, in order."""
    return [row for p in phases for row in score_phase(t_s, head_mm, period_s, p, zones, pair, trial)]


def format_row(row: dict) -> dict:
    """A row as trials.csv writes it: seconds and mm to 4 decimals, the index to 4, None empty."""
    out = {}
    for k in COLUMNS:
        v = row.get(k)
        if v is None:
            out[k] = ""
        elif isinstance(v, float):
            out[k] = f"{v:.4f}"
        else:
            out[k] = v
    return out
