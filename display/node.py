"""The display node ``display.NAME``: one monitor; at every refresh the newest stimulus, latched late.

Subscribes: ``stimulus.NAME`` (newest only; never queued); ``control.look`` (the trials node: a
stimulus's look, :meth:`DisplayNode.switch_look`).
Publishes: ``shown.NAME`` once per refresh, when the picture reached the screen: ``stimulus_seq`` of the
stimulus on it (-1 before the first), ``refresh`` (display frame counter), ``missed`` (refreshes missed
so far), ``t_next`` and ``t_latch`` of the next refresh (when it reaches the screen; when the display
takes the newest stimulus for it), ``marker`` (the photodiode marker's level, where ``[display] marker``
is on), ``look`` (the look drawn, ``""`` the display's own), and the stimulus's ``frame`` and ``t``
chain plus ``t.shown``; ``answer.look``; and ``stats.display.NAME`` (figures ``missed.NAME``,
``render_ms_p99``, ``lead_ms``, ``refresh_hz``, ``look``, ``stimuli_late``: stimuli that came after the
wait past the latch).
Config: ``[display.NAME]`` over ``[display]`` (mode window|headless, monitor, size, refresh rate, latch
margin, marker, look), ``[fish]``, ``[rig]``; the visible picture's mm from the calibration
(``[rig] calibration``: ``[display.NAME] width_mm, height_mm``).

The refresh loop is :class:`display.presenter.Presenter`'s: plan the next refresh, sleep until its latch,
take the newest stimulus (waiting a little for one that is late: :meth:`DisplayNode.take_stimulus`), draw,
swap, publish. A stimulus that decodes but cannot be drawn (a bad field)
is counted in ``errors``, logged and not shown; the last good picture stays up.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor

from display.context import DisplayError, create_surface
from display.presenter import Presenter
from rig import calibration as rig_calibration
from rig.config import ConfigError
from rig.errors import VfishError
from rig.node import LATER, NodeFailure, NodeRuntime, run_node
from rig.wire import now_ns

#: the display a plain ``vfish node display`` runs
DEFAULT_DISPLAY = "main"
#: the animator counts as live while its latest stimulus is younger than this (s): a late one is waited for
LIVE_S = 0.5


def check(config) -> None:
    """Raise ConfigError where a display cannot work with ``config``: its image files (texture,
    background, silhouettes) and body outline, read as the node reads them (no window, no GL), for each
    display of ``[rig] displays``; run by ``vfish config check`` and before a rig starts."""
    from display.mesh import FishShape
    from display.texture import read_image

    for name in config.rig.displays:
        d = config.named("display", name)
        where = "[display]" if len(config.rig.displays) == 1 else f"[display.{name}]"
        try:
            FishShape.from_config(d)
            for key, what in (("texture", "texture"), ("background_image", "background")):
                if getattr(d, key):
                    read_image(getattr(d, key), what)
        except VfishError as exc:
            raise ConfigError(f"{where} {exc}") from None


class DisplayNode:
    """Display node: ``stimulus.NAME`` messages to pictures on one monitor and ``shown.NAME`` messages."""

    name = "display"

    def __init__(self, config, stop=None, install_signals=True, display: str = DEFAULT_DISPLAY):
        if display not in config.rig.displays:
            raise ConfigError(f"display {display!r}: not in [rig] displays ({', '.join(config.rig.displays)})")
        check(config)  # a missing image is the config's fault: exit 78, not restarted (before any window or socket)
        try:  # the visible picture's mm are the calibration's ([display.NAME] width_mm, height_mm)
            self.placement = rig_calibration.for_config(config).display(display)
        except VfishError as exc:
            raise ConfigError(str(exc)) from None
        self.config = config
        self.display = display
        self.name = f"display.{display}"
        self.topic = f"shown.{display}"
        self.stimulus_topic = f"stimulus.{display}"
        self.runtime = NodeRuntime(self.name, config, stop=stop, install_signals=install_signals)
        self.presenter = None  # made by run(), in the thread that draws: a GL context is current in one thread
        self.current = None  # the stimulus message on the screen
        self._stimulus_ns = None  # when the latest stimulus came
        self.runtime.control_handlers["look"] = self.switch_look
        self._loader = None  # the thread that reads looks' images (made at the first look to load)
        self._loading: dict = {}  # look name -> (its checked spec, the future of its PreparedLook)
        self._look_requests: list = []  # control.look commands waiting for looks still loading
        self._look_at = None  # (stimulus name, look): the look to draw with the first stimulus of that name

    def open(self) -> None:
        """Make the window (or the headless surface) and the presenter; NodeFailure without a display or GL."""
        dc = dataclasses.replace(self.config.named("display", self.display), width_mm=self.placement.width_mm,
                                 height_mm=self.placement.height_mm)
        try:
            surface = create_surface(dc.mode, (dc.width_px, dc.height_px), monitor=dc.monitor, vsync=dc.vsync,
                                     fullscreen=dc.fullscreen)
            try:
                self.presenter = Presenter(dc, self.config.fish, surface=surface)
            except BaseException:
                surface.close()
                raise
        except DisplayError as exc:
            raise NodeFailure(f"{self.name}: {exc}") from None

    def switch_look(self, look: str | None = None, looks: dict | None = None, phase: str = "", stimulus: str = ""):
        """``control.look`` (the trials node): load the ``looks`` (name -> look, :func:`display.texture.check_look`)
        not loaded yet, each once, and draw ``look`` (``""``: the display's own) from the next refresh on,
        or, with ``stimulus``, from the first refresh that draws a stimulus of that name (the animator's
        switch to it), so that the look and the fish's behaviour change at the same refresh.
        A look is read and tinted in a thread of its own (:func:`display.scene.prepare_look`) and uploaded
        between refreshes (:meth:`poll_looks`), so no refresh waits for an image file; a command that needs
        a look still loading is answered once it is there. A newer switch cancels one still waiting."""
        from display.scene import prepare_look
        from display.texture import check_look

        scene = self.presenter.scene
        if not isinstance(looks or {}, dict):
            raise ValueError(f"looks: expected a map of look names to looks, got {looks!r}")
        waits = set()
        for name, spec in (looks or {}).items():
            try:
                if not isinstance(name, str) or not name:
                    raise ValueError("a look needs a name")
                checked = check_look(spec)
            except ValueError as exc:
                raise ValueError(f"look {name!r}: {exc}") from None
            loading = self._loading.get(name)
            if loading is not None and loading[0] == checked:
                waits.add(name)
            elif not scene.has_look(name, checked):
                if self._loader is None:
                    self._loader = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{self.name}-looks")
                self._loading[name] = (checked, self._loader.submit(prepare_look, scene.config, scene.fish, name, checked))
                waits.add(name)
        if look is not None:
            if not isinstance(look, str) or (look not in scene.looks and look not in self._loading):
                raise ValueError(f"no look {look!r} (loaded: {', '.join(n for n in scene.looks if n) or 'none'})")
            if look in self._loading:
                waits.add(look)
            self._look_at = None  # a look still waiting for its stimulus is superseded too
            for pending in [q for q in self._look_requests if q["look"] is not None]:  # superseded
                self._look_requests.remove(pending)
                self.runtime.answer(pending["request"], False, f"look {pending['look'] or 'of the display'}: superseded by "
                                    f"look {look or 'of the display'} before it had loaded")
        request = {"request": self.runtime.request, "look": look, "waits": waits, "phase": phase, "loaded": sorted(waits),
                   "stimulus": stimulus}
        if not waits:
            return self._do_look(request)
        self._look_requests.append(request)
        return LATER

    def _do_look(self, request: dict) -> str:
        """Switch to a request's look (its looks are loaded); the answer's text."""
        look, loaded = request["look"], request["loaded"]
        if look is None:
            return f"looks loaded: {', '.join(loaded) or 'none new'}"
        stimulus = request["stimulus"]
        if stimulus and (self.current is None or self.current.header.get("stimulus") != stimulus):
            self._look_at = (stimulus, look)  # set by step() with the first stimulus of that name
            when = f"with the first stimulus {stimulus}"
        else:
            self.set_look(look)
            when = "from the next refresh"
        return (f"look {look or 'of the display'} {when}" + (f" (phase {request['phase']})" if request["phase"] else "")
                + (f"; loaded now: {', '.join(loaded)}" if loaded else ""))

    def set_look(self, look: str) -> None:
        self.presenter.scene.set_look(look)
        self.runtime.figures["look"] = look
        self._look_at = None

    def poll_looks(self) -> None:
        """Upload the looks that finished loading (one per call: a texture's upload stays short) and
        answer the commands that waited for them."""
        done = next((n for n, (_, f) in self._loading.items() if f.done()), None)
        if done is None:
            return
        _, future = self._loading.pop(done)
        try:
            self.presenter.scene.add_look(future.result())
            failed = None
        except (ValueError, VfishError, OSError) as exc:
            failed = f"look {done!r}: {exc}"
            self.runtime.counts["errors"] += 1
            self.runtime.log.warning("%s", failed)
        for request in list(self._look_requests):
            if done not in request["waits"]:
                continue
            request["waits"].discard(done)
            if failed is not None:
                self._look_requests.remove(request)
                self.runtime.answer(request["request"], False, failed)
            elif not request["waits"]:
                self._look_requests.remove(request)
                self.runtime.answer(request["request"], True, self._do_look(request))

    def step(self) -> None:
        """One refresh: wait for the latch, take the newest stimulus, show it, publish ``shown.NAME``."""
        p = self.presenter
        if not p.wait_for_latch(self.runtime.stop):
            return
        msg = self.take_stimulus()
        stimulus = msg.header if msg is not None else None  # blank: the empty tank
        if self._look_at is not None and stimulus is not None and stimulus.get("stimulus") == self._look_at[0]:
            self.set_look(self._look_at[1])  # the look changes with the fish it belongs to
        try:
            shown = p.show(stimulus)
            if msg is not None:
                self.current = msg
                self.runtime.counts["processed"] += 1
        except ValueError as exc:  # a stimulus that decodes but cannot be drawn: counted, not shown
            self.runtime.counts["errors"] += 1
            self.runtime.log.warning("stimulus %s not shown: %s", msg.seq if msg is not None else "(none)", exc)
            shown = p.show(None)
        if p.should_close:
            self.runtime.stop.set()
        stim = self.current
        nxt = p.plan()
        fields = {"stimulus_seq": stim.seq if stim is not None else -1, "refresh": shown.refresh, "missed": shown.missed_total,
                  "t_next": nxt.t_next, "t_latch": nxt.t_latch, "look": p.scene.look}
        if shown.marker is not None:
            fields["marker"] = shown.marker
        t = {**(stim.t if stim is not None else {}), "shown": shown.t_shown_ns}
        self.runtime.publish(self.topic, fields, frame=stim.frame if stim is not None else -1, t=t)
        if msg is not None and "animated" in msg.t:
            self.runtime.latency.add((shown.t_shown_ns - msg.t["animated"]) / 1e6)
        f = self.runtime.figures
        f[f"missed.{self.display}"] = shown.missed_total
        f["refresh"] = shown.refresh
        f["refresh_hz"] = round(1e9 / p.clock.period_ns, 3)
        f["render_ms_p99"] = round(p.timer.p99_ns / 1e6, 3)
        f["lead_ms"] = round((nxt.t_next - nxt.t_latch) / 1e6, 3)
        if self._loading:
            self.poll_looks()

    def _receive(self, timeout_ms: int):
        msg = self.runtime.receive(timeout_ms=timeout_ms)
        if msg is not None and msg.topic != self.stimulus_topic:  # a display whose name starts with ours
            return None
        if msg is not None:
            self._stimulus_ns = now_ns()
        return msg

    def take_stimulus(self):
        """At the latch: the newest stimulus, or None (the same picture again).

        While the animator is live (a stimulus within the last :data:`LIVE_S`), one meant for an
        earlier refresh than the planned one (``t_show`` before ``t_next``) means the stimulus for this
        refresh is on its way: the display waits for it until its render p99 no longer fits before the
        refresh (:meth:`display.presenter.Presenter.wait_deadline`), then draws what it has. On a busy
        machine the animator's publish ~1 ms before the latch is often a little late; without the
        wait each such refresh would show the previous stimulus, a whole period older."""
        msg = self._receive(0)
        if self._stimulus_ns is None or now_ns() - self._stimulus_ns > LIVE_S * 1e9:
            return msg
        p = self.presenter
        t_next, deadline = p.plan().t_next, p.wait_deadline()
        earlier = t_next - p.clock.period_ns // 2  # a t_show before this is meant for an earlier refresh
        newest = msg if msg is not None else self.current
        while newest is None or int(newest.header.get("t_show", t_next)) < earlier:
            left_ms = (deadline - now_ns()) // 1_000_000
            if left_ms < 1:
                if newest is not None:  # it comes after the wait: a longer margin, or it shows a refresh late
                    p.timer.on_stimulus_missed(p.clock.period_ns)
                    self.runtime.figures["stimuli_late"] = self.runtime.figures.get("stimuli_late", 0) + 1
                break
            got = self._receive(int(min(left_ms, 50)))
            if got is not None:
                msg = newest = got
        return msg

    def run(self) -> None:
        """Open the display, warm up, serve until stopped; the GL is released here, by the thread that made it."""
        self.open()
        try:
            self.presenter.warm_up()
            self.runtime.serve(self.step)
        finally:
            self.presenter.close()
            self.presenter = None

    def close(self) -> None:
        if self._loader is not None:
            self._loader.shutdown(wait=False, cancel_futures=True)
            self._loader = None
        if self.presenter is not None:
            self.presenter.close()
            self.presenter = None
        self.runtime.close()


def main(argv=None) -> int:
    """``vfish node display [--display NAME]`` (also ``vfish node display.NAME``)."""
    import argparse

    parser = argparse.ArgumentParser(prog="vfish node display.NAME", description="One display: the newest stimulus.NAME at each refresh, "
                                     "latched late; shown.NAME out.",
                                     epilog="example: vfish node display.left --config rig.toml")
    parser.add_argument("--display", default=DEFAULT_DISPLAY, help="which display of [rig] displays (default main)")
    parser.add_argument("--config", help="rig config TOML (default: every default)")
    known, rest = parser.parse_known_args(argv)
    if {"-h", "--help"} & set(rest):
        parser.print_help()
        return 0
    name = known.display
    rest = (["--config", known.config] if known.config else []) + rest

    class Named(DisplayNode):
        __doc__ = DisplayNode.__doc__

        def __init__(self, config, stop=None, install_signals=True):
            super().__init__(config, stop=stop, install_signals=install_signals, display=name)

    Named.name = f"display.{name}"
    return run_node(Named, rest, prog=f"vfish node display.{name}")
