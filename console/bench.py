"""``vfish bench latency --console``: what the open page costs the loop; and the page kept open through
``vfish bench soak --console`` (:class:`PageShots`, screenshots every few minutes).

:class:`PageBlocks` is a thread beside the bench's rig (which runs with the console): once the page
answers, it opens it in a headless chromium (:mod:`console.browser`) and alternates blocks of
``block_s`` seconds with the page open and with it closed (``about:blank``: the WebSocket is gone),
within the one run. It records every ``shown`` of every display and, per block, the console process's
CPU time. :meth:`PageBlocks.add_figures` then gives the report

- figures ``end_to_end_console`` and ``end_to_end_plain``: exposure -> ``t.shown`` of the first ``shown``
  of each camera frame (key (epoch, frame)), split by the block its exposure fell in;
- ratios ``end_to_end_console/plain p50`` and ``end_to_end_console/plain p99`` (the two figures' p50
  over p50, p99 over p99);
- counts ``console_cpu_percent`` (the console's CPU over the open blocks, % of one core),
  ``console_cpu_percent_closed``, ``console_images`` (what the page received) and the blocks.

The first ``warmup_s`` after the page first answers are left out (the rig's start).
"""

from __future__ import annotations

import socket
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np

from console import token as tokens
from rig import wire
from rig.procstat import cpu_seconds


def bench_config(config):
    """The bench rig's config with the console on: on a free port of loopback, so that it does not meet
    a console the user runs."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return config.replace("console", enabled=True, host="127.0.0.1", port=port)


class PageBlocks(threading.Thread):
    """Opens and closes the console page in turn during a bench run; start it before the rig.

    Parameters
    ----------
    config : rig.config.Config
        The bench rig's config, with ``[console] enabled`` (:func:`bench_config`).
    block_s : float
        Length of each block, open or closed (s).
    warmup_s : float
        Left out at the start, after the page first answers (s).
    """

    def __init__(self, config, block_s: float = 5.0, warmup_s: float = 2.0):
        super().__init__(name="bench-console-page", daemon=True)
        self.config = config
        self.block_s = float(block_s)
        self.warmup_s = float(warmup_s)
        self.url = tokens.url_for(config)
        self.console_pid = None
        self.blocks: list[dict] = []  # {"open", "t0_ns", "t1_ns", "cpu_s"}
        self.first_shown: dict = {}  # (topic, epoch, frame) -> (exposure ns, end to end ms)
        self.images = 0
        self.error = None
        self._halt = threading.Event()
        rig = config.rig
        nodes = [f"display.{d}" for d in rig.displays]
        self._endpoints = sorted({rig.endpoint(n) for n in nodes})

    def on_tick(self, launcher) -> None:
        """For the launcher's ``on_tick``: learn the console process's pid."""
        proc = launcher.procs.get("console")
        if proc is not None and proc.pid:
            self.console_pid = proc.pid

    def _answers(self) -> bool:
        request = urllib.request.Request(self.url.split("?", 1)[0] + "api/state",
                                         headers={"Authorization": "Bearer " + self.url.rsplit("=", 1)[1]})
        try:
            with urllib.request.urlopen(request, timeout=1.0) as r:
                return r.status == 200
        except (urllib.error.URLError, OSError):
            return False

    def run(self) -> None:
        from console.browser import Browser

        sub = wire.Collector(self._endpoints, ["shown."], allow_remote=self.config.rig.allow_remote)
        browser = None
        try:
            while not self._halt.is_set() and not (self._answers() and self.console_pid):
                self._drain(sub)
                self._halt.wait(0.2)
            if self._halt.is_set():
                return
            browser = Browser()
            end_warmup = time.monotonic() + self.warmup_s
            while not self._halt.is_set() and time.monotonic() < end_warmup:
                self._drain(sub)
                self._halt.wait(0.05)
            self.first_shown.clear()  # the warm-up is left out
            is_open = False
            while not self._halt.is_set():
                is_open = not is_open
                browser.driver.get(self.url if is_open else "about:blank")
                block = {"open": is_open, "t0_ns": wire.now_ns(), "cpu0": cpu_seconds(self.console_pid)}
                until = time.monotonic() + self.block_s
                while not self._halt.is_set() and time.monotonic() < until:
                    self._drain(sub)
                    self._halt.wait(0.05)
                if is_open:
                    self.images += int(browser.driver.execute_script(
                        "return Number(document.getElementById('camera').dataset.images || 0)") or 0)
                block["t1_ns"] = wire.now_ns()
                cpu1 = cpu_seconds(self.console_pid)
                block["cpu_s"] = None if cpu1 is None or block["cpu0"] is None else cpu1 - block.pop("cpu0")
                block.pop("cpu0", None)
                if not self._halt.is_set():  # a block cut short by the end of the run is not counted
                    self.blocks.append(block)
        except Exception as exc:  # a browser that cannot start: the report says so, the run goes on
            if not self._halt.is_set() and self._answers():  # (the rig stopping under an open page is no error)
                self.error = f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
        finally:
            sub.close()
            if browser is not None:
                browser.close()

    def _drain(self, sub) -> None:
        for m in sub.receive_waiting(0):
            t = m.header["t"]
            key = (m.topic, m.header.get("epoch", 0), m.header["frame"])
            if "exposure" in t and "shown" in t and key not in self.first_shown:
                self.first_shown[key] = (t["exposure"], (t["shown"] - t["exposure"]) / 1e6)

    def stop(self) -> None:
        self._halt.set()
        self.join(15.0)

    def split(self) -> tuple[np.ndarray, np.ndarray]:
        """End-to-end latencies (ms) of the frames exposed in open blocks, and in closed ones."""
        opened, closed = [], []
        spans = [(b["t0_ns"], b["t1_ns"], b["open"]) for b in self.blocks]
        for exposure, ms in self.first_shown.values():
            for t0, t1, is_open in spans:
                if t0 <= exposure < t1:
                    (opened if is_open else closed).append(ms)
                    break
        return np.asarray(opened, float), np.asarray(closed, float)

    def add_figures(self, report) -> None:
        """The console's figures, counts and ratios into a :class:`rig.benchreport.BenchReport`."""
        report.params["console"] = {"block_s": self.block_s, "warmup_s": self.warmup_s, "fps": self.config.console.fps,
                                    "width_px": self.config.console.width_px}
        if self.error:
            report.counts["console_error"] = self.error
        opened, closed = self.split()
        if opened.size:
            report.add_figure("end_to_end_console", opened)
        if closed.size:
            report.add_figure("end_to_end_plain", closed)
        for stat in ("p50", "p99"):
            value = report.add_ratio("end_to_end_console", "end_to_end_plain", stat)
            del report.ratios["end_to_end_console/end_to_end_plain"]
            report.ratios[f"end_to_end_console/plain {stat}"] = value

        def cpu(is_open):
            spent = [b["cpu_s"] for b in self.blocks if b["open"] == is_open and b["cpu_s"] is not None]
            wall = sum((b["t1_ns"] - b["t0_ns"]) / 1e9 for b in self.blocks if b["open"] == is_open and b["cpu_s"] is not None)
            return round(100.0 * sum(spent) / wall, 1) if wall > 0 else None

        report.counts["console_cpu_percent"] = cpu(True)
        report.counts["console_cpu_percent_closed"] = cpu(False)
        report.counts["console_blocks_open"] = sum(b["open"] for b in self.blocks)
        report.counts["console_blocks_closed"] = sum(not b["open"] for b in self.blocks)
        report.counts["console_images"] = self.images
        open_s = sum((b["t1_ns"] - b["t0_ns"]) / 1e9 for b in self.blocks if b["open"])
        report.counts["console_images_per_s"] = round(self.images / open_s, 2) if open_s else None


