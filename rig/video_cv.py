"""OpenCV's half of :mod:`rig.video`: images, multi-page TIFF, and videos PyAV cannot open.

A part yields ``(pixels | None, error, stamp, roi, file)`` per frame (see :class:`rig.video.VideoReader`).
"""

from __future__ import annotations

import os

import numpy as np

from rig.video import VideoError, to_grey


class Images:
    def __init__(self, files: list[str]):
        self.files = files
        self.count = len(files)
        self.fps = 0.0

    def frames(self, threads):
        import cv2

        for f in self.files:
            try:
                img = cv2.imread(f, cv2.IMREAD_UNCHANGED)
                why = "cannot decode"
            except cv2.error as exc:
                img, why = None, str(exc).strip().splitlines()[-1]
            if img is None:
                yield None, f"{os.path.basename(f)}: {why}", None, None, f
            else:
                yield to_grey(img), "", None, None, f

    def pick(self, picks, threads):
        import cv2

        for i in picks:
            img = cv2.imread(self.files[i], cv2.IMREAD_UNCHANGED)
            if img is not None:
                yield to_grey(img)


class Tiff:
    def __init__(self, path: str):
        import cv2

        self.path = path
        try:
            self.count = int(cv2.imcount(path, cv2.IMREAD_UNCHANGED))
        except cv2.error:
            self.count = 0
        if self.count <= 0:
            raise VideoError(f"{path}: not a readable TIFF")
        self.fps = 0.0

    def _page(self, i):
        import cv2

        try:
            ok, pages = cv2.imreadmulti(self.path, start=int(i), count=1, flags=cv2.IMREAD_UNCHANGED)
        except cv2.error as exc:
            return None, str(exc).strip().splitlines()[-1]
        if not ok or not pages:
            return None, f"{os.path.basename(self.path)}: page {i}: cannot decode"
        return to_grey(pages[0]), ""

    def frames(self, threads):
        for i in range(self.count):
            px, why = self._page(i)
            yield px, why, None, None, self.path

    def pick(self, picks, threads):
        for i in picks:
            px, _ = self._page(i)
            if px is not None:
                yield px


class CvVideo:
    """A video (or printf pattern) through OpenCV, for what PyAV cannot open."""

    def __init__(self, path: str):
        import cv2

        self.path = path
        cap = cv2.VideoCapture(path)
        if not cap.isOpened():
            raise VideoError(f"{path}: neither PyAV nor OpenCV can open it as a video")
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if np.isfinite(fps) and 0 < fps < 1e6 else 0.0
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        self.count = int(count) if np.isfinite(count) and count > 0 else 0
        cap.release()

    def frames(self, threads):
        import cv2

        cap = cv2.VideoCapture(self.path)
        n = failures = 0
        try:
            while True:
                ok, img = cap.read()
                if ok and img is not None:
                    failures = 0
                    n += 1
                    yield to_grey(img), "", None, None, self.path
                    continue
                if not self.count or n >= self.count:
                    return
                failures += 1
                n += 1
                yield None, "cannot decode", None, None, self.path
                if failures >= 25:
                    break
        finally:
            cap.release()
        for _ in range(n, self.count):
            yield None, "missing (file ends early)", None, None, self.path

    def pick(self, picks, threads):
        import cv2

        cap = cv2.VideoCapture(self.path)
        try:
            for i in picks:
                if not cap.set(cv2.CAP_PROP_POS_FRAMES, float(i)):
                    break
                ok, img = cap.read()
                if ok and img is not None:
                    yield to_grey(img)
        finally:
            cap.release()
