"""Step 1 of the Virtual fish pipeline as the tracker runs it: the fish's blob in each frame.

:class:`FishArea` searches a region of interest around the fish's predicted box while it is tracked, and
the whole frame when it is lost or leaves the region; the pieces (threshold, mask, contours, the blob's
choice) are :mod:`tracker.segment`'s.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left
pixel. Boxes are (x0, y0, x1, y1) with x1/y1 exclusive.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from tracker.segment import (auto_threshold, border_samples, expand_box, find_contours, fish_mask, robust_level, robust_level_u8,
                             select_blob, core_glance, without_foreign_cores)

#: a blob this many times the fish's running median area holds the fish and something touching it
#: (another fish, a splash): the predicted centre coasts on the fish's velocity instead of following the
#: blob's centroid, for at most COAST_FRAMES frames, slowing by COAST_DAMP a frame
MERGED, COAST_FRAMES, COAST_DAMP = 1.5, 15, 0.5
#: while the fish was tracked a moment ago, the whole-frame search takes no blob farther from its
#: predicted centre than GATE_K body lengths plus GATE_V times its speed (px per frame)
GATE_K, GATE_V = 1.0, 3.0

#: a part of the blob wider than twice CORE_K * the fish's mean width (running area / length) that is not
#: the fish's own widest part is another body touching it (debris at the tail), and is cut away
CORE_K = 0.5

#: a region's border level this many noise sigmas above its running level is a flicker of the light
FLICKER_SIGMAS = 2.0

#: margin of the tracking region of interest (px): TRACK_K * body length + TRACK_C + TRACK_V * speed
#: (px per frame) around the previous box stretched by the velocity; a blob that touches it is searched again
#: on the whole frame
TRACK_K, TRACK_C, TRACK_V = 0.05, 6.0, 2.0


def blur(image, size):
    """``cv2.GaussianBlur(image, (size, size), 0)`` of a 2-D uint8 image, done on its transpose when it is
    taller than wide (OpenCV's 8-bit Gaussian is bit-exact along both axes, and a wide image is faster).

    Parameters
    ----------
    image : ndarray (h, w) uint8
    size : int
        Odd kernel size (px).

    Returns
    -------
    ndarray (h, w) uint8
    """
    if image.shape[0] > image.shape[1]:
        return cv2.transpose(cv2.GaussianBlur(cv2.transpose(image), (size, size), 0))
    return cv2.GaussianBlur(image, (size, size), 0)


class FishArea:
    """Step 1 of the Virtual fish pipeline as the tracker runs it: the fish's blob in each frame.

    While the fish is tracked, only a region of interest around its predicted box is searched (blurred
    background difference, a threshold from the region's border, outer contours, :func:`select_blob`);
    when the fish is lost or its blob reaches the region's edge, the whole frame is searched (the floor
    pipeline: difference, threshold, contours), then its box again at full precision; while the fish was
    tracked a moment ago, that search takes no blob far from its predicted centre (another fish). A blob
    much larger than the fish (the fish touching another) leaves the predicted centre coasting, so the
    fish is itself again when the two part. Another body joined to the fish by a thin part (debris at
    its tail tip, another fish's tail) is cut away from its blob once the fish's size is known
    (:func:`tracker.segment.without_foreign_cores`); the blob says where (``cut_at``). State that persists
    (the previous blob, its velocity, the region's threshold) lives here; ``reset()`` forgets it.

    Parameters
    ----------
    config : tracker.config.TrackerConfig
    background : tracker.background.RunningBackground or Mog2Background
    """

    def __init__(self, config, background):
        self.config = config
        self.background = background
        self.fallbacks = 0
        self.reset()

    def reset(self):
        self.prev = None
        self.velocity = (0.0, 0.0)
        self.missing = 0
        self.last_fallback = False
        self._threshold = None
        self._sigma = None
        self._level = 0.0
        self._frames = 0
        self.centre = None
        self._core = None
        self._coast = 0

    @property
    def merging(self):
        """Whether the last blob was the fish merged with another body (much larger, its centre coasting)."""
        return 0 < self._coast <= COAST_FRAMES

    def _fixed_threshold(self):
        return 127.0 if self.config.background == "mog2" else float(self.config.threshold)

    def _area_range(self, area, merged=False):
        c = self.config
        lo, hi = c.min_area_px, c.max_area_px
        if area is not None and self.prev is not None:
            lo, hi = max(lo, area / c.area_tolerance), (hi if merged else min(hi, area * c.area_tolerance))
        return lo, hi

    def _in_region(self, frame, roi, near, area, length=None, core_near=None, merged=False):
        """The blob in a region of interest (blurred difference, threshold from the region's border);
        ``merged``: blobs larger than the fish count too (the fish may be inside a merge)."""
        c = self.config
        diff = self.background.difference(frame, roi)
        if c.blur_px > 1:
            diff = blur(diff, c.blur_px | 1)
        if c.threshold > 0 or c.background == "mog2":
            thr = self._fixed_threshold()
        else:
            # the border's level every frame: where a lamp's flicker lifts the whole difference by more
            # than two noise sigmas from one frame to the next, the threshold rises with it at once
            border = border_samples(diff)
            med, sigma = robust_level_u8(border) if border.dtype == np.uint8 else robust_level(border)
            if self._threshold is None:
                thr = max(c.min_threshold, med + c.noise_k * sigma)
            elif self._frames % 4 == 0:
                thr = 0.7 * self._threshold + 0.3 * max(c.min_threshold, med + c.noise_k * sigma)
                sigma, med = 0.7 * self._sigma + 0.3 * sigma, 0.7 * self._level + 0.3 * med
            else:
                thr, sigma, level = self._threshold, self._sigma, med
                med = self._level
                if level > med + FLICKER_SIGMAS * sigma:
                    thr = max(thr, level + c.noise_k * sigma)
            self._threshold, self._level, self._sigma = thr, med, sigma
        if c.open_px > 1:
            mask, _ = fish_mask(diff, thr, 0, c.open_px)
        else:
            mask = cv2.threshold(diff, float(thr), 255, cv2.THRESH_BINARY)[1]
        lo, hi = self._area_range(area, merged)
        blob = select_blob(find_contours(mask, (roi[0], roi[1])), lo, hi, frame.shape, roi, near=near)
        if blob and area is not None and length:
            blob = self._part_of_fish(blob, CORE_K * area / length, frame.shape, roi, core_near, mask)
        blob.diff, blob.origin, blob.level = diff, (roi[0], roi[1]), float(self._level)
        return blob

    @staticmethod
    def _part_of_fish(blob, radius, frame_shape, roi, near, roi_mask):
        """The blob without another body joined to it (:func:`tracker.segment.without_foreign_cores`)."""
        x0, y0, x1, y1 = blob.box
        several, core = core_glance(roi_mask[y0 - roi[1] : y1 - roi[1], x0 - roi[0] : x1 - roi[0]], radius)
        blob.core = None if core is None else core + (x0, y0)
        if not several:
            return blob
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.drawContours(mask, [blob.contour.reshape(-1, 1, 2)], -1, 255, -1, offset=(-x0, -y0))
        cut = without_foreign_cores(mask, radius, near=None if near is None else (near[0] - x0, near[1] - y0))
        if cut is None:
            return blob
        part = select_blob(find_contours(cut[0], (x0, y0)), 1.0, float(mask.size), frame_shape, roi)
        if not part:
            return blob
        part.cut_at, part.core = cut[1] + (x0, y0), cut[2] + (x0, y0)
        return part

    def _whole_frame(self, frame, area, length):
        """Full-frame search (fallback): the floor pipeline."""
        c = self.config
        h, w = frame.shape
        diff = self.background.difference(frame, (0, 0, w, h))
        samples = diff[::8, ::8]
        if c.threshold > 0 or c.background == "mog2":
            thr = self._fixed_threshold()
        else:
            # only the fish's core has to be found: at least half the strongest difference, so that
            # compression noise or uneven light cannot join half the tank into one blob
            thr = max(auto_threshold(samples, c.noise_k, c.min_threshold), 0.5 * float(samples.max()))
        _, mask = cv2.threshold(diff, thr, 255, cv2.THRESH_BINARY)
        near = gate = None
        if self.prev is not None and self.missing < c.lost_frames:
            near = self._predicted()
            if length is not None:
                gate = GATE_K * length + GATE_V * math.hypot(*self.velocity)
        return select_blob(find_contours(mask), c.min_area_px * 0.5, c.max_area_px, frame.shape, None, near=near, prefer_area=area,
                           diff=diff, length=length, gate=gate)

    def _core_predicted(self):
        """Where the fish's core (its widest part) is expected in this frame, or None."""
        return None if self._core is None else self._core + np.array(self.velocity)

    def _predicted(self):
        """Where the fish's centre is expected in this frame: its centre moved on by its velocity."""
        return self.centre + np.array(self.velocity)

    def _margin(self, length):
        if self.config.roi_margin_px > 0:
            return self.config.roi_margin_px
        return 24.0 if length is None else 0.25 * length + 12.0

    def _track_margin(self, length):
        if self.config.roi_margin_px > 0:
            return self.config.roi_margin_px
        if length is None:
            return 24.0
        return TRACK_K * length + TRACK_C + TRACK_V * math.hypot(*self.velocity)

    def find(self, frame, length=None, area=None):
        """The fish's blob in a frame: in the region around its prediction, else by a full-frame search.

        Parameters
        ----------
        frame : ndarray (h, w) uint8
        length, area : float, optional
            The fish's running median length (px) and area (px^2), when known.

        Returns
        -------
        Blob
            Falsy with a reason when there is no fish.
        """
        self._frames += 1
        blob = self._search(frame, length, area)
        if blob:
            merged = area is not None and self.centre is not None and blob.area > MERGED * area
            self._coast = self._coast + 1 if merged else 0
            if merged and self._coast <= COAST_FRAMES:
                # the fish in a merge is mostly one slowing beside another: its speed halves each frame
                self.velocity = (COAST_DAMP * self.velocity[0], COAST_DAMP * self.velocity[1])
                self.centre = self._predicted()
                self._core = self._core_predicted()
            else:
                self._core = blob.core
                if self.prev is not None and self.missing == 0:
                    (vx, vy), (cx, cy), (px, py) = self.velocity, blob.centroid.tolist(), self.centre.tolist()
                    self.velocity = (0.5 * vx + 0.5 * (cx - px), 0.5 * vy + 0.5 * (cy - py))
                self.centre = blob.centroid.copy()
            self.prev, self.missing = blob, 0
        else:
            self.lost()
        return blob

    def lost(self):
        """Count a frame without a pose (also one whose blob gave no pose)."""
        self.missing += 1
        if self.missing >= self.config.lost_frames:
            self.velocity = (0.0, 0.0)

    def _search(self, frame, length, area):
        self.last_fallback = False
        if self.prev is not None and self.missing < self.config.lost_frames:
            dx, dy = self.velocity
            x0, y0, x1, y1 = self.prev.box
            box = (x0 + min(dx, 0), y0 + min(dy, 0), x1 + max(dx, 0), y1 + max(dy, 0))
            roi = expand_box(box, self._track_margin(length), frame.shape)
            blob = self._in_region(frame, roi, self._predicted(), area, length, self._core_predicted())
            if blob and not blob.touches_roi:
                return blob
        self.last_fallback = True
        self.fallbacks += 1
        found = self._whole_frame(frame, area, length)
        if not found:
            return found
        x0, y0, x1, y1 = found.box
        roi = expand_box(found.box, max(self._margin(length), 0.5 * max(x1 - x0, y1 - y0)), frame.shape)
        # the fish's own part of a blob it shares with another is the core nearest where its core was
        tracked = self.prev is not None and self.missing < self.config.lost_frames
        core_near = self._core_predicted() if tracked else None
        # the part found may be the fish's or another's in a merge (the full frame's threshold splits it):
        # the whole merge nearest it is the blob, not a lone fish of the fish's size beside it
        blob = self._in_region(frame, roi, found.centroid, area, length, core_near, tracked)
        if blob and blob.touches_roi:
            roi = expand_box(blob.box, 3 * self._margin(length), frame.shape)
            blob = self._in_region(frame, roi, found.centroid, area, length, core_near, tracked)
        return blob

    def keep_box(self, blob, length, frame_shape):
        """The box around a blob that the background must not learn (the fish and a margin)."""
        return expand_box(blob.box, self._margin(length), frame_shape)
