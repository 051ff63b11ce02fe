"""The console node: the operator's page in a browser, fed from the wire.

Subscribes: ``frame`` (while a page is open, drained every pass and the newest taken at ``[console]
fps``, drawn with the pose of its own frame when that comes within :data:`POSE_WAIT_S`, else with the
newest pose before it; with no page open, frames drop at its high-water mark), ``pose`` (the newest few), ``stimulus.*`` and ``shown.*`` of
every display (newest), ``stats.*`` of every node (all).
Publishes: nothing on the wire; commands from the page go out through the rig's control sender
(:func:`console.commands.send`), as ``vfish control`` sends them.
Config: ``[console]`` (address, port, image rate and size), ``[rig]`` (endpoints, displays,
``state_dir`` for the token), ``[fish]`` (the bone chain drawn on the image), ``[display]`` (each
screen's size in mm).

Two threads: the wire thread reads the subscribers and keeps a :class:`console.state.ConsoleState` and
the newest JPEG; the main thread runs the aiohttp server (:mod:`console.server`). The loop of the rig
never waits for the console: it is one more lossy subscriber.
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import errno
import logging
import math
import os
import signal
import sys
import threading
import time

import numpy as np

from console import commands, draw, state
from console import token as tokens
from rig import wire
from rig.config import ConfigError
from rig.node import EXIT_CONFIG, nodes_in_run, sd_notify, setup_logging

log = logging.getLogger("vfish.console")
#: how long an image waits for the pose of its own frame before it is drawn with the newest one (s)
POSE_WAIT_S = 0.1


def rig_nodes(config) -> list[str]:
    """The nodes whose stats the console shows, in pipeline order (``display.NAME`` per display)."""
    return nodes_in_run(config)


def displays_of(config) -> dict:
    """Display name -> (width_mm, height_mm) of its visible picture (``[display.NAME]`` over ``[display]``)."""
    return {name: (config.named("display", name).width_mm, config.named("display", name).height_mm) for name in config.rig.displays}


def endpoint_of(config, node: str) -> str | None:
    try:
        return config.rig.endpoint(node)
    except (KeyError, ValueError):
        return None


def zones_px(trial: dict | None) -> list:
    """The zones of a running trial as ``(name, points)`` in camera pixels, from the trials node's
    ``zones`` figure (``{"name": {"px": [[x, y], ...]}}``, :func:`trials.node.live_figures`)."""
    if not trial or not isinstance(trial.get("zones"), dict):
        return []
    return [(name, zone["px"]) for name, zone in trial["zones"].items() if isinstance(zone, dict) and zone.get("px")]


def finite(value):
    """``value`` with every NaN or infinite float (a figure of no samples) as None: JSON has neither."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


