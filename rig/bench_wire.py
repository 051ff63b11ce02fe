"""``vfish bench wire``: our frame transport against bare pyzmq, measured in the same run.

Figures (ARCHITECTURE.md): ``ours`` and ``bare_pyzmq``, the one-way latency (ms) of a 1280x1024 uint8
frame, same transport and high-water marks. ``ours`` is the rig's path: on ``ipc`` from the capture
starting to write the frame into its slot of the frame ring (:mod:`rig.ring`) until the reader holds a
generation-checked copy of its pixels (the header over ZeroMQ, decoded and checked, one copy out of
the slot); on ``tcp`` the pixels travel inline, from just before the send to just after the decode.
``bare_pyzmq`` is a PUB/SUB multipart ``[small header, frame buffer]`` sent with ``copy=False`` and
received with ``copy=False``, nothing else. The two run in alternating blocks so that a noisy machine
affects both alike; the ratio ``ours/bare_pyzmq`` compares their medians. Frames whose slot was
rewritten before they were read are counted (``ours_dropped``), not timed. Through the ring, ``ours``
is split in two more figures: ``ours_header`` (until the reader has the decoded header) and
``ours_copy`` (from there until it holds the checked copy).

A third phase slows the subscriber on purpose (it sleeps after every frame) while the publisher
runs at full rate: its memory must stay bounded and ``received + skipped`` must equal what was sent.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import struct
import tempfile
import time
import uuid

import numpy as np

from rig.benchreport import BenchReport
from rig.cli import frame_size, positive

_BARE_HEADER = struct.Struct("<qq")
WARM_UP_FRAMES = 40  # untimed frames before the measured ones: more than the ring's slots (rig.ring.slots_for)


def paced(n: int, rate_hz: float):
    """Yield 0, 1, ... n - 1, each at its slot of a fixed-rate schedule started now (a late one is not
    made up for by the next: the slots stay where they were); ``rate_hz`` 0 yields them at once."""
    period = 1.0 / rate_hz if rate_hz > 0 else 0.0
    next_t = time.monotonic()
    for i in range(n):
        if period:
            wait = next_t - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            next_t += period
        yield i


def _sender(mode: str, endpoint: str, shape, n: int, rate_hz: float, hwm: int, started, done, ring_name=None):
    import zmq

    from rig import ring, wire

    pixels = np.random.default_rng(0).integers(0, 255, size=shape, dtype=np.uint8)
    frames = None
    if mode == "ours":
        pub = wire.Publisher(endpoint, hwm=hwm)
        fields = {"shape": list(shape), "dtype": "uint8", "trigger": -1, "source": "bench"}
        if wire.pixels_inline(endpoint):
            def send(i, t_ns):
                pub.publish("frame", fields, frame=i, t={"captured": t_ns}, pixels=pixels)
        else:
            frames = ring.FrameRing(ring_name, ring.slots_for(hwm), shape, np.uint8, epoch=1)

            def send(i, t_ns):  # as capture does: the message announced, then the pixels copied in
                frames.write(pixels, announce=lambda slot, gen: pub.publish(
                    "frame", {**fields, "slot": slot, "gen": gen}, frame=i, t={"captured": t_ns}, epoch=1))
    else:
        ctx = zmq.Context.instance()
        pub = ctx.socket(zmq.PUB)
        pub.setsockopt(zmq.SNDHWM, hwm)
        pub.setsockopt(zmq.LINGER, 0)
        pub.bind(endpoint)

        def send(i, t_ns):
            try:
                pub.send_multipart([_BARE_HEADER.pack(i, t_ns), pixels], flags=zmq.NOBLOCK, copy=False)
            except zmq.Again:
                pass

    # warm up until the receiver has seen a frame (PUB/SUB slow joiner), then a ring's worth more at the
    # measured rate (untimed, read like the rest): both sides' buffers and the ring's pages are touched
    # before the first timed frame
    while not started.is_set():
        send(-1, time.monotonic_ns())
        started.wait(0.01)
    for _ in paced(WARM_UP_FRAMES, rate_hz):
        send(-1, time.monotonic_ns())
    for i in paced(n, rate_hz):
        send(i, time.monotonic_ns())
    done.wait(30)
    pub.close()
    if frames is not None:
        frames.close()


def _receive(mode: str, endpoint: str, n: int, hwm: int, started, slow_s: float = 0.0, timeout_s: float = 30.0, ring_name=None):
    """Receive ``n`` measured frames; returns (latencies ms, received, skipped, last frame, max RSS MB
    growth, frames dropped from the ring, the ring's share: [header ms, copy ms] per frame)."""
    import zmq

    from rig import ring, wire

    reader = ring.RingReader(ring_name) if ring_name else None
    dropped = 0
    if mode == "ours":
        sub = wire.NewestSubscriber([endpoint], ["frame"], hwm=hwm)
    else:
        ctx = zmq.Context.instance()
        sub = ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.RCVHWM, hwm)
        sub.setsockopt(zmq.LINGER, 0)
        sub.connect(endpoint)
        sub.setsockopt(zmq.SUBSCRIBE, b"")
    latencies, received, last_seq = [], 0, -1
    parts_ms = []  # ours through the ring: the header's way over ZeroMQ (decoded), then the copy out of the slot
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    deadline = time.monotonic() + timeout_s
    first_measured = None
    last_rx = None
    while time.monotonic() < deadline:
        if last_rx is not None and time.monotonic() - last_rx > 1.0:
            break  # the sender is done; what did not come was dropped at a high-water mark
        if mode == "ours":
            msg = sub.receive_newest(timeout_ms=100)
            if msg is None:
                continue
            t_header = time.monotonic_ns()
            if msg.pixels is None:  # warm-up frames (-1) are read too, untimed
                if reader.read(msg.header) is None:
                    dropped += msg.frame >= 0
                    started.set()
                    last_rx = time.monotonic()
                    continue
            t_rx = time.monotonic_ns()
            i, t_tx = msg.frame, msg.t["captured"]
        else:
            if not sub.poll(100):
                continue
            parts = sub.recv_multipart(copy=False)
            t_rx = time.monotonic_ns()
            i, t_tx = _BARE_HEADER.unpack(parts[0].bytes)
        started.set()
        last_rx = time.monotonic()
        if i < 0:
            continue
        if first_measured is None:
            first_measured = i
        received += 1
        last_seq = i
        latencies.append((t_rx - t_tx) / 1e6)
        if mode == "ours" and msg.pixels is None:
            parts_ms.append(((t_header - t_tx) / 1e6, (t_rx - t_header) / 1e6))
        if slow_s:
            time.sleep(slow_s)
        if i == n - 1:
            break
    skipped = None
    if mode == "ours":
        counter = sub.counters.get("frame")
        # exact accounting over every frame message the subscriber saw (warm-up included):
        # received + skipped must equal last_seq - first_seq + 1
        if counter:
            skipped = {"received": counter.received, "skipped": counter.skipped, "first_seq": counter.first_seq,
                       "last_seq": counter.last_seq}
        sub.close()
    else:
        sub.close(0)
    if reader is not None:
        reader.close()
    rss_growth_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024.0
    return latencies, received, skipped, last_seq, rss_growth_mb, dropped, parts_ms


