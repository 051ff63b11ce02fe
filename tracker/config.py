"""[tracker]: settings of the tracker (fish area, contour, vertices, middle curve, head/tail, confidence).

Every key has a default, so the tracker runs with none. Lengths are in camera pixels, intensities in
grey levels of an 8-bit image (uint16 frames are scaled to 8 bits first).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rig.config import meta as _meta


@dataclass
class TrackerConfig:
    """[tracker]: settings of the tracker."""

    #: keys that went, and what a config that still has one is told
    REMOVED = {
        "snout_tip": "removed: the head vertex is always the contour's extreme point along the head's axis (the snout tip)",
        "axis_vertices": "removed: the ends of the midline are the contour vertices (then the sub-pixel edge: subpixel_vertices)",
    }

    # fish area
    polarity: str = field(
        default="dark", metadata=_meta("the fish is darker (dark) or brighter (bright) than the tank", choices=["dark", "bright"])
    )
    background: str = field(
        default="running",
        metadata=_meta(
            "background model: running (brightest value over time for a dark fish, kept up a stripe per frame) "
            "or mog2 (OpenCV MOG2, full frame, slow: vfish track only, the tracker node refuses it)",
            choices=["running", "mog2"],
        ),
    )
    background_frames: int = field(
        default=30, metadata=_meta("frames sampled across a video to learn the background before tracking (vfish track)", min=1, max=1000)
    )
    background_close_px: int = field(
        default=31,
        metadata=_meta(
            "grey closing (px) that removes a resting fish from the first frame when no background was learned (0: off)",
            min=0,
            max=255,
        ),
    )
    stripe_rows: int = field(default=16, metadata=_meta("background rows refreshed per frame", min=1, max=4096))
    decay_shift: int = field(
        default=3, metadata=_meta("background follows darkening light by 1/2**shift of the difference per stripe visit", min=0, max=8)
    )
    threshold: float = field(
        default=0.0, metadata=_meta("fixed threshold on the background difference (grey levels); 0: automatic", min=0.0, max=255.0)
    )
    noise_k: float = field(
        default=4.0, metadata=_meta("automatic threshold: median + noise_k robust sigmas of the (blurred) background difference", min=1.0, max=50.0)
    )
    min_threshold: float = field(default=8.0, metadata=_meta("lowest automatic threshold (grey levels)", min=1.0, max=255.0))
    blur_px: int = field(default=5, metadata=_meta("Gaussian blur of the difference before thresholding (odd px; 0: off)", min=0, max=31))
    open_px: int = field(default=0, metadata=_meta("morphological opening of the fish mask (px; 0: off)", min=0, max=31))
    min_area_px: float = field(default=30.0, metadata=_meta("smallest fish blob (px^2)", min=1.0, max=1e8))
    max_area_px: float = field(default=200000.0, metadata=_meta("largest fish blob (px^2)", min=1.0, max=1e9))
    area_tolerance: float = field(
        default=2.5, metadata=_meta("while tracking, accept blobs within this factor of the running median area", min=1.1, max=100.0)
    )
    roi_margin_px: float = field(
        default=0.0, metadata=_meta("margin of the region of interest around the predicted fish (px; 0: 0.05 body length + 6 + 2 x speed in px/frame)", min=0.0, max=10000.0)
    )
    # vertices and middle curve
    vertex_estimate: str = field(
        default="curvature",
        metadata=_meta(
            "vertex estimate: curvature (the two sharpest convex contour points; holds in C-bends) or rect "
            "(the paper's extreme points along the bounding rectangle's long axis)",
            choices=["curvature", "rect"],
        ),
    )
    contour_points: int = field(
        default=160, metadata=_meta("longer contours are thinned to about this many points for the sides (speed)", min=16, max=100000)
    )
    centre_broad_ends: bool = field(
        default=True, metadata=_meta("put a vertex half-way between the two corners of a broad end (caudal-fin edge, blunt snout)")
    )
    cap_exclusion: float = field(
        default=0.5, metadata=_meta("share of each refined vertex cap whose pairs are left out of the middle curve", min=0.0, max=1.0)
    )
    subpixel_vertices: bool = field(
        default=True, metadata=_meta("move each vertex to the half-contrast edge along the axis (sub-pixel)")
    )
    contour_smooth: int = field(
        default=3, metadata=_meta("circular moving average of the thinned contour before the vertex steps (points; 1: off)", min=1, max=31)
    )
    smooth_points: int = field(default=7, metadata=_meta("moving-average window of the middle curve (points)", min=1, max=101))
    # head / tail
    flip_frames: int = field(
        default=8, metadata=_meta("frames of consistent evidence needed to overturn head/tail continuity (hysteresis)", min=1, max=10000)
    )
    lost_frames: int = field(
        default=5, metadata=_meta("frames without the fish after which head/tail continuity is forgotten", min=1, max=100000)
    )
    # confidence
    low_confidence: float = field(default=0.5, metadata=_meta("confidence below which a reason is given", min=0.0, max=1.0))

    def __post_init__(self):
        if self.min_area_px > self.max_area_px:
            raise ValueError(f"min_area_px: expected <= max_area_px ({self.max_area_px:g}), got {self.min_area_px:g}")