class ConsoleNode:
    """The ``console`` node: the wire thread and the page's data (the server's hub)."""

    name = "console"

    def __init__(self, config, stop: threading.Event | None = None):
        self.config = config
        self.settings = config.console
        self.stop = stop or threading.Event()
        self.fps = float(self.settings.fps)
        self.viewers = 0
        self.token = tokens.load_or_create(config.rig.resolved_state_dir())
        self.state = state.ConsoleState(rig_nodes(config), displays_of(config), config.rig.stats_interval_s)
        self._lock = threading.Lock()
        self._image: tuple = (0, None, None)
        self._sent = 0  # the newest image a page took
        self._ring = None  # the frame ring's reader, made at the first frame that is in it
        self._fractions = config.fish.fractions
        self._command_lock = threading.Lock()
        self.image_ms = state.SecondSeries(10)
        rig = config.rig
        remote = rig.allow_remote
        self._context = wire.new_context()
        displays = list(rig.displays)
        try:
            nodes = rig_nodes(config)
            endpoints = sorted({e for e in (endpoint_of(config, n) for n in nodes + ["trials"]) if e})
            self.stats = wire.Collector(endpoints, ["stats."], hwm=1000, context=self._context, allow_remote=remote)
            self.frames = wire.NewestSubscriber([rig.endpoint("capture")], ["frame"], hwm=1, context=self._context,
                                                allow_remote=remote)
            self.poses = wire.NewestSubscriber([rig.endpoint("tracker")], ["pose"], hwm=4, context=self._context,
                                               allow_remote=remote)
            self.stimuli = wire.NewestSubscriber([rig.endpoint("animator")], ["stimulus"], hwm=4 * len(displays),
                                                 context=self._context, allow_remote=remote)
            shown_eps = sorted({e for e in (endpoint_of(config, n) for n in nodes if n.startswith("display")) if e})
            self.shown = wire.NewestSubscriber(shown_eps, ["shown"], hwm=4 * len(displays), context=self._context,
                                               allow_remote=remote)
        except BaseException:
            wire.close_context(self._context)
            raise
        self._thread = threading.Thread(target=self._wire_loop, name="console-wire", daemon=True)

    # -- the hub the server reads ------------------------------------------------------------------

    def snapshot(self) -> dict:
        """The page's state (:meth:`console.state.ConsoleState.snapshot`), NaN and infinities as null."""
        with self._lock:
            snap = self.state.snapshot(time.monotonic())
        snap["console"] = {"fps": self.fps, "viewers": self.viewers, "image_ms": self.image_ms.recent(time.monotonic())}
        return finite(snap)

    def latest_image(self):
        """``(seq, jpeg, overlay)`` of the newest camera image (``jpeg`` None before the first)."""
        return self._image

    def image_sent(self, seq: int) -> None:
        """A page took image ``seq``: the next one may be made (no image is made that no page takes)."""
        self._sent = max(self._sent, seq)

    def command(self, body) -> dict:
        """Check and send one command from the page; the answer for the page (and the state's list)."""
        try:
            command, args = commands.parse(body, tuple(self.config.rig.displays))
        except commands.Refused as exc:
            answer = {"command": str(body.get("command") if isinstance(body, dict) else body)[:40], "ok": False,
                      "answer": str(exc), "sent": False}
        else:
            with self._command_lock:  # one sender binds the control endpoint at a time
                answer = commands.send(self.config, command, args)
        answer["at"] = round(time.time(), 3)
        log.info("control %s %s: %s", answer.get("command"), answer.get("args", {}), answer["answer"])
        with self._lock:
            self.state.on_answer(answer)
        return answer

    # -- the wire thread ---------------------------------------------------------------------------

    def _wire_loop(self) -> None:
        period = 1.0 / self.fps
        next_image = 0.0
        pending = None  # the frame of the next image, waiting for its pose: (key, pixels, bits, deadline)
        poses: collections.OrderedDict = collections.OrderedDict()  # (epoch, frame) -> pose header, the last few
        while not self.stop.is_set():
            now = time.monotonic()
            for msg in self.stats.receive_waiting(timeout_ms=0, limit=200):
                with self._lock:
                    self.state.on_stats(msg.header, now)
            for msg in self.poses.receive_latest(0, limit=8):
                poses[(msg.epoch, msg.frame)] = msg.header
                while len(poses) > 64:
                    poses.popitem(last=False)
            for msg in self.stimuli.receive_latest(0, limit=8):
                with self._lock:
                    self.state.on_stimulus(msg.topic, msg.header, now)
            for msg in self.shown.receive_latest(0, limit=8):
                with self._lock:
                    self.state.on_shown(msg.topic, msg.header, now)
            if self.viewers > 0:
                # drained every pass while a page is open, so the newest frame is at most a pass old; with
                # no page the frames wait at the high-water mark, where the publisher drops them for us
                frame = self.frames.receive_newest(0)
                wanted = self._sent >= self._image[0] or now >= next_image + 1.0  # taken, or lost to a page that closed
                if frame is not None and pending is None and now >= next_image and wanted:
                    pixels = self._pixels(frame)
                    if pixels is not None:
                        next_image = max(next_image + period, now - period)  # on the rate's own grid
                        pending = ((frame.epoch, frame.frame), pixels, frame.header.get("bits", 8), now + POSE_WAIT_S)
            if pending is not None:
                pose = poses.get(pending[0])
                if pose is None and now >= pending[3]:  # not tracked (skipped): the newest pose before it
                    epoch, index = pending[0]
                    pose = next((p for (e, f), p in reversed(poses.items()) if e == epoch and f < index), None)
                    pose = pose if pose is not None else {"found": False}
                if pose is not None:
                    self._new_image(pending[1], pose, pending[2])
                    pending = None
            # a pass every 20 ms while a page is open (frames, images), else every 50 ms (the state)
            self.stop.wait(0.02 if self.viewers > 0 or pending is not None else 0.05)

    def _pixels(self, msg):
        """A copy of a ``frame`` message's pixels: inline, or out of the capture's frame ring (rig's
        generation-checked reader); None when the slot was rewritten first or the ring is not there."""
        if msg.pixels is not None:
            return np.array(msg.pixels)
        if "slot" not in msg.header:
            return None
        if self._ring is None:
            from rig import ring

            self._ring = ring.RingReader(ring.ring_name(self.config.rig.resolved_runtime_dir()))
        return self._ring.read(msg.header)

    def _new_image(self, pixels, pose, bits) -> None:
        """Make the newest image: the frame downscaled to grey JPEG, and the pose and zones over it."""
        t0 = time.perf_counter()
        with self._lock:
            zones = zones_px(self.state.trial)
        grey, scale = draw.camera_image(pixels, self.settings.width_px, bits)
        jpeg = draw.encode_jpeg(grey, self.settings.jpeg_quality)
        shapes = draw.overlay(pose, zones, scale, self._fractions)
        self.image_ms.add(time.monotonic(), (time.perf_counter() - t0) * 1e3)
        self._image = (self._image[0] + 1, jpeg, shapes)

    # -- life ----------------------------------------------------------------------------------

    def url(self) -> str:
        return tokens.page_url(self.settings.host, self.settings.port, self.token)

    def run(self, port: int | None = None, on_ready=None) -> None:
        """Serve until :attr:`stop` is set; raises ConfigError (a one-line reason) when the port is busy.
        ``on_ready(url)`` is called once the port is bound."""
        from console import server

        port = self.settings.port if port is None else port
        if port != self.settings.port:
            self.settings = type(self.settings)(**{**self.settings.__dict__, "port": port})
        if self.settings.allow_remote and self.settings.host not in ("127.0.0.1", "::1", "localhost"):
            log.warning("the console is served on %s, reachable from other machines (allow_remote); anyone with the "
                        "token can control the rig", self.settings.host)
        self._thread.start()
        asyncio.run(self._serve(server.make_app(self, self.token), port, on_ready))

    async def _serve(self, app, port: int, on_ready=None) -> None:
        from aiohttp import web

        runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await runner.setup()
        site = web.TCPSite(runner, self.settings.host, port, reuse_address=True, shutdown_timeout=0.5)
        try:
            await site.start()
        except OSError as exc:
            await runner.cleanup()
            if exc.errno == errno.EADDRINUSE:
                raise ConfigError(f"[console] port {port} on {self.settings.host} is in use (another console? "
                                  f"set [console] port or pass --port)") from None
            raise ConfigError(f"[console] cannot serve on {self.settings.host}:{port} ({exc.strerror or exc})") from None
        sd_notify(f"READY=1\nMAINPID={os.getpid()}\nSTATUS=console on port {port}")
        log.info("serving the page on http://%s:%d/ (the URL with its token: vfish console prints it)", self.settings.host, port)
        if on_ready is not None:
            on_ready(self.url())
        try:
            while not self.stop.is_set():
                await asyncio.sleep(0.1)
        finally:
            sd_notify("STOPPING=1")
            await runner.shutdown()
            await runner.cleanup()

    def close(self) -> None:
        self.stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        for sub in (self.stats, self.frames, self.poses, self.stimuli, self.shown):
            sub.close()
        if self._ring is not None:
            self._ring.close()
        wire.close_context(self._context)