class PageShots(threading.Thread):
    """Keeps the console page open in a headless chromium through a long run (``vfish bench soak
    --console``) and saves a screenshot of it every ``every_s`` seconds, and once more when asked
    (:meth:`last_shot`). Start it before the rig; feed it the launcher's ticks (:meth:`on_tick`, which
    learns the console's pid).

    Each shot is ``console_MMmSSs.png`` (minutes and seconds since the page opened) in ``folder``
    (None: no files, the page is only kept open); :attr:`shots` lists them with the images the page had
    drawn by then and its link badge ("live" while its WebSocket is up).
    """

    def __init__(self, config, folder=None, every_s: float = 300.0, first_s: float = 20.0):
        super().__init__(name="bench-console-shots", daemon=True)
        self.config = config
        self.folder = None if folder is None else Path(folder)
        self.every_s = float(every_s)
        self.first_s = float(first_s)
        self.url = tokens.url_for(config)
        self.console_pid = None
        self.shots: list[dict] = []
        self.images = 0
        self.error = None
        self.opened_s = None  # monotonic time the page was opened
        self._halt = threading.Event()
        self._last = threading.Event()

    on_tick = PageBlocks.on_tick
    _answers = PageBlocks._answers

    def run(self) -> None:
        from console.browser import Browser

        browser = None
        try:
            while not self._halt.is_set() and not (self._answers() and self.console_pid):
                self._halt.wait(0.2)
            if self._halt.is_set():
                return
            browser = Browser()
            browser.driver.get(self.url)
            self.opened_s = time.monotonic()
            due = self.opened_s + self.first_s
            while not self._halt.is_set():
                if self._last.is_set():
                    self._shot(browser.driver)
                    break
                if time.monotonic() >= due:
                    self._shot(browser.driver)
                    due += self.every_s
                self._halt.wait(0.2)
        except Exception as exc:  # a browser that cannot start: the report says so, the run goes on
            if not self._halt.is_set():
                self.error = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        finally:
            if browser is not None:
                browser.close()

    def _shot(self, driver) -> None:
        elapsed = time.monotonic() - self.opened_s
        state = driver.execute_script("return [Number(document.getElementById('camera').dataset.images || 0), "
                                      "document.getElementById('link').textContent]")
        self.images = int(state[0] or 0)
        shot = {"t_s": round(elapsed, 1), "images": self.images, "link": state[1]}
        if self.folder is not None:
            self.folder.mkdir(parents=True, exist_ok=True)
            path = self.folder / f"console_{int(elapsed // 60):02d}m{int(elapsed % 60):02d}s.png"
            driver.save_screenshot(str(path))
            shot["file"] = str(path)
        self.shots.append(shot)

    def last_shot(self) -> None:
        """Ask for the last screenshot (before the rig stops); it is taken within a fraction of a second
        and the page closed. Returns at once: the launcher's loop that calls it must not wait."""
        self._last.set()

    def stop(self) -> None:
        self._halt.set()
        self.join(15.0)

    def summary(self) -> dict:
        """What the report keeps: the shots, the images the page drew, and any error."""
        live = [s for s in self.shots if s["link"] == "live"]
        return {"shots": self.shots, "images": self.images, "shots_live": len(live),
                "images_per_s": round(self.images / self.shots[-1]["t_s"], 2) if self.shots and self.shots[-1]["t_s"] > 0 else None,
                **({"error": self.error} if self.error else {})}
