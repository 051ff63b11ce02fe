"""The tracker: the Virtual fish paper's steps, one frame at a time, with no sockets.

:meth:`Tracker.track` calls each step once per frame, in the paper's order:

1. fish area: background difference, threshold, the fish's blob (:class:`tracker.area.FishArea`)
2. contour: the blob's outline, thinned and smoothed (:func:`tracker.contour.prepare_contour`)
3. vertex estimate: snout and tail tip on the contour (:func:`tracker.vertices.estimate_vertices`)
4. vertex refinement and the two sides (:func:`tracker.refine.refine_vertices`)
5. fin filtering (:func:`tracker.fins.filter_fins`)
6. middle curve (:func:`tracker.midcurve.middle_curve`)
7. head or tail (:meth:`tracker.headtail.HeadTail.decide`), then where the ends lie
   (:func:`tracker.ends.place_ends`; a tail tip under debris cut from the blob, :func:`tracker.ends.extend_tail`)
8. bones (:func:`tracker.bones.fit_chain`)
9. confidence (:func:`tracker.confidence.pose_confidence`)

While the fish's blob is merged with another body (:attr:`tracker.area.FishArea.merging`), the head/tail
decision takes no cues from it and the pose says so in its reason; a merged midline that turns the heading
round gives no pose (:meth:`Tracker._in_merge`).

:class:`Tracker` holds what persists between frames (the background model, the fish area's region of
interest, the head/tail state, running medians of area and length). The background is kept up one
stripe a frame, outside the box around the fish.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel;
angles in radians, ``atan2(dy, dx)`` in image coordinates.
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np

from rig.config import FishConfig
from rig.poses import Pose
from tracker.area import FishArea
from tracker.background import Mog2Background, RunningBackground, learn_background
from tracker.bones import fit_chain
from tracker.confidence import RunningMedian, jump_factor, pose_confidence
from tracker.config import TrackerConfig
from tracker.contour import prepare_contour
from tracker.ends import extend_tail, place_ends
from tracker.fins import filter_fins
from tracker.headtail import HeadTail, darkness_profile
from tracker.midcurve import middle_curve
from tracker.refine import refine_vertices
from tracker.vertices import estimate_vertices

#: step names of :attr:`Tracker.last_timings`, in order
STEPS = ("background", "segment", "contour", "vertices", "refine", "fins", "midcurve", "headtail", "bones", "confidence")
_NO_TIME = dict.fromkeys(STEPS, 0.0)
#: in a merge with another body, a midline that turns the heading by more than this (rad) gives no pose
MERGE_TURN = 0.5 * math.pi


def to_uint8(frame, bits=None):
    """A grey frame as uint8: uint8 as is, uint16 scaled by its significant bits (``bits - 8`` right).

    Parameters
    ----------
    frame : ndarray (h, w) uint8 or uint16
    bits : int, optional
        Significant bits of a uint16 frame, as the camera declares them (9..16; default 16).

    Returns
    -------
    ndarray (h, w) uint8
        Values beyond the declared bits saturate at 255.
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


