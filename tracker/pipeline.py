"""The tracker: the Virtual fish paper's steps, one frame at a time, with no sockets.

fish area (background difference, threshold, blob) -> contour (Suzuki & Abe) -> vertex estimate ->
vertex refinement -> fin filtering -> middle curve -> head or tail -> bones -> confidence.

:class:`Tracker` holds what persists between frames (the background model, the previous pose, the
head/tail state, running medians of area and length) and does everything the tracker node does per
frame: background upkeep (one stripe), the region of interest around the predicted position, and the
fall-back to the whole frame when the fish is lost or leaves the region.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel;
angles in radians, ``atan2(dy, dx)`` in image coordinates.
"""

from __future__ import annotations

import functools
import math
import time

import cv2
import numpy as np

from rig import body
from rig.config import FishConfig
from rig.poses import Pose
from tracker import segment as seg
from tracker.background import Mog2Background, RunningBackground, learn_background
from tracker.bones import _chain_query, _fit_chain
from tracker.confidence import RunningMedian, combine, ratio_factor
from tracker.config import TrackerConfig
from tracker.headtail import HeadTail
from tracker.midcurve import _fin_filter, _half_level_crossing, middle_curve, ray_exit
from tracker.vertices import _Contour, _extreme_point, _refine, _split_sides, _vertex_pair, estimate_rect

#: step names of :attr:`Tracker.last_timings`, in order
STEPS = ("background", "segment", "contour", "vertices", "refine", "fins", "midcurve", "headtail", "bones", "confidence")
_NO_TIME = dict.fromkeys(STEPS, 0.0)
#: fin filtering and the middle curve see every _MID_THIN-th point of each side's middle; the points
#: within each vertex cap (its larger extent) and _MID_PAD more keep the vertex steps' resolution, so the
#: ends of the middle curve are as before (the pairs' positions along the body stay those of the unthinned sides)
_MID_THIN, _MID_PAD = 3, 4
#: margin of the tracking region of interest (px): _TRACK_K * body length + _TRACK_C + _TRACK_V * speed
#: (px per frame) around the previous box stretched by the velocity; a blob that touches it is searched again
#: on the whole frame
_TRACK_K, _TRACK_C, _TRACK_V = 0.05, 6.0, 2.0


def to_uint8(frame, bits=None):
    """A grey frame as uint8: uint8 as is, uint16 shifted right by ``bits - 8``.

    Parameters
    ----------
    frame : ndarray (h, w) uint8 or uint16
    bits : int, optional
        Significant bits of a uint16 frame (9..16; default 16).

    Returns
    -------
    ndarray (h, w) uint8
    """
    if not isinstance(frame, np.ndarray) or frame.ndim != 2:
        raise ValueError(f"frame must be a 2-D grey array, got {getattr(frame, 'shape', type(frame).__name__)}")
    if frame.dtype == np.uint8:
        return frame
    if frame.dtype == np.uint16:
        b = 16 if bits is None else int(bits)
        if not 9 <= b <= 16:
            raise ValueError(f"bits must be in [9, 16], got {bits}")
        return cv2.convertScaleAbs(frame, alpha=1.0 / (1 << (b - 8)))
    raise ValueError(f"frame must be uint8 or uint16, got {frame.dtype}")


def _heading(bone0):
    """:func:`rig.body.heading_from_bones` of a chain whose first bone angle is ``bone0`` (rad)."""
    return float(math.pi - ((math.pi - (bone0 + math.pi)) % (2.0 * math.pi)))


