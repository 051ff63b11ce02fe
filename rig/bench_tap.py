"""What ``vfish bench latency`` and ``vfish bench photon`` read off the wire during a run, and the
figures they make of it against the sim's truth.

:class:`Tap` is a thread that subscribes, beside the launcher, to every ``stimulus.NAME`` (the animator)
and ``shown.NAME`` (each display) and keeps a compact record of each message. From it:

- ``pipeline``: exposure -> ``t.received`` at the animator, once per camera frame, over the frames a
  stimulus descends from (the animator stamps ``received`` when a pose arrives; a stimulus carries the
  newest pose's stamps);
- ``prediction_mm``: the live fish's head predicted to ``t_show`` (the stimulus's ``live.predicted``)
  against the sim's true head at ``t_show``; ``lag_mm``: the newest tracked head (``live.head``) against
  the same truth; both only where the sim fish swims faster than one body length a second
  (ARCHITECTURE.md, Benchmarks).

The truth is the sim camera's (:meth:`sim.camera.SimCamera.truth_at`), made again here from the same
settings: a free-running sim camera exposes frame i at ``t0 + i / fps`` of CLOCK_MONOTONIC, so each
capture start (epoch) gives its ``t0`` from any (frame, exposure) pair. Millimetres are the sim's own
scale, ``[fish] length_mm`` over the sim fish's length in pixels.
"""

from __future__ import annotations

import threading

import numpy as np

from rig import wire


class Tap(threading.Thread):
    """Records the ``stimulus.`` and ``shown.`` messages of a running rig (start it before the rig).

    Attributes
    ----------
    stimuli : list of dict
        ``topic, seq, epoch, frame, t`` (the stage stamps), ``t_show``, ``live``.
    shown : list of dict
        ``topic, seq, epoch, frame, t``, ``stimulus_seq``, ``marker`` (or None).
    edges : dict
        The photodiode's edges from ``stats.capture`` (:mod:`capture.photodiode`), each once:
        ``(box epoch, box µs) -> (level, t_ns)``.
    """

    def __init__(self, config):
        super().__init__(name="bench-tap", daemon=True)
        rig = config.rig
        self._endpoints = [rig.endpoint("animator"), rig.endpoint("capture")] + [rig.endpoint(f"display.{d}") for d in rig.displays]
        self._allow_remote = rig.allow_remote
        self._halt = threading.Event()
        self._ready = threading.Event()
        self.stimuli: list[dict] = []
        self.shown: list[dict] = []
        self.edges: dict = {}

    def start(self) -> None:
        super().start()
        self._ready.wait(5.0)

    def run(self) -> None:
        sub = wire.Collector(self._endpoints, ["stimulus.", "shown.", "stats.capture"], allow_remote=self._allow_remote)
        self._ready.set()
        try:
            while not self._halt.is_set():
                for m in sub.receive_waiting(50):
                    h = m.header
                    if m.kind == "stats":
                        for level, t_ns, box_us, epoch in h["figures"].get("photodiode_edges", []):
                            self.edges[(epoch, box_us)] = (level, t_ns)
                        continue
                    rec = {"topic": m.topic, "seq": h["seq"], "epoch": h.get("epoch", 0), "frame": h["frame"], "t": dict(h["t"])}
                    if m.kind == "stimulus":
                        rec.update(t_show=h["t_show"], live=h.get("live"))
                        self.stimuli.append(rec)
                    else:
                        rec.update(stimulus_seq=h["stimulus_seq"], marker=h.get("marker"))
                        self.shown.append(rec)
        finally:
            sub.close()

    def stop(self) -> None:
        self._halt.set()
        self.join(5.0)


def pipeline_ms(stimuli) -> np.ndarray:
    """Exposure -> received (ms), once per camera frame (epoch, frame) that a stimulus descends from."""
    seen, out = set(), []
    for s in stimuli:
        key = (s["epoch"], s["frame"])
        t = s["t"]
        if key in seen or "exposure" not in t or "received" not in t:
            continue
        seen.add(key)
        out.append((t["received"] - t["exposure"]) / 1e6)
    return np.asarray(out, dtype=float)


def sim_truth(config):
    """The sim camera of ``config`` (``[capture]`` size, fps, seed; ``[sim]``; ``[fish]``), for its truth."""
    from sim.camera import SimCamera

    c = config.capture
    return SimCamera(width=c.width, height=c.height, fps=c.fps, seed=c.seed, fish=config.fish, sim=config.sim)


def prediction_errors(stimuli, camera, length_mm: float, min_speed_bl_s: float = 1.0) -> dict:
    """``prediction_mm`` and ``lag_mm`` samples (see the module docstring) and what they were taken over.

    Parameters
    ----------
    stimuli : list of dict
        :attr:`Tap.stimuli`.
    camera : sim.camera.SimCamera
        The run's sim camera (free-running: frame i exposed at ``t0 + i / fps``).
    length_mm : float
        ``[fish] length_mm``: with the sim fish's length in px, the scale (mm per px).
    min_speed_bl_s : float
        Only instants where the sim fish swims faster than this (body lengths/s).

    Returns
    -------
    dict
        ``prediction_mm``, ``lag_mm`` (ndarrays), ``speed_bl_s`` (the fish's speed at each sample),
        ``mm_per_px``, ``considered`` (stimuli with a live fish).
    """
    length_px = float(camera.sim.fish_length_px)
    mm_per_px = float(length_mm) / length_px
    period_ns = 1e9 / camera.fps
    t0 = {}
    pred, lag, speed = [], [], []
    considered = 0
    for s in stimuli:
        live, t = s.get("live"), s["t"]
        if not live or "predicted" not in live or "exposure" not in t or s["frame"] < 0:
            continue
        considered += 1
        origin = t0.setdefault(s["epoch"], t["exposure"] - s["frame"] * period_ns)
        t_s = (s["t_show"] - origin) / 1e9
        if t_s < 0:
            continue
        v = camera.path.state_at(t_s).speed / length_px
        if v <= min_speed_bl_s:
            continue
        truth = camera.truth_at(t_s).head
        pred.append(float(np.hypot(*(np.asarray(live["predicted"]) - truth))) * mm_per_px)
        lag.append(float(np.hypot(*(np.asarray(live["head"]) - truth))) * mm_per_px)
        speed.append(v)
    return {"prediction_mm": np.asarray(pred), "lag_mm": np.asarray(lag), "speed_bl_s": np.asarray(speed),
            "mm_per_px": mm_per_px, "considered": considered}
