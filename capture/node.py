"""The capture node: reads the camera and publishes ``frame``.

Subscribes: ``control.*`` (from ``vfish control``).
Publishes: ``frame`` (grey pixels, with ``t.exposure`` and ``t.captured``) and ``stats.capture``. The
pixels go into the frame ring (:mod:`rig.ring`, one copy) and the message carries ``slot`` and ``gen``;
on a ``tcp://`` endpoint they travel inline instead, zero-copy.
Config: ``[capture]`` (source, size, rate, trigger box), ``[record]`` (the recorder), ``[rig]``, ``[fish]``
and ``[sim]`` for the sim camera.

Whatever must be lossless is done here, before publishing: the recorder is fed every frame first.
The ring is made at the first frame of each start (unlinking one a killed capture left) and unlinked
when the node closes.
"""

from __future__ import annotations

import time
from pathlib import Path

from capture.photodiode import PhotodiodeLink
from capture.source import EndOfStream, SourceError, source_class
from rig import ring
from rig.node import NodeFailure, NodeRuntime, run_node
from rig.wire import dtype_name, pixels_inline


def make_source(config, realtime: bool | None = None):
    """The configured camera source, not yet opened; wrapped by the trigger box when there is one."""
    cap = config.capture
    cls = source_class(cap.source)
    box, sim_box = (None, None)
    if cap.trigger != "none":
        from capture.triggered import TriggeredSource, trigger_for

        box, sim_box = trigger_for(cap)
    if cap.source == "sim":
        src = cls(cap, fish=config.fish, sim=config.sim, realtime=cap.realtime if realtime is None else realtime, trigger_box=sim_box)
    elif cap.source == "file":
        src = cls.from_config(cap)
        if realtime is not None:
            src.realtime = realtime
    else:
        src = cls(cap)
    if box is not None:
        src = TriggeredSource(src, box, rate_hz=cap.fps)
        src.sim_box = sim_box
    return src


def check(config) -> None:
    """Raise ConfigError where the capture node cannot work with ``config`` (its camera source's
    :meth:`~capture.source.FrameSource.check_config`); run by ``vfish config check`` and before a rig starts."""
    source_class(config.capture.source).check_config(config)


