"""Step 1a of the Virtual fish pipeline: the background model and the background difference.

The fish area is found by background subtraction. The model is learned from the video itself and then
kept up incrementally, one stripe of rows per frame, never by a per-frame median (ARCHITECTURE.md,
budgets). For a dark fish on a bright tank the model is the *brightest* value seen at each pixel: a fish
that rests in one place for most of a clip never becomes part of it, because it is darker than the tank
whenever it is there. To follow light that dims, each stripe visit lowers the model by 1/2**shift of its
excess over the frame, except in the box around the tracked fish. A bright fish on a dark tank is the
mirror image (darkest value, raised toward the frame).

All images are grey uint8 arrays of shape (h, w); boxes are (x0, y0, x1, y1) pixel bounds, x1/y1
exclusive, in image coordinates (x right, y down, (0, 0) the centre of the top-left pixel).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from tracker.segment import robust_level


def _check_grey(frame, name="frame"):
    if not isinstance(frame, np.ndarray) or frame.ndim != 2 or frame.dtype != np.uint8:
        got = getattr(frame, "shape", None), getattr(frame, "dtype", type(frame).__name__)
        raise ValueError(f"{name} must be a 2-D uint8 array, got shape/dtype {got}")
    return frame


def grey_closing(frame, size):
    """Grey closing (dilate, then erode) with a square kernel: dark structures thinner than ``size`` vanish.

    Used to bootstrap a background from a single frame that already shows a resting dark fish.

    Parameters
    ----------
    frame : ndarray (h, w) uint8
    size : int
        Kernel side (px), >= 1.

    Returns
    -------
    ndarray (h, w) uint8
    """
    _check_grey(frame)
    if int(size) < 1:
        raise ValueError(f"size must be >= 1, got {size}")
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (int(size), int(size)))
    return cv2.morphologyEx(frame, cv2.MORPH_CLOSE, kernel)


def learn_background(frames, polarity="dark"):
    """The background from frames sampled across a video: the brightest value per pixel (dark fish).

    Parameters
    ----------
    frames : sequence of ndarray (h, w) uint8
        At least one frame, all the same shape. Frames sampled across time: a fish that moves at some
        point in the clip is absent from the result.
    polarity : {"dark", "bright"}
        ``dark``: per-pixel maximum; ``bright``: per-pixel minimum.

    Returns
    -------
    ndarray (h, w) uint8
    """
    if polarity not in ("dark", "bright"):
        raise ValueError(f"polarity must be 'dark' or 'bright', got {polarity!r}")
    frames = list(frames)
    if not frames:
        raise ValueError("frames must hold at least one frame")
    out = _check_grey(frames[0], "frames[0]").copy()
    op = cv2.max if polarity == "dark" else cv2.min
    for i, f in enumerate(frames[1:], start=1):
        _check_grey(f, f"frames[{i}]")
        if f.shape != out.shape:
            raise ValueError(f"frames[{i}] has shape {f.shape}, frames[0] {out.shape}")
        out = op(out, f)
    return out


def difference(background, frame, box, polarity="dark"):
    """Saturated background difference in a box: how much darker (dark fish) the frame is than the model.

    Parameters
    ----------
    background, frame : ndarray (h, w) uint8
    box : tuple (x0, y0, x1, y1)
        Pixel bounds, x1/y1 exclusive.
    polarity : {"dark", "bright"}

    Returns
    -------
    ndarray (y1 - y0, x1 - x0) uint8
        0 where the frame is at or beyond the model's side, else the difference in grey levels.
    """
    x0, y0, x1, y1 = box
    b = background[y0:y1, x0:x1]
    f = frame[y0:y1, x0:x1]
    if not f.flags.c_contiguous:
        # a region of interest is a view of short rows far apart: OpenCV's arithmetic walks such views
        # row by row and waits on memory for each, numpy's copy streams them (fresh frame: a 98 x 240
        # region takes 50 us straight, 20 us copied first); same values
        b, f = b.copy(), f.copy()
    return cv2.subtract(b, f) if polarity == "dark" else cv2.subtract(f, b)


class RunningBackground:
    """The brightest-value background (dark fish), kept up one stripe of rows per frame.

    Parameters
    ----------
    polarity : {"dark", "bright"}
    stripe_rows : int
        Rows refreshed per frame; the whole model is visited every ceil(h / stripe_rows) frames.
    decay_shift : int
        Each visit lowers the model by ceil(excess / 2**decay_shift) toward the frame (dark fish), so
        it follows dimming light; 0 copies the frame (no memory).
    close_px : int
        When :meth:`update` sees the first frame with no learned model, the model starts as the frame's
        grey closing with this kernel (a resting fish thinner than it is removed); 0 uses the frame as is.
    """

    def __init__(self, polarity="dark", stripe_rows=16, decay_shift=3, close_px=31):
        if polarity not in ("dark", "bright"):
            raise ValueError(f"polarity must be 'dark' or 'bright', got {polarity!r}")
        if int(stripe_rows) < 1:
            raise ValueError(f"stripe_rows must be >= 1, got {stripe_rows}")
        if not 0 <= int(decay_shift) <= 8:
            raise ValueError(f"decay_shift must be in [0, 8], got {decay_shift}")
        if int(close_px) < 0:
            raise ValueError(f"close_px must be >= 0, got {close_px}")
        self.polarity = polarity
        self.stripe_rows = int(stripe_rows)
        self.decay_shift = int(decay_shift)
        self.close_px = int(close_px)
        self.model: np.ndarray | None = None
        self._row = 0
        # each visit's step toward the frame for every excess e (0-255): ceil(e / 2**decay_shift) as
        # ((e - 1) >> shift) + 1, saturating at 0 (it is 1 instead of 0 where e is 0, but there the frame
        # already wins the max (min) in update); one cv2.LUT call per stripe
        self._step = ((np.maximum(np.arange(256) - 1, 0) >> self.decay_shift) + 1).astype(np.uint8)

    def reset(self):
        """Forget the model (the next frame starts a new one)."""
        self.model = None
        self._row = 0

    def set(self, background, samples=None):
        """Use a learned background (e.g. :func:`learn_background`), shape (h, w) uint8. ``samples``, the
        frames it was learned from, are not needed here (:meth:`Mog2Background.set` learns the noise from
        them)."""
        self.model = _check_grey(background, "background").copy()
        self._row = 0

    def start(self, frame):
        """Start the model from one frame (its grey closing when ``close_px`` > 0)."""
        _check_grey(frame)
        if self.close_px > 0:
            if self.polarity == "dark":
                self.model = grey_closing(frame, self.close_px)
            else:
                kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (self.close_px, self.close_px))
                self.model = cv2.morphologyEx(frame, cv2.MORPH_OPEN, kernel)
        else:
            self.model = frame.copy()
        self._row = 0

    def update(self, frame, keep_box=None):
        """Refresh one stripe of rows from ``frame``, leaving ``keep_box`` (the fish) untouched.

        Parameters
        ----------
        frame : ndarray (h, w) uint8
        keep_box : tuple (x0, y0, x1, y1) or None
            Pixels not to update (the tracked fish and a margin).
        """
        if self.model is None or self.model.shape != frame.shape:
            self.start(frame)
            return
        h = frame.shape[0]
        r0 = self._row
        r1 = min(h, r0 + self.stripe_rows)
        self._row = 0 if r1 >= h else r1
        old = self.model[r0:r1]
        cur = frame[r0:r1]
        if self.polarity == "dark":
            new = cv2.max(cur, cv2.subtract(old, cv2.LUT(cv2.subtract(old, cur), self._step)))
        else:
            new = cv2.min(cur, cv2.add(old, cv2.LUT(cv2.subtract(cur, old), self._step)))
        if keep_box is not None:
            x0, y0, x1, y1 = keep_box
            ya, yb = max(y0, r0) - r0, min(y1, r1) - r0
            if yb > ya and x1 > x0:
                new[ya:yb, x0:x1] = old[ya:yb, x0:x1]
        self.model[r0:r1] = new

    def difference(self, frame, box):
        """Background difference in ``box`` (see :func:`difference`)."""
        return difference(self.model, frame, box, self.polarity)


def noise_sigma(frames):
    """The camera's noise (grey levels) from frames sampled across a video: a robust sigma of the
    differences of consecutive frames on every 4th row and column, over at most 5 pairs (the fish, far
    off in a few pixels, does not move it); 0.5 at the least, 0 for fewer than two frames.

    Parameters
    ----------
    frames : sequence of ndarray (h, w) uint8

    Returns
    -------
    float
    """
    frames = list(frames)
    if len(frames) < 2:
        return 0.0
    pairs = [(frames[i], frames[i + 1]) for i in range(min(5, len(frames) - 1))]
    d = np.concatenate([(b[::4, ::4].astype(np.int16) - a[::4, ::4]).ravel() for a, b in pairs])
    # a difference of two frames has sqrt(2) times the noise of one
    return max(0.5, robust_level(d)[1] / math.sqrt(2.0))


class Mog2Background:
    """OpenCV's MOG2 as an offline option: its foreground mask as the difference image.

    Slow (two MOG2 passes a frame, about 40 ms at 1280x1024), full frame only; ``difference`` returns
    255 on foreground and 0 elsewhere (shadows off), so any threshold in (0, 255) selects the foreground.

    Like the running model it learns nothing where the fish is: each frame is first classified
    (learning rate 0), then learned with the box around the tracked fish filled from the fish-free
    background, so a fish that rests or swims slowly does not fade into the model. It is primed from
    frames sampled across the video with the fish taken out, so it knows the camera's noise (primed from
    a noise-free image, MOG2 takes that noise for foreground in a third of the frame).

    Parameters
    ----------
    history, var_threshold : OpenCV's MOG2 parameters
    learning_rate : float
        MOG2's learning rate per frame while tracking.
    polarity : {"dark", "bright"}
        Which way the fish differs from the tank (only for taking it out of the priming frames).
    """

    def __init__(self, history=500, var_threshold=16.0, learning_rate=0.002, polarity="dark"):
        if polarity not in ("dark", "bright"):
            raise ValueError(f"polarity must be 'dark' or 'bright', got {polarity!r}")
        self._args = (int(history), float(var_threshold))
        self.learning_rate = float(learning_rate)
        self.polarity = polarity
        self.reset()

    def reset(self):
        self._mog = cv2.createBackgroundSubtractorMOG2(self._args[0], self._args[1], False)
        self._mask = None
        self._last = None
        self._still = None
        self.model = None

    def set(self, background, samples=None):
        """Prime the model.

        Parameters
        ----------
        background : ndarray (h, w) uint8
            The fish-free background (:func:`learn_background` of ``samples``).
        samples : sequence of ndarray (h, w) uint8, optional
            The frames it was learned from. Each is fed to MOG2 with the fish taken out: pixels more
            than 4 noise sigmas (:func:`noise_sigma`) darker than ``background`` (lighter, for a bright
            fish) are brought to that bound. Without samples, or with one, ``background`` itself.
        """
        bg = _check_grey(background, "background")
        samples = [_check_grey(f, f"samples[{i}]") for i, f in enumerate(samples or ())]
        sigma = noise_sigma(samples)
        if sigma > 0:
            bound = int(round(4.0 * sigma))
            if self.polarity == "dark":
                floor = cv2.subtract(bg, bound)
                primers = [cv2.max(f, floor) for f in samples]
            else:
                ceiling = cv2.add(bg, bound)
                primers = [cv2.min(f, ceiling) for f in samples]
        else:
            primers = [bg]
        # at least 20 passes (cycling through the primers), each weighted as a running mean
        for i in range(max(20, len(primers))):
            self._mog.apply(primers[i % len(primers)], learningRate=1.0 / (i + 1))
        self._still = self._mog.getBackgroundImage()
        self.model = bg

    def start(self, frame):
        self.update(frame)

    def _apply(self, frame):
        if self._last is not frame:
            # classify only: the frame is learned in update, without the fish
            self._mask = self._mog.apply(_check_grey(frame), learningRate=0.0 if self.model is not None else -1)
            self._last = frame
            self.model = frame

    def update(self, frame, keep_box=None):
        """Classify the frame (once, whichever of update/difference comes first), then learn it with
        ``keep_box`` (x0, y0, x1, y1; the tracked fish and a margin) filled from the fish-free background."""
        first = self.model is None
        self._apply(frame)
        if first:
            return
        learn = frame
        if keep_box is not None and self._still is not None:
            x0, y0, x1, y1 = keep_box
            if x1 > x0 and y1 > y0:
                learn = frame.copy()
                learn[y0:y1, x0:x1] = self._still[y0:y1, x0:x1]
        self._mog.apply(learn, learningRate=self.learning_rate)

    def difference(self, frame, box):
        """MOG2 foreground (255) in ``box``, shape (y1 - y0, x1 - x0) uint8."""
        self._apply(frame)
        x0, y0, x1, y1 = box
        return self._mask[y0:y1, x0:x1]
