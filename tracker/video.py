"""Reading videos and image sequences for ``vfish track``, and drawing the overlay preview.

Any OpenCV-readable video (``cv2.VideoCapture``, FFmpeg backend) or image sequence (a folder of images,
a glob pattern such as ``frames/*.png``, or a printf pattern such as ``img_%04d.png``) is read as grey
frames: colour or grey-stored-as-BGR frames give their first channel; uint16 images stay uint16. A frame
that fails to decode is reported by index and reading goes on, so a corrupt or truncated file yields
what it can.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rig.errors import VfishError

IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg", ".pgm", ".ppm", ".webp")


class VideoError(VfishError):
    """A video or image sequence cannot be opened or holds no readable frame."""


def to_grey(image):
    """A decoded image as one grey channel: (h, w) as is, (h, w, c) its first channel (uint8 or uint16).

    Parameters
    ----------
    image : ndarray (h, w) or (h, w, c)

    Returns
    -------
    ndarray (h, w), C-contiguous
    """
    a = np.asarray(image)
    if a.ndim == 2:
        return np.ascontiguousarray(a)
    if a.ndim == 3 and a.shape[2] >= 1:
        return np.ascontiguousarray(a[:, :, 0])
    raise ValueError(f"image must have shape (h, w) or (h, w, c), got {a.shape}")


@dataclass
class FrameRead:
    """One frame of a source: ``pixels`` (grey) or None with ``error`` when it failed to decode."""

    index: int
    pixels: np.ndarray | None
    error: str = ""


class FrameReader:
    """Grey frames of a video file or an image sequence, in order, failures included.

    Parameters
    ----------
    path : str or Path
        Video file, folder of images, glob pattern or printf pattern.
    max_failures : int
        Consecutive unreadable frames of a video after which it is taken as ended (truncated).

    Attributes
    ----------
    fps : float
        Nominal rate from the container (0 when unknown, e.g. image sequences).
    count : int
        Frames the container announces (0 when unknown).
    kind : str
        ``video`` or ``images``.
    """

    def __init__(self, path, max_failures=25):
        self.path = str(path)
        self.max_failures = int(max_failures)
        self._files = None
        self._cap = None
        p = Path(self.path)
        if p.is_dir():
            files = sorted(str(f) for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
            if not files:
                raise VideoError(f"{self.path}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            self._files = files
        elif any(ch in self.path for ch in "*?[") and "%" not in self.path:
            files = sorted(glob.glob(self.path))
            if not files:
                raise VideoError(f"{self.path}: no file matches the pattern")
            self._files = files
        elif "%" not in self.path and not p.exists():
            raise VideoError(f"{self.path}: no such file")
        if self._files is not None:
            self.kind, self.fps, self.count = "images", 0.0, len(self._files)
        else:
            cap = cv2.VideoCapture(self.path)
            if not cap.isOpened():
                raise VideoError(f"{self.path}: OpenCV cannot open it as a video or image sequence")
            self._cap = cap
            self.kind = "video"
            fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
            self.fps = fps if np.isfinite(fps) and 0 < fps < 1e6 else 0.0
            count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
            self.count = int(count) if np.isfinite(count) and count > 0 else 0

    def close(self):
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def sample(self, n):
        """Up to ``n`` grey frames spread evenly over the source (for learning the background).

        Videos are sampled by seeking; where seeking fails, fewer (or no) frames come back.
        """
        if self._files is not None:
            pick = np.unique(np.linspace(0, len(self._files) - 1, min(int(n), len(self._files))).astype(int))
            out = []
            for i in pick:
                img = cv2.imread(self._files[i], cv2.IMREAD_UNCHANGED)
                if img is not None:
                    out.append(to_grey(img))
            return out
        if self.count <= 0:
            return []
        cap = cv2.VideoCapture(self.path)
        out = []
        try:
            for i in np.unique(np.linspace(0, self.count - 1, min(int(n), self.count)).astype(int)):
                if not cap.set(cv2.CAP_PROP_POS_FRAMES, float(i)):
                    break
                ok, img = cap.read()
                if ok and img is not None:
                    out.append(to_grey(img))
        finally:
            cap.release()
        return out

    def __iter__(self):
        """Yield :class:`FrameRead` for every frame index, failures included."""
        if self._files is not None:
            for i, f in enumerate(self._files):
                try:
                    img = cv2.imread(f, cv2.IMREAD_UNCHANGED)
                except cv2.error as exc:
                    img, why = None, str(exc).strip().splitlines()[-1]
                else:
                    why = "cannot decode"
                if img is None:
                    yield FrameRead(i, None, f"{os.path.basename(f)}: {why}")
                else:
                    yield FrameRead(i, to_grey(img))
            return
        cap = self._cap
        index = 0
        failures = 0
        while True:
            ok, img = cap.read()
            if ok and img is not None:
                failures = 0
                yield FrameRead(index, to_grey(img))
                index += 1
                continue
            if not self.count or index >= self.count:
                return
            # a frame before the announced end failed: report it and try the next one
            failures += 1
            yield FrameRead(index, None, "cannot decode")
            index += 1
            if failures >= self.max_failures:
                for j in range(index, self.count):
                    yield FrameRead(j, None, "missing (file ends early)")
                return


def ranges(indices):
    """Compress sorted frame indices into "a-b" ranges: [1, 2, 3, 7] -> "1-3, 7"."""
    idx = sorted(int(i) for i in indices)
    if not idx:
        return ""
    parts = []
    start = prev = idx[0]
    for i in idx[1:]:
        if i == prev + 1:
            prev = i
            continue
        parts.append(f"{start}-{prev}" if prev > start else f"{start}")
        start = prev = i
    parts.append(f"{start}-{prev}" if prev > start else f"{start}")
    return ", ".join(parts)


def draw_overlay(frame, pose, contour=None, joints=None):
    """A BGR preview of one frame: contour (green), middle curve (red), joints (yellow), head (blue).

    Parameters
    ----------
    frame : ndarray (h, w) uint8 or uint16
    pose : rig.poses.Pose
    contour : ndarray (P, 2), optional
        Blob contour (x, y).
    joints : ndarray (N + 1, 2), optional

    Returns
    -------
    ndarray (h, w, 3) uint8
    """
    f = frame if frame.dtype == np.uint8 else cv2.convertScaleAbs(frame, alpha=255.0 / max(1, int(frame.max())))
    out = cv2.cvtColor(f, cv2.COLOR_GRAY2BGR)
    if contour is not None and len(contour) > 2:
        cv2.polylines(out, [np.round(contour).astype(np.int32).reshape(-1, 1, 2)], True, (0, 200, 0), 1, cv2.LINE_AA)
    if pose.found:
        mid = np.round(np.asarray(pose.midline) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [mid], False, (0, 0, 255), 1, cv2.LINE_AA, 4)
        if joints is not None:
            for q in np.round(np.asarray(joints) * 16).astype(np.int32):
                cv2.circle(out, (int(q[0]), int(q[1])), 2 * 16, (0, 220, 220), -1, cv2.LINE_AA, 4)
        h = np.round(np.asarray(pose.head) * 16).astype(np.int32)
        cv2.circle(out, (int(h[0]), int(h[1])), 4 * 16, (255, 0, 0), 1, cv2.LINE_AA, 4)
    else:
        cv2.putText(out, "lost", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1, cv2.LINE_AA)
    return out
