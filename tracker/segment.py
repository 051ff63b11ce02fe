"""Steps 1b and 2 of the Virtual fish pipeline: threshold, fish mask, contour and the fish's blob.

The background difference is thresholded (automatically by default: the median plus ``noise_k``
robust standard deviations of the difference, estimated from pixels that are background), cleaned by a
small blur (and optionally an opening), and its outer contours are traced with Suzuki & Abe's border
following (Suzuki & Abe 1985, ``cv2.findContours``, ``RETR_EXTERNAL``, ``CHAIN_APPROX_NONE``: every
boundary pixel kept). The fish is the blob within an area range nearest the predicted position; a body
joined to it by a thin part (debris touching the tail) is cut away where the blob's cores part
(:func:`without_foreign_cores`).

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left
pixel. Contour points are the centres of the outermost foreground pixels. Boxes are (x0, y0, x1, y1)
with x1/y1 exclusive.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

MAD_TO_SIGMA = 1.4826


def robust_level(samples):
    """Median and robust standard deviation (1.4826 MAD) of difference samples.

    Parameters
    ----------
    samples : ndarray, any shape, numeric
        Background-difference values, mostly from background pixels.

    Returns
    -------
    (float, float)
        Median and sigma (grey levels).
    """
    a = np.asarray(samples, dtype=np.float32).ravel()
    if a.size == 0:
        raise ValueError("samples must not be empty")
    med = float(np.median(a))
    mad = float(np.median(np.abs(a - med)))
    return med, MAD_TO_SIGMA * mad


@functools.lru_cache(maxsize=512)  # medians are the 511 half-integers of [0, 255]
def _deviation_order(med):
    """(deviation of each grey level from ``med``, grey levels by increasing deviation), shared."""
    dev = np.abs(np.arange(256) - med)
    idx = np.argsort(dev, kind="stable")
    return dev[idx], idx


def robust_level_u8(samples):
    """:func:`robust_level` of uint8 samples from their histogram: the same values, a few calls.

    Parameters
    ----------
    samples : ndarray (n,) uint8
        One-dimensional, non-empty.

    Returns
    -------
    (float, float)
        Median and sigma (grey levels).
    """
    if samples.ndim != 1 or samples.dtype != np.uint8 or samples.size == 0:
        raise ValueError(f"samples must be a non-empty 1-D uint8 array, got {samples.shape} {samples.dtype}")
    n = samples.size
    counts = np.bincount(samples, minlength=256)
    cs = counts.cumsum()
    # the k-th smallest value is the first grey level whose cumulative count exceeds k
    lo, hi = cs.searchsorted(((n - 1) // 2 + 1, n // 2 + 1)).tolist()
    med = 0.5 * (lo + hi)
    order = _deviation_order(med)
    cs = counts[order[1]].cumsum()
    lo, hi = cs.searchsorted(((n - 1) // 2 + 1, n // 2 + 1)).tolist()
    mad = 0.5 * (float(order[0][lo]) + float(order[0][hi]))
    return med, MAD_TO_SIGMA * mad


def auto_threshold(samples, noise_k=6.0, min_threshold=8.0):
    """Automatic threshold: median + ``noise_k`` robust sigmas of background samples, at least ``min_threshold``.

    Parameters
    ----------
    samples : ndarray
        Background-difference values (uint8), mostly background.
    noise_k : float
        How many robust sigmas above the median (> 0).
    min_threshold : float
        Lower bound (grey levels).

    Returns
    -------
    float
        Threshold in grey levels; pixels strictly above it are foreground.
    """
    if noise_k <= 0:
        raise ValueError(f"noise_k must be > 0, got {noise_k}")
    med, sigma = robust_level(samples)
    return max(float(min_threshold), med + float(noise_k) * sigma)


def border_samples(image):
    """The one-pixel frame of an image (its four edges), shape (2h + 2w - 4,) at most."""
    if image.ndim != 2 or min(image.shape) < 1:
        raise ValueError(f"image must be a non-empty 2-D array, got shape {image.shape}")
    return np.concatenate([image[0], image[-1], image[1:-1, 0], image[1:-1, -1]])


def fish_mask(diff, threshold, blur_px=0, open_px=0):
    """Binary fish mask from a background difference.

    Parameters
    ----------
    diff : ndarray (h, w) uint8
        Background difference (fish positive).
    threshold : float
        Pixels whose (blurred) difference is above it become 255.
    blur_px : int
        Odd Gaussian kernel size (0 or 1: no blur).
    open_px : int
        Opening kernel size (0: none).

    Returns
    -------
    mask : ndarray (h, w) uint8 (0 or 255)
    smoothed : ndarray (h, w) uint8
        The difference after the blur (the input itself without one).
    """
    if diff.ndim != 2 or diff.dtype != np.uint8:
        raise ValueError(f"diff must be a 2-D uint8 array, got {diff.shape} {diff.dtype}")
    if blur_px and blur_px > 1:
        k = int(blur_px) | 1
        diff = cv2.GaussianBlur(diff, (k, k), 0)
    _, mask = cv2.threshold(diff, float(threshold), 255, cv2.THRESH_BINARY)
    if open_px and open_px > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(open_px), int(open_px)))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    return mask, diff


def find_contours(mask, offset=(0, 0)):
    """Outer contours of a binary mask, every boundary pixel kept (Suzuki & Abe 1985).

    Parameters
    ----------
    mask : ndarray (h, w) uint8
    offset : (int, int)
        (x, y) added to every point (the mask's position in the frame).

    Returns
    -------
    list of ndarray (P, 1, 2) int32
        OpenCV contours, points (x, y) in frame pixels.
    """
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE, offset=tuple(int(v) for v in offset))
    return contours


@dataclass
class Blob:
    """The fish's blob, or why there is none (falsy, with ``reason``).

    Attributes
    ----------
    ok : bool
    reason : str
    contour : ndarray (P, 2) int32
        Contour points (x, y) in frame pixels, Suzuki-Abe order.
    area : float
        Pixel area (px^2): contour area plus half the perimeter (the boundary pixels' outer halves).
    oriented_area : float
        The contour's signed polygon area (px^2, ``cv2.contourArea(contour, oriented=True)``): its sign
        is the contour's orientation.
    centroid : ndarray (2,)
        (x, y) of the contour's area centroid.
    box : tuple (x0, y0, x1, y1)
        Bounding box of the contour, x1/y1 exclusive.
    touches_edge : bool
        The blob reaches the frame edge.
    touches_roi : bool
        The blob reaches an edge of the region it was searched in that is not a frame edge.
    candidates : int
        Contours within the area range (and the gate, where one is given).
    diff : ndarray (h, w) uint8 or None
        The (blurred) background difference of the region the blob was found in.
    origin : tuple (x0, y0)
        Frame position of ``diff``'s pixel (0, 0).
    level : float
        Background level of ``diff`` (its robust median, grey levels).
    cut_at : ndarray (k, 2) or None
        Centres (x, y, frame px) of other bodies cut away from the blob (:func:`without_foreign_cores`).
    core : ndarray (2,) or None
        Centre (x, y, frame px) of the fish's core, its widest part (:func:`core_glance`), where known.
    """

    ok: bool
    reason: str = ""
    contour: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int32))
    area: float = 0.0
    oriented_area: float = 0.0
    centroid: np.ndarray = field(default_factory=lambda: np.zeros(2))
    box: tuple = (0, 0, 0, 0)
    touches_edge: bool = False
    touches_roi: bool = False
    candidates: int = 0
    diff: np.ndarray | None = None
    origin: tuple = (0, 0)
    level: float = 0.0
    cut_at: np.ndarray | None = None
    core: np.ndarray | None = None

    def __bool__(self):
        return self.ok


def elongation(moments):
    """sqrt(major / minor) of a blob's second central moments: 1 for a disc, about 6-9 for a straight fish."""
    mu20, mu02, mu11 = moments["mu20"], moments["mu02"], moments["mu11"]
    d = math.sqrt(4.0 * mu11 * mu11 + (mu20 - mu02) ** 2)
    major, minor = 0.5 * (mu20 + mu02 + d), 0.5 * (mu20 + mu02 - d)
    return math.sqrt(major / minor) if minor > 1e-9 else 100.0


def fish_likeness(area, elong, contrast, top_contrast, touches_edge, distance=None, length=None, prefer_area=None):
    """How fish-like a blob is (higher: more), for the search of the whole frame.

    log area; an elongation below 4 costs 2 log(4 / e) (a counter's digit or a logo is round, a fish
    long); a contrast below the strongest candidate's costs 2 log of the ratio (a wall reflection is
    fainter than the fish it mirrors); touching the frame edge costs 1; with the fish's running median
    area, (log ratio / 0.5)^2; near its last position, 2 (d / L)^2.

    Parameters
    ----------
    area : float
        Pixel area (px^2).
    elong : float
        :func:`elongation`.
    contrast, top_contrast : float
        The blob's mean background difference, and the largest among the candidates.
    touches_edge : bool
    distance : float, optional
        From the fish's last position (px).
    length : float, optional
        The fish's running median length (px).
    prefer_area : float, optional
        The fish's running median area (px^2).

    Returns
    -------
    float
    """
    score = math.log(max(area, 1.0)) + 2.0 * min(0.0, math.log(max(elong, 1e-3) / 4.0))
    if top_contrast > 0:
        score += 2.0 * math.log(max(contrast, 1e-3) / top_contrast)
    if touches_edge:
        score -= 1.0
    if prefer_area:
        score -= (math.log(area / prefer_area) / 0.5) ** 2
    if distance is not None:
        score -= 2.0 * (distance / max(length or 50.0, 1.0)) ** 2
    return score


def select_blob(contours, min_area, max_area, frame_shape, region=None, near=None, prefer_area=None, diff=None, length=None,
                gate=None):
    """The fish among contours: within [min_area, max_area], nearest ``near`` (else the largest), or the most fish-like.

    Parameters
    ----------
    contours : list of ndarray (P, 1, 2) int32
        From :func:`find_contours`, in frame pixels.
    min_area, max_area : float
        Accepted pixel areas (px^2).
    frame_shape : tuple (h, w)
    region : tuple (x0, y0, x1, y1), optional
        Where the contours were searched (default: the whole frame).
    near : array_like (2,), optional
        Predicted position (x, y); the nearest centroid wins.
    prefer_area : float, optional
        Without ``near``, the blob whose area is closest to this (in log ratio) wins instead of the
        largest.
    diff : ndarray (h, w) uint8, optional
        The whole frame's background difference: the candidates are then ranked by
        :func:`fish_likeness` (``near``, ``prefer_area`` and ``length`` as its terms).
    length : float, optional
        The fish's running median length (px), for the distance term.
    gate : float, optional
        With ``near``, contours whose centroid lies farther from it (px) are not candidates (another
        fish, while this one was tracked a moment ago).

    Returns
    -------
    Blob
        Falsy with a reason when no contour fits.
    """
    if min_area > max_area:
        raise ValueError(f"min_area {min_area} > max_area {max_area}")
    h, w = frame_shape[:2]
    if region is None:
        region = (0, 0, w, h)
    min_len = max(3, int(2.0 * math.sqrt(math.pi * max(min_area, 1.0)) * 0.5))
    best = None
    best_key = None
    n = 0
    ranked = []
    for c in contours:
        if len(c) < min_len:
            continue
        oriented = cv2.contourArea(c, oriented=True)
        area = abs(oriented) + 0.5 * len(c)
        if area < min_area or area > max_area:
            continue
        m = cv2.moments(c)
        m00 = m["m00"]
        if m00 > 0:
            cen = np.array((m["m10"] / m00, m["m01"] / m00))
        else:
            cen = c.reshape(-1, 2).mean(axis=0).astype(float)
        if gate is not None and near is not None and math.hypot(float(cen[0]) - float(near[0]), float(cen[1]) - float(near[1])) > gate:
            continue
        n += 1
        if diff is not None:
            x, y, bw, bh = cv2.boundingRect(c)
            mask = np.zeros((bh, bw), np.uint8)
            cv2.drawContours(mask, [c], -1, 255, -1, offset=(-x, -y))
            contrast = cv2.mean(diff[y : y + bh, x : x + bw], mask=mask)[0]
            edge = x <= 0 or y <= 0 or x + bw >= w or y + bh >= h
            ranked.append(((c, area, oriented, cen), area, elongation(m), contrast, edge))
            continue
        if near is not None:
            key = math.hypot(float(cen[0]) - float(near[0]), float(cen[1]) - float(near[1]))
        elif prefer_area:
            key = abs(np.log(area / prefer_area))
        else:
            key = -area
        if best_key is None or key < best_key:
            best, best_key = (c, area, oriented, cen), key
    if ranked:
        top = max(r[3] for r in ranked)
        for cand, area, elong, contrast, edge in ranked:
            dist = None if near is None else math.hypot(float(cand[3][0]) - float(near[0]), float(cand[3][1]) - float(near[1]))
            key = -fish_likeness(area, elong, contrast, top, edge, dist, length, prefer_area)
            if best_key is None or key < best_key:
                best, best_key = cand, key
    if best is None:
        return Blob(False, reason=f"no blob with area in [{min_area:.0f}, {max_area:.0f}] px^2", candidates=0)
    c, area, oriented, cen = best
    pts = c.reshape(-1, 2)
    x, y, bw, bh = cv2.boundingRect(c)
    box = (x, y, x + bw, y + bh)
    touches_edge = x <= 0 or y <= 0 or x + bw >= w or y + bh >= h
    rx0, ry0, rx1, ry1 = region
    touches_roi = (x <= rx0 and rx0 > 0) or (y <= ry0 and ry0 > 0) or (x + bw >= rx1 and rx1 < w) or (y + bh >= ry1 and ry1 < h)
    return Blob(True, contour=pts, area=float(area), oriented_area=float(oriented), centroid=cen, box=box, touches_edge=bool(touches_edge),
                touches_roi=bool(touches_roi), candidates=n)


def core_glance(mask, radius, min_fraction=0.1):
    """Whether a blob may have another core than its largest, and where its largest core lies (cheap).

    :func:`without_foreign_cores`'s test on the mask shrunk so that ``radius`` is at least 3 of its
    pixels, with contours instead of labels: most frames have a single core, and this is what they cost.

    Parameters
    ----------
    mask : ndarray (h, w) uint8
        The blob, 255 on a zero background (other blobs in it count too).
    radius, min_fraction : float
        As :func:`without_foreign_cores`'s.

    Returns
    -------
    (bool, ndarray (2,) or None)
        Another core of at least ``min_fraction`` of the largest; the largest core's centre (x, y, mask
        pixels; None without a core).
    """
    s = max(1, int(radius // 3))
    small = mask
    if s > 1:
        h, w = mask.shape[0] // s, mask.shape[1] // s  # whole blocks: OpenCV's fast integer-factor path
        small = cv2.resize(mask[: h * s, : w * s], (w, h), interpolation=cv2.INTER_AREA) if h and w else mask[:0, :0]
        small = cv2.threshold(small, 127, 255, cv2.THRESH_BINARY)[1] if small.size else small
    if small.size == 0:
        return False, None
    dist = cv2.distanceTransform(cv2.copyMakeBorder(small, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0), cv2.DIST_L2, 3)
    cores, _ = cv2.findContours(cv2.threshold(dist, radius / s, 1, cv2.THRESH_BINARY)[1].astype(np.uint8), cv2.RETR_EXTERNAL,
                                cv2.CHAIN_APPROX_SIMPLE)
    if not cores:
        return False, None
    several = False
    top = cores[0]
    if len(cores) > 1:
        areas = sorted(((cv2.contourArea(c) + 0.5 * len(c) + 1.0, k) for k, c in enumerate(cores)), reverse=True)
        top, several = cores[areas[0][1]], areas[1][0] >= min_fraction * areas[0][0]
    m = cv2.moments(top)
    if m["m00"] > 0:
        cx, cy = m["m10"] / m["m00"], m["m01"] / m["m00"]
    else:
        cx, cy = (float(v) for v in top.reshape(-1, 2).mean(axis=0))
    # a shrunk pixel i (after the pad) covers mask pixels (i - 1) * s .. i * s - 1
    return several, np.array(((cx - 1.0) * s + 0.5 * (s - 1), (cy - 1.0) * s + 0.5 * (s - 1)))


def without_foreign_cores(mask, radius, min_fraction=0.1, near=None):
    """A blob's mask without the parts that are a separate body joined to it (debris touching the tail).

    The blob's cores are where it is wider than ``2 * radius`` (its pixels farther than ``radius`` from the
    background); the fish is the largest core, or the one whose centre is nearest ``near`` (where the
    fish's core was: two fish touching), and a thin tail or fin joins it without a core of its own. Every other core of at least
    ``min_fraction`` of the largest is another body that touches the fish:
    its opening (the core grown back by ``radius``) is cleared, and what stays joined to the fish's core is
    kept; unless the cut leaves another sizeable part (the fish's tail running on across the other body).

    Parameters
    ----------
    mask : ndarray (h, w) uint8
        The blob, 255 on a zero background (one blob; a zero border of a pixel is not needed).
    radius : float
        Half the width below which a part is not a core (px, > 0): about the fish's mean half width.
    min_fraction : float
        Smallest core, as a fraction of the largest, that is cleared.
    near : array_like (2,), optional
        Where the fish's core is expected (x, y, mask pixels).

    Returns
    -------
    (ndarray (h, w) uint8, ndarray (k, 2), ndarray (2,)) or None
        The fish's part of the mask (255 inside), the centres (x, y, mask pixels) of the bodies cut away
        and of the fish's core; None when the blob has a single core or the cut would cut off part of the
        fish.
    """
    if mask.ndim != 2 or mask.dtype != np.uint8:
        raise ValueError(f"mask must be a 2-D uint8 array, got {mask.shape} {mask.dtype}")
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius}")
    padded = cv2.copyMakeBorder(mask, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, 3)
    cores = (dist > radius).astype(np.uint8)
    n, labels, stats, centres = cv2.connectedComponentsWithStats(cores, connectivity=8)
    if n <= 2:
        return None
    areas = stats[1:, cv2.CC_STAT_AREA]
    big = [k + 1 for k, a in enumerate(areas.tolist()) if a >= min_fraction * areas.max()]
    fish = 1 + int(np.argmax(areas))
    if near is not None:
        fish = min(big, key=lambda k: math.hypot(centres[k][0] - 1.0 - float(near[0]), centres[k][1] - 1.0 - float(near[1])))
    foreign = [k for k in big if k != fish]
    if not foreign:
        return None
    # the opening of each foreign core: the pixels of the blob within radius of it
    near = np.isin(labels, foreign).astype(np.uint8)
    grown = cv2.distanceTransform(1 - near, cv2.DIST_L2, 3) <= radius + 1.0
    rest = (padded > 0) & ~grown
    n, parts, stats, _ = cv2.connectedComponentsWithStats(rest.astype(np.uint8), connectivity=8)
    votes = np.bincount(parts[labels == fish], minlength=n)[1:]
    if votes.sum() == 0:
        return None
    kept = int(votes.argmax()) + 1
    if any(k != kept and a >= 2.0 * radius * radius for k, a in enumerate(stats[:, cv2.CC_STAT_AREA].tolist()) if k):
        # the fish runs on beyond the other body (its tail across debris): the cut would lose that part
        return None
    keep = parts == kept
    return keep[1:-1, 1:-1].astype(np.uint8) * 255, centres[foreign] - 1.0, centres[fish] - 1.0


def expand_box(box, margin, frame_shape):
    """A box grown by ``margin`` px on every side and clipped to the frame, (x0, y0, x1, y1) ints."""
    h, w = frame_shape[:2]
    x0, y0, x1, y1 = box
    m = float(margin)
    return (max(0, math.floor(float(x0) - m)), max(0, math.floor(float(y0) - m)),
            min(w, math.ceil(float(x1) + m)), min(h, math.ceil(float(y1) + m)))
