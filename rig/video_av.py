"""PyAV's half of :mod:`rig.video`: videos and Matroska recordings through FFmpeg.

A part yields ``(pixels | None, error, stamp, roi, file)`` per frame (see :class:`rig.video.VideoReader`).
"""

from __future__ import annotations

import logging
import os

import numpy as np

from rig.video import VideoError, to_grey

log = logging.getLogger("rig.video")


def av_grey(frame) -> np.ndarray:
    """A PyAV video frame as grey pixels: grey formats as stored (10-16 bit as uint16), RGB formats
    through :func:`to_grey`, YUV and others their luma, converted to full-range grey by FFmpeg."""
    name = frame.format.name
    if name.startswith("gray") and not name.startswith("gray9") and "f32" not in name:
        return np.ascontiguousarray(frame.to_ndarray())
    if any(k in name for k in ("rgb", "bgr", "gbr", "argb", "abgr")):
        return to_grey(frame.to_ndarray(format="bgr24"))
    return np.ascontiguousarray(frame.reformat(format="gray").to_ndarray())


def ffmpeg_quiet() -> None:
    import av.logging

    try:
        level = int(os.environ.get("OPENCV_FFMPEG_LOGLEVEL", "8"))
    except ValueError:
        level = 8
    av.logging.set_level(av.logging.WARNING if level >= 24 else None)


class AvVideo:
    """A video through PyAV; with ``rows``, a recording segment (packet k is the frame of row k)."""

    def __init__(self, path: str, rows=None):
        import av

        ffmpeg_quiet()
        self.path, self.rows = path, rows
        try:
            with av.open(path) as c:
                streams = list(c.streams.video)
                if not streams:
                    raise VideoError(f"{path}: holds no video stream")
                s = streams[0]
                rate = s.average_rate or s.guessed_rate or 0
                self.fps = float(rate) if rate and 0 < float(rate) < 1e6 else 0.0
                self.n_streams = len(streams)
                count = int(s.frames or 0)
                if not count and self.fps:
                    if s.duration is not None and s.time_base:
                        count = round(float(s.duration * s.time_base) * self.fps)
                    elif c.duration:
                        count = round(c.duration / 1e6 * self.fps)
        except av.FFmpegError as exc:
            raise VideoError(f"{path}: not a readable video ({exc.strerror or type(exc).__name__})") from None
        self.count = len(rows) if rows is not None else count

    def _open(self, threads):
        import av

        c = av.open(self.path)
        streams = list(c.streams.video)
        for s in streams:
            if s.codec_context is None:  # a damaged header names a codec FFmpeg cannot open
                c.close()
                raise VideoError(f"{self.path}: a video stream with no decoder (damaged header?)")
            s.thread_type = "SLICE" if self.rows is not None else "AUTO"
            s.codec_context.thread_count = int(threads)
        return c, streams

    def frames(self, threads):
        if self.rows is not None:
            yield from self._recorded(threads)
            return
        import av

        c, streams = self._open(threads)
        n = 0
        try:
            packets = c.demux(streams[0])
            while True:
                try:
                    packet = next(packets)
                except StopIteration:
                    break
                except av.FFmpegError:
                    break  # the container is broken from here on: what follows is missing
                try:
                    decoded = packet.decode()
                except av.FFmpegError as exc:
                    if packet.size:
                        n += 1
                        yield None, f"cannot decode ({type(exc).__name__})", None, None, self.path
                    continue
                for frame in decoded:
                    n += 1
                    yield av_grey(frame), "", None, None, self.path
        finally:
            c.close()
        for _ in range(n, self.count):
            yield None, "missing (file ends early)", None, None, self.path

    def _recorded(self, threads):
        import av

        rows = self.rows
        c, streams = self._open(threads)
        key = None
        k = 0
        stopped_early = True  # the consumer stopped reading: no warning about the end
        try:
            packets = c.demux(*streams)
            while True:
                try:
                    packet = next(packets)
                except (StopIteration, av.FFmpegError):
                    break
                if not packet.size:
                    continue
                if k >= len(rows):  # a video longer than its CSV: whole frames go on without a row
                    if packet.stream.index != streams[0].index:
                        break
                    try:
                        decoded = packet.decode()
                    except av.FFmpegError:
                        decoded = []
                    k += 1
                    for frame in decoded:
                        yield av_grey(frame), "", None, None, self.path
                    continue
                row = rows[k]
                stamp = tuple(int(v) for v in row[:5])
                crop = packet.stream.index != streams[0].index
                if crop != (row[5] >= 0):
                    raise VideoError(f"{self.path}: frame {k} is stored {'cropped' if crop else 'whole'} but its CSV row "
                                     f"(camera frame {stamp[1]}) says {'whole' if crop else 'cropped'}")
                k += 1
                try:
                    decoded = packet.decode()
                except av.FFmpegError as exc:
                    yield None, f"cannot decode ({type(exc).__name__})", stamp, None, self.path
                    continue
                if not decoded:
                    yield None, "no picture in its packet", stamp, None, self.path
                    continue
                px = av_grey(decoded[0])
                if not crop:
                    key = px
                    yield px, "", stamp, None, self.path
                    continue
                if key is None:
                    yield None, "a crop before any keyframe", stamp, None, self.path
                    continue
                x, y = int(row[5]), int(row[6])
                h, w = px.shape
                out = key.copy()
                out[y:y + h, x:x + w] = px
                yield out, "", stamp, (x, y, w, h), self.path
            stopped_early = False
        finally:
            c.close()
        if k < len(rows) and not stopped_early:
            log.warning("%s: its CSV lists %d frames more than the video holds (a capture that stopped before "
                        "they were written): the segment ends at camera frame %s", self.path, len(rows) - k,
                        int(rows[k - 1, 1]) if k else "none")

    def pick(self, picks, threads):
        """Whole frames at the picked positions (a ``roi`` frame: its keyframe with its crop pasted)."""
        import av

        picks = sorted({int(i) for i in picks})
        if not picks:
            return
        if self.rows is not None:
            c, streams = self._open(threads)
            want = set(picks)
            key_packet = key = None
            try:
                k = 0
                for packet in c.demux(*streams):
                    if not packet.size:
                        continue
                    whole = packet.stream.index == streams[0].index
                    if whole:
                        key_packet, key = packet, None
                    if k in want and key_packet is not None:
                        try:
                            if key is None:
                                key = av_grey(key_packet.decode()[0])
                            if whole:
                                yield key
                            else:
                                crop = av_grey(packet.decode()[0])
                                x, y = int(self.rows[k, 5]), int(self.rows[k, 6])
                                out = key.copy()
                                out[y:y + crop.shape[0], x:x + crop.shape[1]] = crop
                                yield out
                        except (av.FFmpegError, IndexError):
                            pass
                    k += 1
                    if k > picks[-1]:
                        break
            except av.FFmpegError:
                pass
            finally:
                c.close()
            return
        c, streams = self._open(threads)
        s = streams[0]
        try:
            base = s.start_time or 0
            for i in picks:
                target = base + round(i / self.fps / s.time_base) if self.fps and s.time_base else None
                try:
                    if target is not None:
                        c.seek(target, stream=s, backward=True, any_frame=False)
                    got = None
                    for frame in c.decode(s):
                        if target is None or frame.pts is None or frame.pts >= target - 0.5 / self.fps / s.time_base:
                            got = frame
                            break
                except av.FFmpegError:
                    break
                if got is None:
                    break
                yield av_grey(got)
        finally:
            c.close()