def heading_of(bone0):
    """:func:`rig.body.heading_from_bones` of a chain whose first bone angle is ``bone0`` (rad)."""
    return float(math.pi - ((math.pi - (bone0 + math.pi)) % (2.0 * math.pi)))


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
    bits : int, optional
        Significant bits of uint16 frames (default 16; :meth:`track` may say per frame).

    Attributes
    ----------
    last_timings : dict
        Step name (:data:`STEPS`) -> seconds spent on it in the last frame.
    last_fallback : bool
        Whether the last frame needed a full-frame search.
    last_blob : tracker.segment.Blob
        The last frame's blob (contour for previews).
    """

    def __init__(self, config: TrackerConfig | None = None, fish: FishConfig | None = None, frame_shape: tuple | None = None,
                 bits: int | None = None):
        self.config = config if config is not None else TrackerConfig()
        self.fish = fish if fish is not None else FishConfig()
        if frame_shape is not None:
            if len(frame_shape) != 2 or min(frame_shape) < 8:
                raise ValueError(f"frame_shape must be (h, w) with both >= 8, got {frame_shape}")
            frame_shape = (int(frame_shape[0]), int(frame_shape[1]))
        self.frame_shape = frame_shape
        self.bits = bits
        self.fractions = tuple(float(f) for f in self.fish.fractions)
        c = self.config
        if c.background == "mog2":
            self.background = Mog2Background(polarity=c.polarity)
        else:
            self.background = RunningBackground(c.polarity, c.stripe_rows, c.decay_shift, c.background_close_px)
        self.area = FishArea(c, self.background)
        self.headtail = HeadTail(c.flip_frames, c.lost_frames)
        self.area_median = RunningMedian(101)
        self.length_median = RunningMedian(101)
        self.last_timings = dict(_NO_TIME)
        self.last_blob = None
        self.reset()

    @property
    def last_fallback(self) -> bool:
        return self.area.last_fallback

    @property
    def fallbacks(self) -> int:
        """Frames that needed a full-frame search."""
        return self.area.fallbacks

    @fallbacks.setter
    def fallbacks(self, value):
        self.area.fallbacks = int(value)

    def reset(self) -> None:
        """Forget everything learned from frames: background, fish area, head/tail, medians."""
        self.background.reset()
        self.area.reset()
        self.headtail.reset()
        self.area_median.reset()
        self.length_median.reset()
        self._prev_head = None
        self._heading = None
        self.frames = 0
        self.fallbacks = 0

    def learn_background(self, frames, bits=None) -> None:
        """Learn the background from frames sampled across a video (brightest value, dark fish).

        Parameters
        ----------
        frames : sequence of ndarray (h, w) uint8 or uint16
        bits : int, optional
            Significant bits of uint16 frames (default: the tracker's).
        """
        frames = [to_uint8(f, bits or self.bits) for f in frames]
        self.background.set(learn_background(frames, self.config.polarity), frames)

    def turn_round(self, pose: Pose) -> Pose:
        """The pose with head and tail swapped: the midline reversed, its bones and heading fitted again
        (what the backward revision of :meth:`tracker.headtail.HeadTail.revisions` does to a frame)."""
        if not pose.found:
            return pose
        chain = fit_chain(np.asarray(pose.midline)[::-1], self.fractions)
        return Pose(found=True, confidence=pose.confidence, reason=pose.reason, head=chain.midline[0].copy(),
                    tail=chain.midline[-1].copy(), heading=heading_of(float(chain.bones[0])), midline=chain.midline,
                    bones=chain.bones, length=chain.length, area=pose.area)

    def _length_tolerance(self):
        """Log-ratio tolerance of the length check: 0.08, or three times the lengths' usual relative
        scatter where they vary more (a faint tail that comes and goes)."""
        spread = self.length_median.relative_spread()
        return 0.08 if spread is None else max(0.08, 3.0 * spread)

    def _lost(self, reason):
        self._prev_head = None
        self.area.lost()
        self.headtail.lost()
        return Pose.lost(reason)

    def track(self, frame: np.ndarray, bits: int | None = None) -> Pose:
        """Track the fish in one frame.

        Parameters
        ----------
        frame : ndarray (h, w) uint8 or uint16
            Grey camera frame.
        bits : int, optional
            Significant bits of a uint16 frame (the frame message's ``bits``; default the tracker's).

        Returns
        -------
        rig.poses.Pose
            ``found`` False with a reason when there is no fish; otherwise head/tail (x, y), heading
            (rad), midline (21 x 2, snout to tail tip by arc length), bones (N angles, rad), length (px),
            area (px^2), confidence 0-1 and a reason when low.
        """
        timings = self.last_timings
        timings.update(_NO_TIME)
        clock = time.perf_counter
        t0 = clock()
        if self.frame_shape is None and isinstance(frame, np.ndarray) and frame.ndim == 2:
            self.frame_shape = frame.shape
        if not isinstance(frame, np.ndarray) or frame.shape != self.frame_shape:
            raise ValueError(f"frame must have shape {self.frame_shape}, got {getattr(frame, 'shape', None)}")
        f8 = to_uint8(frame, bits or self.bits)
        self.frames += 1
        if self.background.model is None:
            self.background.start(f8)
        t1 = clock()
        timings["background"] = t1 - t0
        blob = self.area.find(f8, self.length_median.value, self.area_median.value)
        self.last_blob = blob
        timings["segment"] = clock() - t1
        pose = self._pose(blob) if blob else self._lost(blob.reason)
        t2 = clock()
        if blob:
            self.background.update(f8, self.area.keep_box(blob, self.length_median.value, f8.shape))
        else:
            self.background.update(f8, None)
        timings["background"] += clock() - t2
        return pose

    def _in_merge(self, blob, chain, confidence):
        """The pose of a frame whose blob is the fish merged with another body (it learns nothing from it).

        Where the merged outline's midline turns the heading by more than :data:`MERGE_TURN` from the
        fish's last heading before the merge, its ends are not the fish's (two bodies side by side, two
        tails at the ends): no pose, with the reason, rather than a head/tail flip.
        """
        heading = heading_of(float(chain.bones[0]))
        ratio = blob.area / self.area_median.value
        if self._heading is not None and abs((heading - self._heading + math.pi) % (2.0 * math.pi) - math.pi) > MERGE_TURN:
            self._prev_head = None
            return Pose.lost(f"merged with another body (area {ratio:.1f}x the fish's), its ends are not the fish's")
        self._prev_head = chain.midline[0].copy()
        return Pose(found=True, confidence=float(confidence), reason=f"merged with another body (area {ratio:.1f}x the fish's)",
                    head=chain.midline[0].copy(), tail=chain.midline[-1].copy(), heading=heading, midline=chain.midline,
                    bones=chain.bones, length=chain.length, area=float(blob.area))

    def _pose(self, blob):
        """Steps 2 to 9 on the fish's blob."""
        c = self.config
        timings = self.last_timings
        clock = time.perf_counter
        t = clock()
        if blob.contour.shape[0] < 12:
            return self._lost(f"contour too short ({blob.contour.shape[0]} points)")
        contour = prepare_contour(blob.contour, blob.oriented_area, c.contour_points, c.contour_smooth)
        t, timings["contour"] = clock(), clock() - t
        pair = estimate_vertices(contour.points, contour.orientation, c.vertex_estimate, c.centre_broad_ends)
        if not pair:
            return self._lost(pair.reason)
        t, timings["vertices"] = clock(), clock() - t
        sides = refine_vertices(contour.points, pair.i, pair.j)
        if not sides:
            return self._lost(sides.reason)
        t, timings["refine"] = clock(), clock() - t
        fins = filter_fins(sides.a, sides.b)
        t, timings["fins"] = clock(), clock() - t
        v1, v2 = sides.first, sides.second
        caps = tuple(int(c.cap_exclusion * n) for n in (v1.forward, v1.backward, v2.backward, v2.forward))
        curve = middle_curve(sides.a, sides.b, fins, caps, c.smooth_points, positions=sides.positions)
        if not curve:
            return self._lost(curve.reason)
        t, timings["midcurve"] = clock(), clock() - t
        darkness = darkness_profile(blob.diff, blob.origin, curve.points[1:-1]) if blob.diff is not None else None
        merging = self.area.merging
        # in a merge the cues are of two bodies: the orientation follows from continuity alone
        orient = self.headtail.decide(curve.points[0], curve.points[-1], curve.u, curve.widths, blob.centroid, darkness, key=self.frames,
                                      cues=not merging)
        if orient.first_is_head:
            poly, head_index = curve.points, v1.index * contour.step
        else:
            poly, head_index = curve.points[::-1], v2.index * contour.step
        poly = place_ends(poly, contour.full, head_index, blob.diff if c.subpixel_vertices else None, blob.origin, blob.level,
                          snout=c.background != "mog2")
        if blob.cut_at is not None and self.length_median.value is not None:
            # debris over the tail tip was cut away with it: the tail runs on under the debris
            lm = self.length_median.value
            poly = extend_tail(poly, lm, blob.cut_at, 0.5 * lm)
        t, timings["headtail"] = clock(), clock() - t
        chain = fit_chain(poly, self.fractions)
        t, timings["bones"] = clock(), clock() - t
        head = chain.midline[0]
        jump = 1.0
        if self._prev_head is not None:
            (hx, hy), (px, py), (vx, vy) = head.tolist(), self._prev_head.tolist(), self.area.velocity
            jump = jump_factor(math.hypot(hx - px - vx, hy - py - vy), chain.length)
        confidence, reason = pose_confidence(
            blob.area, self.area_median.value, chain.length, self.length_median.value, self._length_tolerance(),
            min(fins.kept_fraction_a, fins.kept_fraction_b), (v1.ok, v2.ok), blob.touches_edge, orient.by == "flip", jump,
            c.low_confidence)
        if merging:
            return self._in_merge(blob, chain, confidence)
        self._heading = heading_of(float(chain.bones[0]))
        # every found frame outside a merge feeds the running medians (a median over 101 frames shrugs off a short
        # merge; leaving low-confidence frames out would freeze them when the fish really changes)
        self.area_median.add(blob.area)
        self.length_median.add(chain.length)
        self._prev_head = head.copy()
        pose = Pose(found=True, confidence=float(confidence), reason=reason, head=head.copy(), tail=chain.midline[-1].copy(),
                    heading=heading_of(float(chain.bones[0])), midline=chain.midline, bones=chain.bones, length=chain.length,
                    area=float(blob.area))
        timings["confidence"] = clock() - t
        return pose


def warm_up(tracker_config: TrackerConfig, fish: FishConfig) -> None:
    """Track a drawn fish a few times with a tracker of its own, and forget it: numba compiles (or loads
    from its disk cache) the tracker's geometry at its first call, 25 s on the loaded 2-core VM with an
    empty cache. The tracker node does it before it subscribes, ``vfish track -j N`` before it forks."""
    tracker = Tracker(tracker_config, fish)
    tank, body = (200, 40) if tracker_config.polarity == "dark" else (40, 200)
    for i in range(9):
        frame = np.full((256, 320), tank, np.uint8)
        if i >= 3:  # three empty frames for the background, then the fish
            cv2.ellipse(frame, (140 + 3 * i, 128), (60, 9), 10, 0, 360, body, -1)
            cv2.ellipse(frame, (80 + 3 * i, 128), (14, 5), 10, 0, 360, body, -1)
        tracker.track(frame)
