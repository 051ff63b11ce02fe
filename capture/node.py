"""The capture node: reads the camera and publishes ``frame``.

Subscribes: ``control.*`` (from ``vfish control``: ``record start [DIR] | stop``, ``mark LABEL``).
Publishes: ``frame`` (grey pixels, with ``t.exposure`` and ``t.captured``) and ``stats.capture``. The
pixels go into the frame ring (:mod:`rig.ring`) and the message carries ``slot`` and ``gen``: the sim
camera draws each frame straight into its slot, other sources' frames are copied in (one copy, the
message out as it starts); on a ``tcp://`` endpoint they travel inline instead, zero-copy.
Config: ``[capture]`` (source, size, rate, trigger box), ``[record]`` (the recorder), ``[rig]``, ``[fish]``
and ``[sim]`` for the sim camera.

Whatever must be lossless is done here, before publishing: the recorder is fed every frame first.
The recorder starts as the camera opens, measured on a first frame that is not published
(``[record] enabled``), or on ``vfish control record start [DIR]``, and stops on ``record stop``; a commanded start measures the machine and a stop finishes the files in
a thread of their own (:class:`RecordJob`), so the camera loop never waits, and the answer goes out
when that is done.
The ring is made at the first frame of each start (unlinking one a killed capture left) and unlinked
when the node closes.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from capture.photodiode import PhotodiodeLink
from capture.source import EndOfStream, SourceError, source_class
from rig import ring
from rig.node import LATER, NodeFailure, NodeRuntime, run_node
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


#: how long a ``record stop`` (and the node's close) lets the recorder drain and finish its files (s):
#: within ARCHITECTURE.md's 1.5 s
RECORD_CLOSE_S = 0.9


class RecordJob:
    """A ``record start`` or ``record stop`` carried out in a thread, with the request it answers.

    ``work()`` returns the answer's text (start: a :class:`capture.recorder.Recorder`, kept in
    :attr:`result`); an error of the recorder is the refusal."""

    def __init__(self, what: str, request: dict, work):
        self.what, self.request, self.result, self.error = what, request, None, None
        self._work = work
        self.thread = threading.Thread(target=self._run, name=f"record-{what}", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        from capture.recorder import RecorderError

        try:
            self.result = self._work()
        except (RecorderError, OSError, ValueError) as exc:
            self.error = str(exc)
        except Exception as exc:  # an encoder's own error: the command is refused with it, the camera goes on
            self.error = f"{type(exc).__name__}: {exc}"

    def done(self) -> bool:
        return not self.thread.is_alive()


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
        self._record_job = None  # a record start or stop under way (RecordJob)
        self._newest = None  # the newest frame (a sample for a commanded start's measurement)
        self.runtime.control_handlers["record"] = self.record_command
        self._last_index = None
        self.dropped = 0
        self.inline = pixels_inline(config.rig.endpoint(self.name))
        #: the camera draws each frame straight into its ring slot (no copy); else frames are copied in
        self.fills = not self.inline and getattr(self.source, "fills", False)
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
        if self.config.record.enabled and self.recorder is None and not self._record_closed:
            self.recorder_before_the_run()

    def recorder_before_the_run(self) -> None:
        """Measure the recorder ([record] enabled) on a first frame, then start the camera again: the
        measurement (up to a second) comes before the run's first exposure. Made at the first published
        frame instead, it held up the capture loop, and a free-running camera dropped what it exposed
        meanwhile (19 frames at 30 fps in a soak)."""
        first = None
        try:
            while first is None and not self.runtime.stop.is_set():
                first = self.source.read()
        except EndOfStream:  # nothing to record: the loop sees the end of the stream itself
            return
        except SourceError as exc:
            raise NodeFailure(f"camera: {exc}") from None
        if first is None:  # asked to stop
            return
        self.open_recorder(first)
        self.source.close()
        try:
            self.source.open()  # the sample is not published: the run starts at the camera's next first frame
        except SourceError as exc:
            raise NodeFailure(f"camera: {exc}") from None

    def open_recorder(self, first) -> None:
        """Start the recorder ([record]) for frames like ``first`` (a sample for the disk-use estimate); every
        frame is handed to it before it is published. The disk is checked here and while it records.

        A restarted node (the launcher restarts one that crashed) or a reused ``[record] dir`` finds the
        earlier segments there: the recorder numbers on after them and never overwrites one."""
        from capture.recorder import RateError, RecorderError
        from rig.config import ConfigError

        try:
            recorder = self.make_recorder(self.record_dir(), first.pixels)
        except RateError as exc:  # this machine cannot record what the config asks: no restart helps
            raise ConfigError(f"recorder: {exc}") from None
        except RecorderError as exc:
            raise NodeFailure(f"recorder: {exc}") from None
        self.use_recorder(recorder)
        if recorder.first_segment:
            self.runtime.log.warning("%s already holds segments (a restarted node or a reused folder): they are kept, "
                                     "this recording starts at segment %04d", recorder.directory, recorder.first_segment)

    def record_dir(self) -> Path:
        """Where a recording goes without a folder named: ``[record] dir`` (the session's ``recording/``
        under the launcher), else ``recordings/<date-time>/``."""
        rec = self.config.record
        return Path(rec.dir) if rec.dir else Path("recordings") / time.strftime("%Y-%m-%d_%H-%M-%S")

    def make_recorder(self, directory, sample):
        """A :class:`capture.recorder.Recorder` into ``directory`` for frames like ``sample``: the checks of
        every start (the disk's free space, what this machine holds at the camera's rate) raise a
        one-line RecorderError (RateError for the rate)."""
        from capture.recorder import Recorder

        return Recorder(directory, self.config.record, fps=self.source.fps or self.config.capture.fps, shape=tuple(sample.shape),
                        dtype=sample.dtype, sample=sample, epoch=getattr(self.runtime, "epoch", 0),
                        polarity=self.config.tracker.polarity)

    def use_recorder(self, recorder) -> str:
        """Feed ``recorder`` every frame from the next one on; says what it records, for the log and an answer."""
        self.recorder = recorder
        plan = recorder.plan
        said = (f"recording to {Path(recorder.directory).resolve()} ({plan.codec}, {plan.mode}; holds about {plan.sustained_fps:.0f} fps here), "
                f"about {recorder.estimate_gb_per_hour:.1f} GB per hour")
        self.runtime.log.info("%s", said)
        self.runtime.figures["record_plan"] = {"codec": plan.codec, "mode": plan.mode, **plan.measured}
        self.runtime.figures["record_first_segment"] = recorder.first_segment
        self.runtime.figures["record_dir"] = str(recorder.directory)
        self._record_error_logged = False
        return said

    def record_command(self, action: str, dir: str = ""):
        """``vfish control record start [DIR] | stop``: the recorder's measurement and its closing run in a
        :class:`RecordJob`; :meth:`poll_record_job` answers when it is done (refused: why, in one line)."""
        if self._record_job is not None:
            raise ValueError(f"the recorder is still {self._record_job.what} (answer pending): try again in a moment")
        if action == "stop":
            if self.recorder is None:
                raise ValueError("not recording")
            recorder, self.recorder, self._record_closed = self.recorder, None, True  # no frame goes to it from now on
            self._record_job = RecordJob("stopping", self.runtime.request, lambda: self.close_recorder(recorder))
            return LATER
        if action != "start":
            raise ValueError(f"action: expected start or stop, got {action!r}")
        if self.recorder is not None:
            raise ValueError(f"already recording to {self.recorder.directory} (record stop first)")
        if self._newest is None:
            raise ValueError("no camera frame yet: start the recording once the camera runs")
        directory, sample = Path(dir) if dir else self.record_dir(), self._newest.pixels.copy()
        self._record_job = RecordJob("starting", self.runtime.request, lambda: self.make_recorder(directory, sample))
        return LATER

    def poll_record_job(self) -> None:
        """Answer a finished :class:`RecordJob`: a started recorder is fed from the next frame on."""
        job = self._record_job
        if job is None or not job.done():
            return
        self._record_job = None
        if job.error is not None:
            self.runtime.counts["errors"] += 1
            self.runtime.log.warning("control record %s refused: %s", job.what.replace("ing", ""), job.error)
            self.runtime.answer(job.request, False, job.error)
        elif job.what == "starting":
            self.runtime.answer(job.request, True, self.use_recorder(job.result))
        else:
            self.runtime.answer(job.request, True, job.result)

    def close_recorder(self, recorder, timeout_s: float = RECORD_CLOSE_S) -> str:
        """Drain and close ``recorder`` (its files finished); its counts into the figures; what it did."""
        st = recorder.close(timeout_s=timeout_s)
        self.runtime.log.info("recording closed: %d frames written, %d dropped %s", st["written"], st["dropped"],
                              st["dropped_frames"][:10] if st["dropped"] else "")
        self.runtime.figures.update({"record_written": st["written"], "record_dropped": st["dropped"]})
        if st["error"]:  # the session summary says when and why the recording stopped
            self.runtime.figures.update({"record_error": st["error"], "record_stopped_at": st["stopped_at"]})
        return f"recording closed: {st['written']} frames written, {st['dropped']} dropped, in {Path(recorder.directory).resolve()}"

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
        out = self.slot_to_fill() if self.fills else None
        try:
            captured = self.source.read(out=out) if out is not None else self.source.read()
        except EndOfStream as exc:
            self.runtime.log.info("%s", exc)
            self.runtime.stop.set()
            return
        except SourceError as exc:
            raise NodeFailure(f"camera: {exc}") from None
        if self._record_job is not None:
            self.poll_record_job()
        if captured is None:  # none within READ_WAIT_S: housekeeping, and a stop is seen
            return
        self._newest = captured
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
        elif out is not None and pixels is out:  # drawn in its slot: nothing to copy
            slot, gen = self.ring.filled()
            self.runtime.publish("frame", {**fields, "slot": slot, "gen": gen}, frame=captured.index, t=t)
        else:
            # the message goes out as the copy starts: readers copy right behind the writer (rig.ring)
            self.write_ring(pixels, lambda slot, gen: self.runtime.publish("frame", {**fields, "slot": slot, "gen": gen},
                                                                             frame=captured.index, t=t))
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

    def write_ring(self, pixels, announce=None) -> tuple[int, int]:
        """Copy a frame into the ring (made at the first frame, for its shape and dtype); its slot and gen.
        ``announce(slot, gen)`` sends the frame message once the slot is marked (:meth:`rig.ring.FrameRing.write`)."""
        try:
            return self._ring_for(pixels.shape, pixels.dtype).write(pixels, announce)
        except ring.RingError as exc:
            raise NodeFailure(str(exc)) from None

    def slot_to_fill(self):
        """The ring slot the camera draws its next frame into (a source that :attr:`~capture.source.FrameSource.fills`:
        the sim camera), the ring made for the source's shape and dtype at the first frame."""
        try:
            return self._ring_for(tuple(self.source.shape), self.source.dtype).slot_to_fill()
        except ring.RingError as exc:
            raise NodeFailure(str(exc)) from None

    def _ring_for(self, shape, dtype) -> ring.FrameRing:
        if self.ring is None:
            self.ring = ring.FrameRing(ring.ring_name(self.config.rig.resolved_runtime_dir()), ring.slots_for(self.config.rig.hwm),
                                       shape, dtype, self.runtime.epoch)
        return self.ring

    def run(self) -> None:
        # the camera (and its trigger box) start only once the tracker listens: the run's first
        # exposure is its first frame, with nothing queued up while we waited
        self.runtime.wait_for_downstream()
        self.open()
        self.runtime.ready()
        self.runtime.run(self.step)

    def close(self) -> None:
        job, self._record_job = self._record_job, None
        if job is not None:  # a start measuring or a stop closing: let it end, then close what it opened
            job.thread.join(RECORD_CLOSE_S)
            if job.what == "starting" and job.result is not None:
                self.recorder = job.result
        if self.recorder is not None:
            # the queue holds what drains in 0.5 s; with finishing the files and the rest of the close, the
            # node is out within ARCHITECTURE.md's 1.5 s of SIGTERM
            self.close_recorder(self.recorder)
            self.recorder = None
            self._record_closed = True
        self.source.close()
        if getattr(self.source, "sim_box", None) is not None:
            self.source.sim_box.close()
        self._newest = None  # (a view of a ring slot, when the camera draws there)
        if self.ring is not None:
            self.ring.close()  # and unlinked: readers keep their mapping until they let it go
            self.ring = None
        self.runtime.close()


def main(argv=None) -> int:
    return run_node(CaptureNode, argv)