class CaptureNode:
    """Capture node: camera frames to ``frame`` messages."""

    name = "capture"

    def __init__(self, config, stop=None, install_signals=True, source=None, max_frames: int = 0):
        self.config = config
        self.runtime = NodeRuntime(self.name, config, stop=stop, install_signals=install_signals)
        self.source = source or make_source(config)
        self.photodiode = PhotodiodeLink(self.runtime, self.source, config)  # edges out; flips into a sim box
        self.max_frames = int(max_frames)
        self.recorder = None
        self._record_closed = False
        self._last_index = None
        self.dropped = 0
        self.inline = pixels_inline(config.rig.endpoint(self.name))
        self.ring = None

    def open(self) -> None:
        try:
            self.source.open()
        except SourceError as exc:
            raise NodeFailure(f"camera: {exc}") from None
        # this capture start's epoch: the frame indices of a restarted node begin at 0 again, and
        # (epoch, frame) keeps them apart downstream; monotonic, so a later start has a larger epoch
        self.runtime.epoch = time.monotonic_ns()
        self.runtime.figures.update({"source": self.source.name, "shape": list(self.source.shape), "fps_nominal": self.source.fps,
                                     "epoch": self.runtime.epoch})

    def open_recorder(self, first) -> None:
        """Start the recorder ([record]) at the first frame (a sample for the disk-use estimate); every
        frame is handed to it before it is published. The disk is checked here and while it records.

        A restarted node (the launcher restarts one that crashed) or a reused ``[record] dir`` finds the
        earlier segments there: the recorder numbers on after them and never overwrites one."""
        from capture.recorder import RateError, Recorder, RecorderError
        from rig.config import ConfigError

        rec = self.config.record
        directory = Path(rec.dir) if rec.dir else Path("recordings") / time.strftime("%Y-%m-%d_%H-%M-%S")
        try:
            self.recorder = Recorder(directory, rec, fps=self.source.fps or self.config.capture.fps, shape=tuple(first.pixels.shape),
                                     dtype=first.pixels.dtype, sample=first.pixels, epoch=getattr(self.runtime, "epoch", 0),
                                     polarity=self.config.tracker.polarity)
        except RateError as exc:  # this machine cannot record what the config asks: no restart helps
            raise ConfigError(f"recorder: {exc}") from None
        except RecorderError as exc:
            raise NodeFailure(f"recorder: {exc}") from None
        plan = self.recorder.plan
        self.runtime.log.info("recording to %s (%s, %s; holds about %.0f fps here), about %.1f GB per hour", directory,
                              plan.codec, plan.mode, plan.sustained_fps, self.recorder.estimate_gb_per_hour)
        self.runtime.figures["record_plan"] = {"codec": plan.codec, "mode": plan.mode, **plan.measured}
        if self.recorder.first_segment:
            self.runtime.log.warning("%s already holds segments (a restarted node or a reused folder): they are kept, "
                                     "this recording starts at segment %04d", directory, self.recorder.first_segment)
        self.runtime.figures["record_first_segment"] = self.recorder.first_segment
        self._record_error_logged = False

    def record(self, captured) -> None:
        self.recorder.submit(captured)
        st = self.recorder.stats() if self.runtime.counts["processed"] % 50 == 0 else None
        if st is not None:
            self.runtime.figures.update({"record_written": st["written"], "record_dropped": st["dropped"],
                                         "disk_free_mb": round(st["disk_free_mb"] or 0.0, 1)})
            if st["error"] and not self._record_error_logged:
                self._record_error_logged = True
                self.runtime.counts["errors"] += 1
                self.runtime.log.error("RECORDING STOPPED: %s (the loop goes on; %d frames written)", st["error"], st["written"])
                self.runtime.figures["record_error"] = st["error"]
                self.runtime.figures["record_stopped_at"] = st["stopped_at"]

    def step(self) -> None:
        try:
            captured = self.source.read()
        except EndOfStream as exc:
            self.runtime.log.info("%s", exc)
            self.runtime.stop.set()
            return
        except SourceError as exc:
            raise NodeFailure(f"camera: {exc}") from None
        if captured is None:  # none within READ_WAIT_S: housekeeping, and a stop is seen
            return
        if self._last_index is not None and captured.index > self._last_index + 1:
            self.dropped += captured.index - self._last_index - 1
        self._last_index = captured.index
        captured.epoch = self.runtime.epoch
        if self.config.record.enabled and self.recorder is None and not self._record_closed:
            self.open_recorder(captured)
        if self.recorder is not None:
            self.record(captured)
        pixels = captured.pixels
        t = {"exposure": int(captured.t_exposure_ns), "captured": int(captured.t_captured_ns)}
        fields = {"shape": list(pixels.shape), "dtype": dtype_name(pixels.dtype), "trigger": int(captured.trigger), "source": self.source.name}
        if self.inline:
            self.runtime.publish("frame", fields, frame=captured.index, t=t, pixels=pixels)
        else:
            slot, gen = self.write_ring(pixels)
            self.runtime.publish("frame", {**fields, "slot": slot, "gen": gen}, frame=captured.index, t=t)
        self.runtime.counts["processed"] += 1
        self.runtime.latency.add((captured.t_captured_ns - captured.t_exposure_ns) / 1e6)
        self.runtime.figures["camera_dropped"] = self.dropped
        self.photodiode.step()
        if hasattr(self.source, "stats") and self.runtime.counts["processed"] % 100 == 1:
            st = self.source.stats()
            self.runtime.figures["trigger"] = {k: st[k] for k in ("paired", "dropped_frames", "missed_pulses", "unpaired_frames", "reconnects")}
            self.runtime.figures["trigger_clock"] = st["clock"]
        if self.max_frames and self.runtime.counts["processed"] >= self.max_frames:
            self.runtime.stop.set()

    def write_ring(self, pixels) -> tuple[int, int]:
        """Copy a frame into the ring (made at the first frame, for its shape and dtype); its slot and gen."""
        try:
            if self.ring is None:
                self.ring = ring.FrameRing(ring.ring_name(self.config.rig.resolved_runtime_dir()), ring.slots_for(self.config.rig.hwm),
                                           pixels.shape, pixels.dtype, self.runtime.epoch)
            return self.ring.write(pixels)
        except ring.RingError as exc:
            raise NodeFailure(str(exc)) from None

    def run(self) -> None:
        # the camera (and its trigger box) start only once the tracker listens: the run's first
        # exposure is its first frame, with nothing queued up while we waited
        self.runtime.wait_for_downstream()
        self.open()
        self.runtime.ready()
        self.runtime.run(self.step)

    def close(self) -> None:
        if self.recorder is not None:
            # the queue holds what drains in 0.5 s; with finishing the files and the rest of the close, the
            # node is out within ARCHITECTURE.md's 1.5 s of SIGTERM
            st = self.recorder.close(timeout_s=0.9)
            self.runtime.log.info("recording closed: %d frames written, %d dropped %s", st["written"], st["dropped"],
                                  st["dropped_frames"][:10] if st["dropped"] else "")
            self.runtime.figures.update({"record_written": st["written"], "record_dropped": st["dropped"]})
            if st["error"]:  # the session summary says when and why the recording stopped
                self.runtime.figures.update({"record_error": st["error"], "record_stopped_at": st["stopped_at"]})
            self.recorder = None
            self._record_closed = True
        self.source.close()
        if getattr(self.source, "sim_box", None) is not None:
            self.source.sim_box.close()
        if self.ring is not None:
            self.ring.close()  # and unlinked: readers keep their mapping until they let it go
            self.ring = None
        self.runtime.close()


def main(argv=None) -> int:
    return run_node(CaptureNode, argv)