def check(config) -> None:
    """Raise ConfigError where the console cannot work with ``config`` (a state folder it cannot use)."""
    try:
        tokens.load_or_create(config.rig.resolved_state_dir())
    except tokens.TokenError as exc:
        raise ConfigError(f"[rig] state_dir: {exc}") from None


def main(argv=None, prog: str = "vfish node console") -> int:
    """Run the console: ``--config``, ``--port``; prints the page's URL with its token (``--print-url``)."""
    from rig.config import load_config
    from rig.errors import VfishError

    from rig.cli import examples

    parser = argparse.ArgumentParser(prog=prog, description="The operator's page in a browser: the live rig, its "
                                     "nodes, the trial and a few controls. Prints the page's URL with its token.")
    examples(parser, "vfish console --config /etc/vfish/rig.toml  the page of the rig that config runs",
             "vfish console --port 8041  on another port (default [console] port, 8040)",
             "vfish sim --console  the sim rig with its console")
    parser.add_argument("--config", help="the running rig's config TOML (default: every default)")
    parser.add_argument("--port", type=int, help="TCP port of the page (default: [console] port, 8040)")
    args = parser.parse_args(argv)
    if args.port is not None and not 1 <= args.port <= 65535:
        parser.error(f"--port: expected 1 to 65535, got {args.port}")
    setup_logging("console")
    try:
        config = load_config(args.config)
        node = ConsoleNode(config)
    except VfishError as exc:
        print(f"console: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG if isinstance(exc, ConfigError) else 1
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *a: node.stop.set())
        signal.signal(signal.SIGINT, lambda *a: node.stop.set())
    announce = (lambda url: print(f"console: {url}", flush=True)) if prog == "vfish console" else None
    try:
        node.run(args.port, on_ready=announce)
    except VfishError as exc:
        print(f"console: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG if isinstance(exc, ConfigError) else 1
    finally:
        node.close()
    return 0


def console_main(argv=None) -> int:
    """``vfish console``."""
    return main(argv, prog="vfish console")