def blur(image, size):
    """``cv2.GaussianBlur(image, (size, size), 0)`` of a 2-D uint8 image, the same pixels, done on its
    transpose when it is taller than wide.

    OpenCV's separable filter costs about 0.16 us per image row beyond the pixels themselves, so a region
    of interest 240 rows high and 98 wide blurs in twice the time of its 98-row transpose. OpenCV's 8-bit
    Gaussian is bit-exact, with the same kernel and border rule along both axes, so blurring the
    transpose and transposing back gives the same pixels (tested for every size ``blur_px`` allows).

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


def decimate(points, step):
    """Every ``step``-th point of a polyline, keeping its last point, shape (ceil(M / step) [+ 1], 2)."""
    if int(step) < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    out = points[:: int(step)]
    if (points.shape[0] - 1) % int(step):
        out = np.concatenate([out, points[-1:]])
    return out


@functools.lru_cache(maxsize=4096)
def _thin_middle_index(m, k1, k2, step):
    """Indices of a side of ``m`` points that keep its first ``k1`` and last ``k2`` points and every
    ``step``-th point between, and their fractions along the side, i / (m - 1) (cached per size; the
    arrays are shared, never written)."""
    if m - k1 - k2 <= 2 * step:
        idx = np.arange(m)
    else:
        idx = np.concatenate((np.arange(k1), np.arange(k1, m - k2, step), np.arange(m - k2, m)))
    return idx, idx / max(m - 1, 1)


def smooth_closed(points, window):
    """Circular moving average of a closed contour (x, y), shape kept; takes the edge off pixel staircases.

    Point i becomes the mean of points i - w // 2 to i - w // 2 + w - 1 (centred for an odd window w).
    """
    w = int(window)
    if w < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    half = w // 2
    if half < 1 or points.shape[0] < w:
        return points
    # window sums from one cumulative sum of the contour extended by `half` points of wrap-around
    c = np.add.accumulate(np.concatenate((points[-half:], points, points[:half])), axis=0)
    p = points.shape[0]
    out = c[w - 1 : w - 1 + p].copy()  # an even window sums one point fewer than the extension holds
    out[1:] -= c[: p - 1]
    out *= 1.0 / w
    return out


class Tracker:
    """Track one fish, frame by frame.

    Parameters
    ----------
    config : TrackerConfig
        The ``[tracker]`` section.
    fish : FishConfig
        The ``[fish]`` section (number of bones and their fractions).
    frame_shape : tuple (h, w), optional
        Expected frame shape; frames of another shape raise ValueError. Default: the first frame's.

    Attributes
    ----------
    last_timings : dict
        Step name (:data:`STEPS`) -> seconds spent on it in the last frame.
    last_fallback : bool
        Whether the last frame needed a full-frame search.
    last_blob : tracker.segment.Blob
        The last frame's blob (contour for previews).
    """

    def __init__(self, config: TrackerConfig | None = None, fish: FishConfig | None = None, frame_shape: tuple | None = None):
        self.config = config if config is not None else TrackerConfig()
        self.fish = fish if fish is not None else FishConfig()
        if frame_shape is not None:
            if len(frame_shape) != 2 or min(frame_shape) < 8:
                raise ValueError(f"frame_shape must be (h, w) with both >= 8, got {frame_shape}")
            frame_shape = (int(frame_shape[0]), int(frame_shape[1]))
        self.frame_shape = frame_shape
        self.fractions = self.fish.fractions
        c = self.config
        if c.background == "mog2":
            self.background = Mog2Background(polarity=c.polarity)
        else:
            self.background = RunningBackground(c.polarity, c.stripe_rows, c.decay_shift, c.background_close_px)
        self.headtail = HeadTail(c.flip_frames, c.lost_frames)
        self.area_median = RunningMedian(101)
        self.length_median = RunningMedian(101)
        self.last_timings = {s: 0.0 for s in STEPS}
        self.last_fallback = False
        self.last_blob = seg.Blob(False, reason="no frame yet")
        self.reset()

    @property
    def fractions(self):
        """Bone-length fractions of the fitted chain (from ``fish``; may be replaced)."""
        return self._fractions

    @fractions.setter
    def fractions(self, value):
        self._fractions = value
        self._chain_query = _chain_query(value, 9, body.K_MIDLINE)

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Forget everything learned from frames: background, previous pose, head/tail, medians."""
        self.background.reset()
        self.headtail.reset()
        self.area_median.reset()
        self.length_median.reset()
        self._prev_blob = None
        self._prev_head = None
        self._velocity = np.zeros(2)
        self._missing = 0
        self._roi_threshold = None
        self._bg_level = 0.0
        self._diff, self._roi = None, (0, 0, 0, 0)
        self._bits = None
        self.frames = 0
        self.fallbacks = 0

    def learn_background(self, frames) -> None:
        """Learn the background from frames sampled across a video (brightest value, dark fish).

        Parameters
        ----------
        frames : sequence of ndarray (h, w) uint8 or uint16
        """
        frames = [self._as8(f) for f in frames]
        self.background.set(learn_background(frames, self.config.polarity), frames)

    def _as8(self, frame):
        if isinstance(frame, np.ndarray) and frame.dtype == np.uint16 and self._bits is None:
            top = int(frame.max())
            self._bits = min(16, max(9, top.bit_length()))
        return to_uint8(frame, self._bits)

    # ------------------------------------------------------------------ steps

    def _thresholds(self, samples):
        c = self.config
        if c.background == "mog2":
            return 127.0
        if c.threshold > 0:
            return float(c.threshold)
        return seg.auto_threshold(samples, c.noise_k, c.min_threshold)

    def _area_range(self):
        c = self.config
        lo, hi = c.min_area_px, c.max_area_px
        med = self.area_median.value
        if med is not None and self._prev_blob is not None:
            lo = max(lo, med / c.area_tolerance)
            hi = min(hi, med * c.area_tolerance)
        return lo, hi

    def _segment_roi(self, frame, roi, near):
        """Blob in a region of interest (blurred difference, automatic threshold from the region's border)."""
        c = self.config
        diff = self.background.difference(frame, roi)
        if c.blur_px > 1:
            diff = blur(diff, c.blur_px | 1)
        if c.threshold > 0 or c.background == "mog2":
            thr = self._thresholds(None)
        elif self._roi_threshold is not None and self.frames % 4:
            thr = self._roi_threshold
        else:
            border = seg.border_samples(diff)
            med, sigma = seg.robust_level_u8(border) if border.dtype == np.uint8 else seg.robust_level(border)
            thr = max(c.min_threshold, med + c.noise_k * sigma)
            if self._roi_threshold is not None:
                thr = 0.7 * self._roi_threshold + 0.3 * thr
                med = 0.7 * self._bg_level + 0.3 * med
            self._roi_threshold, self._bg_level = thr, med
        self._diff, self._roi = diff, roi
        if c.open_px > 1:
            mask, _ = seg.fish_mask(diff, thr, 0, c.open_px)
        else:
            mask = cv2.threshold(diff, float(thr), 255, cv2.THRESH_BINARY)[1]
        contours = seg.find_contours(mask, (roi[0], roi[1]))
        lo, hi = self._area_range()
        return seg.select_blob(contours, lo, hi, frame.shape, roi, near=near)

    def _detect_full(self, frame):
        """Full-frame search (fallback): the floor pipeline, then the blob's box."""
        h, w = frame.shape
        diff = self.background.difference(frame, (0, 0, w, h))
        samples = diff[::8, ::8]
        thr = self._thresholds(samples)
        if self.config.threshold <= 0 and self.config.background != "mog2":
            # the search only has to find the fish's core: at least half the strongest difference, so
            # that compression noise or uneven light cannot join half the tank into one blob
            thr = max(thr, 0.5 * float(samples.max()))
        _, mask = cv2.threshold(diff, thr, 255, cv2.THRESH_BINARY)
        contours = seg.find_contours(mask)
        lo, hi = self.config.min_area_px, self.config.max_area_px
        near = None
        if self._prev_blob is not None and self._missing < self.config.lost_frames:
            near = self._prev_blob.centroid
        return seg.select_blob(contours, lo * 0.5, hi, frame.shape, None, near=near, prefer_area=self.area_median.value)

    def _margin(self):
        if self.config.roi_margin_px > 0:
            return self.config.roi_margin_px
        length = self.length_median.value
        if length is None:
            return 24.0
        return 0.25 * length + 12.0

    def _track_margin(self):
        """Margin (px) of the region of interest around the predicted box while tracking (``roi_margin_px``
        when set; else a twentieth of the body length, 6 px and twice the speed in px per frame)."""
        if self.config.roi_margin_px > 0:
            return self.config.roi_margin_px
        length = self.length_median.value
        if length is None:
            return 24.0
        vx, vy = self._velocity.tolist()
        return _TRACK_K * length + _TRACK_C + _TRACK_V * math.hypot(vx, vy)

    def _find_blob(self, frame):
        """The fish's blob: in the ROI around the prediction, else by a full-frame search."""
        self.last_fallback = False
        if self._prev_blob is not None and self._missing < self.config.lost_frames:
            dx, dy = self._velocity.tolist()
            x0, y0, x1, y1 = self._prev_blob.box
            box = (x0 + min(dx, 0), y0 + min(dy, 0), x1 + max(dx, 0), y1 + max(dy, 0))
            roi = seg.expand_box(box, self._track_margin(), frame.shape)
            near = self._prev_blob.centroid + self._velocity
            blob = self._segment_roi(frame, roi, near)
            if blob and not blob.touches_roi:
                return blob
        self.last_fallback = True
        self.fallbacks += 1
        found = self._detect_full(frame)
        if not found:
            return found
        roi = seg.expand_box(found.box, max(self._margin(), 0.5 * max(found.box[2] - found.box[0], found.box[3] - found.box[1])), frame.shape)
        blob = self._segment_roi(frame, roi, found.centroid)
        if not blob:
            return blob
        if blob.touches_roi:
            roi = seg.expand_box(blob.box, 3 * self._margin(), frame.shape)
            blob = self._segment_roi(frame, roi, found.centroid)
        return blob

    # ------------------------------------------------------------------ per frame

    def track(self, frame: np.ndarray) -> Pose:
        """Track the fish in one frame.

        Parameters
        ----------
        frame : ndarray (h, w) uint8 or uint16
            Grey camera frame.

        Returns
        -------
        rig.poses.Pose
            ``found`` False with a reason when there is no fish; otherwise head/tail (x, y), heading
            (rad), midline (21 x 2, snout to tail tip by arc length), bones (N angles, rad), length (px),
            area (px^2), confidence 0-1 and a reason when low.
        """
        timings = self.last_timings
        timings.update(_NO_TIME)
        t0 = time.perf_counter()
        if self.frame_shape is None:
            if isinstance(frame, np.ndarray) and frame.ndim == 2:
                self.frame_shape = frame.shape
        if not isinstance(frame, np.ndarray) or frame.shape != self.frame_shape:
            raise ValueError(f"frame must have shape {self.frame_shape}, got {getattr(frame, 'shape', None)}")
        f8 = self._as8(frame)
        self.frames += 1
        if self.background.model is None:
            self.background.start(f8)
        t1 = time.perf_counter()
        timings["background"] += t1 - t0

        blob = self._find_blob(f8)
        t2 = time.perf_counter()
        timings["segment"] += t2 - t1
        self.last_blob = blob
        pose = self._pose(blob, t2)

        t3 = time.perf_counter()
        keep = None
        if blob:
            keep = seg.expand_box(blob.box, self._margin(), f8.shape)
        self.background.update(f8, keep)
        timings["background"] += time.perf_counter() - t3
        return pose

    def _place_ends(self, poly, contour, head_index, tail_index):
        """Place both ends of an oriented middle curve (in place): snout tip / axis exit, then the sub-pixel edge.

        Each end's direction is taken along the curve without that end's own vertex, from the point
        about max(4, 0.1 L) px of arc before it (L the curve's arc length); the snout goes to the
        contour's extreme point along it (``snout_tip``), the tail (or, without ``snout_tip``, the head)
        to where the axis leaves the contour (``axis_vertices``); then, with ``subpixel_vertices``, to the
        half-contrast edge of the background difference along the same direction (within 3 px). An
        end moves only when it stays within 0.1 L + 3 px of where it was.

        Parameters
        ----------
        poly : ndarray (M, 2) float
            Middle curve, snout (index 0) to tail tip, vertices included; changed in place.
        contour : ndarray (P, 2) int or float
            The blob's full contour (x, y).
        head_index, tail_index : int
            Contour indices of the head and tail vertices.
        """
        c = self.config
        m = poly.shape[0]
        if m < 4:  # each end's run (the curve without that end) needs 3 points
            return
        d = poly[1:] - poly[:-1]
        arc = np.empty(m)
        arc[0] = 0.0
        np.add.accumulate(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]), out=arc[1:])
        length = float(arc[-1])
        back_px = max(4.0, 0.1 * length)
        reach = 0.1 * length + 3.0
        # head: the run poly[1:] walked back from poly[1]; tail: poly[:-1] walked back from poly[-2]
        j_head = min(int((arc[2:] - arc[1]).searchsorted(back_px)), m - 3)
        j_tail = min(int((arc[m - 2] - arc[m - 3 :: -1]).searchsorted(back_px)), m - 3)
        for end, index, frm, to in ((0, head_index, 1, 2 + j_head), (-1, tail_index, m - 2, m - 3 - j_tail)):
            x0, y0 = poly[frm].tolist()
            x1, y1 = poly[to].tolist()
            dx, dy = x0 - x1, y0 - y1
            n = math.hypot(dx, dy)
            if n <= 0:
                continue
            dx, dy = dx / n, dy / n
            ex, ey = poly[end].tolist()
            px, py = ex, ey
            if end == 0 and c.snout_tip:
                px, py = _extreme_point(contour, index, dx, dy, max(3, int(0.06 * contour.shape[0]))).tolist()
            elif c.axis_vertices:
                exit_ = ray_exit(poly[frm], (dx, dy), contour)
                if exit_ is not None:
                    px, py = exit_.tolist()
            if c.subpixel_vertices and self._diff is not None:
                ox, oy = self._roi[0], self._roi[1]
                edge = _half_level_crossing(self._diff, px - ox, py - oy, dx, dy, self._bg_level)
                if edge is not None and math.hypot(edge[0] + ox - px, edge[1] + oy - py) < 3.0:
                    px, py = edge[0] + ox, edge[1] + oy
            if math.hypot(px - ex, py - ey) <= reach:
                poly[end] = (px, py)

    def _length_tolerance(self):
        """Log-ratio tolerance of the length check: 0.08, or three times the lengths' usual relative
        scatter where they vary more (a faint tail that comes and goes)."""
        spread = self.length_median.relative_spread()
        return 0.08 if spread is None else max(0.08, 3.0 * spread)

    def _jump_factor(self, head, length):
        """exp(-(d / (0.25 L))^2) for the distance d between the head and its prediction (previous head
        moved with the blob): a head that lands on debris touching the fish jumps by tens of pixels."""
        if self._prev_head is None or self._missing != 0 or length <= 0:
            return 1.0
        hx, hy = head.tolist()
        px, py = self._prev_head.tolist()
        vx, vy = self._velocity.tolist()
        d = math.hypot(hx - px - vx, hy - py - vy)
        return math.exp(-((d / (0.25 * length)) ** 2))

    def _lost(self, reason):
        self._missing += 1
        self.headtail.lost()
        if self._missing >= self.config.lost_frames:
            self._velocity = np.zeros(2)
        return Pose.lost(reason)

    def _pose(self, blob, t_start):
        timings = self.last_timings
        c = self.config
        if not blob:
            return self._lost(blob.reason)
        pts = blob.contour  # (P, 2) int32
        if pts.shape[0] < 12:
            return self._lost(f"contour too short ({pts.shape[0]} points)")
        self._step = step = max(1, pts.shape[0] // c.contour_points)
        t = time.perf_counter()
        timings["contour"] += t - t_start
        dec = (pts[::step] if step > 1 else pts).astype(float)
        if c.contour_smooth > 1:
            dec = smooth_closed(dec, c.contour_smooth)
        if c.vertex_estimate == "rect":
            pair = estimate_rect(dec)
        else:
            # the orientation of the (integer) contour is that of its thinned, smoothed copy
            pair = _vertex_pair(dec, blob.oriented_area, c.centre_broad_ends)
        if not pair:
            return self._lost(pair.reason)
        t_ = time.perf_counter()
        timings["vertices"] += t_ - t
        t = t_
        span = max(4, min(dec.shape[0] // 6, 30))
        ring = _Contour(dec, span)
        v1 = _refine(ring, pair.i, span)
        v2 = _refine(ring, pair.j, span)
        if v1.index == v2.index:
            return self._lost("vertices collapsed into one")
        a, b = _split_sides(dec, v1.index, v2.index)
        positions = None  # each side point's fraction along its side (None: evenly spaced indices)
        if _MID_THIN > 1:
            k1 = max(v1.forward, v1.backward) + _MID_PAD
            k2 = max(v2.forward, v2.backward) + _MID_PAD
            ia_, pa_ = _thin_middle_index(a.shape[0], k1, k2, _MID_THIN)
            ib_, pb_ = _thin_middle_index(b.shape[0], k1, k2, _MID_THIN)
            a, b, positions = a[ia_], b[ib_], (pa_, pb_)
        t_ = time.perf_counter()
        timings["refine"] += t_ - t
        t = t_
        fins = _fin_filter(a, b)
        t_ = time.perf_counter()
        timings["fins"] += t_ - t
        t = t_
        caps = tuple(int(c.cap_exclusion * n) for n in (v1.forward, v1.backward, v2.backward, v2.forward))
        curve = middle_curve(a, b, fins, caps, c.smooth_points, positions=positions)
        if not curve:
            return self._lost(curve.reason)
        t_ = time.perf_counter()
        timings["midcurve"] += t_ - t
        t = t_
        orient = self.headtail.decide(curve.points[0], curve.points[-1], curve.u, curve.widths, blob.centroid, u_sorted=True)
        if orient.first_is_head:
            poly, head_i, tail_i = curve.points, v1.index * step, v2.index * step
        else:
            poly, head_i, tail_i = curve.points[::-1].copy(), v2.index * step, v1.index * step
        if c.snout_tip or c.axis_vertices or c.subpixel_vertices:
            self._place_ends(poly, pts, head_i, tail_i)
        t_ = time.perf_counter()
        timings["headtail"] += t_ - t
        t = t_
        mid, bones, length = _fit_chain(poly, self._chain_query)  # length as the truth measures it: along the 21 points
        t_ = time.perf_counter()
        timings["bones"] += t_ - t
        t = t_
        factors = [
            (ratio_factor(blob.area, self.area_median.value, 0.35), lambda: f"area {blob.area:.0f} px^2 far from its running median"),
            (ratio_factor(length, self.length_median.value, self._length_tolerance()), lambda: f"length {length:.0f} px far from its running median"),
            (min(1.0, min(fins.kept_fraction_a, fins.kept_fraction_b) / 0.2), "sides barely match"),
            (1.0 if v1.ok else 0.6, "a vertex did not refine"),
            (1.0 if v2.ok else 0.6, "a vertex did not refine"),
            (0.4 if blob.touches_edge else 1.0, "blob touches the frame edge"),
            (1.0 if orient.by != "flip" else 0.7, "head/tail overturned by hysteresis"),
            (self._jump_factor(mid[0], length), "the head jumped away from its predicted place"),
        ]
        confidence, reason = combine(factors, c.low_confidence)
        # every found frame feeds the running medians (a median over 101 frames shrugs off a short
        # merge; leaving low-confidence frames out would freeze them when the fish really changes)
        self.area_median.add(blob.area)
        self.length_median.add(length)
        if self._prev_blob is not None and self._missing == 0:
            (vx, vy), (cx, cy), (px, py) = self._velocity.tolist(), blob.centroid.tolist(), self._prev_blob.centroid.tolist()
            self._velocity = np.array((0.5 * vx + 0.5 * (cx - px), 0.5 * vy + 0.5 * (cy - py)))
        self._prev_blob = blob
        self._prev_head = mid[0].copy()
        self._missing = 0
        self.headtail.remember(mid[0], mid[-1])
        bones_arr = np.asarray(bones, dtype=float)
        pose = Pose(
            found=True,
            confidence=float(confidence),
            reason=reason,
            head=mid[0].copy(),
            tail=mid[-1].copy(),
            heading=_heading(float(bones_arr[0])),
            midline=mid,
            bones=bones_arr,
            length=length,
            area=float(blob.area),
        )
        timings["confidence"] += time.perf_counter() - t
        return pose