def run_block(mode: str, n: int, rate_hz: float, hwm: int, shape, transport: str, slow_s: float = 0.0):
    ctx = mp.get_context("spawn")
    started, done = ctx.Event(), ctx.Event()
    if transport == "ipc":
        endpoint = f"ipc://{tempfile.mkdtemp(prefix='vfish-bench-')}/{mode}.sock"
    else:
        import socket

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            endpoint = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    ring_name = f"vfish-bench-{uuid.uuid4().hex[:12]}" if mode == "ours" and transport == "ipc" else None
    proc = ctx.Process(target=_sender, args=(mode, endpoint, shape, n, rate_hz, hwm, started, done, ring_name), daemon=True)
    proc.start()
    try:
        result = _receive(mode, endpoint, n, hwm, started, slow_s=slow_s, ring_name=ring_name)
    finally:
        done.set()
        proc.join(10)
        if proc.is_alive():
            proc.kill()
        if ring_name:
            from rig import ring

            ring.unlink(ring_name)  # gone already when the sender closed it
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish bench wire", description="One-way latency of a camera frame: our wire against bare pyzmq, same run.")
    parser.add_argument("--frames", type=positive(int), default=1500, help="measured frames per transport (default 1500)")
    parser.add_argument("--blocks", type=positive(int), default=6, help="alternating blocks per transport (default 6)")
    parser.add_argument("--rate", type=positive(float, zero=True), default=200.0, help="send rate (Hz, default 200; 0: as fast as possible)")
    parser.add_argument("--size", type=frame_size, default=(1280, 1024), help="frame size WxH (default 1280x1024)")
    parser.add_argument("--hwm", type=positive(int), default=4, help="high-water mark on both sides (default 4, the rig's)")
    parser.add_argument("--transport", choices=["ipc", "tcp"], default="ipc", help="transport (default ipc, the rig's)")
    parser.add_argument("--slow-frames", type=positive(int, zero=True), default=400, help="frames sent in the slowed-subscriber phase (0: skip it)")
    parser.add_argument("-o", "--output", help="write the JSON report here")
    args = parser.parse_args(argv)
    w, h = args.size
    shape = (h, w)
    per_block = max(1, args.frames // args.blocks)
    report = BenchReport("wire", {"size": f"{w}x{h}", "frames": per_block * args.blocks, "blocks": args.blocks,
                                  "rate_hz": args.rate, "hwm": args.hwm, "transport": args.transport})
    samples = {"ours": [], "bare_pyzmq": []}
    ring_parts = []
    lost = {"ours": 0, "bare_pyzmq": 0}
    ring_dropped = 0
    for b in range(args.blocks):
        order = ("ours", "bare") if b % 2 == 0 else ("bare", "ours")
        for mode in order:
            lat, received, _, _, _, dropped, parts = run_block(mode, per_block, args.rate, args.hwm, shape, args.transport)
            key = "ours" if mode == "ours" else "bare_pyzmq"
            samples[key] += lat
            ring_parts += parts
            lost[key] += per_block - received
            ring_dropped += dropped
        print(f"block {b + 1}/{args.blocks}: ours p50 {np.median(samples['ours']):.3f} ms, bare p50 {np.median(samples['bare_pyzmq']):.3f} ms", flush=True)
    report.add_figure("ours", samples["ours"])
    report.add_figure("bare_pyzmq", samples["bare_pyzmq"])
    if ring_parts:  # where ours spends its time: the header over ZeroMQ, then the copy out of the slot
        report.add_figure("ours_header", [h for h, _ in ring_parts])
        report.add_figure("ours_copy", [c for _, c in ring_parts])
    report.add_ratio("ours", "bare_pyzmq", "p50")
    report.ratios["ours/bare_pyzmq p99"] = (report.figures["ours"]["p99"] / report.figures["bare_pyzmq"]["p99"]) if samples["bare_pyzmq"] else None
    report.counts.update({"ours_not_received": lost["ours"], "bare_not_received": lost["bare_pyzmq"], "ours_dropped": ring_dropped})
    if args.slow_frames:
        slow_s = 0.02
        lat, received, skipped, last_seq, rss, dropped, _ = run_block("ours", args.slow_frames, args.rate, args.hwm, shape, args.transport,
                                                                    slow_s=slow_s)
        acc = skipped or {"received": 0, "skipped": 0, "first_seq": 0, "last_seq": -1}
        report.counts.update({
            "slow_sent": args.slow_frames,
            "slow_processed": acc["received"],
            "slow_skipped_counted": acc["skipped"],
            "slow_span_of_seq": acc["last_seq"] - acc["first_seq"] + 1,
            "slow_accounting_exact": acc["received"] + acc["skipped"] == acc["last_seq"] - acc["first_seq"] + 1,
            "slow_last_frame": last_seq,
            "slow_rss_growth_mb": round(rss, 1),
            "slow_dropped": dropped,
        })
        report.params["slow_subscriber_sleep_ms"] = slow_s * 1000
    report.emit(args.output)
    return 0
