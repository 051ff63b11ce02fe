"""Where the fish is, cheaply, for ``[record] mode = "roi"``: a box to crop every frame to.

:class:`CropFinder` looks at every 4th pixel of every 4th row (a few tens of thousands of pixels at
1280x1024): the difference from a background that is the brightest value seen at each pixel (for a dark
fish, ``[tracker] polarity``; the darkest for a bright one), slowly following the scene, so the place
the fish left is background again at once; a threshold above the sensor noise; the blob with the most
contrast and the pieces near it (fins apart from the body). The crop is centred on them and kept inside
the frame. When there is no blob, or it does not fit in the crop with a margin, the crop is *lost* (the
recorder then stores a whole frame, at most one every 0.1 s). A fish resting for longer than about
``FOLLOW_S`` fades into the background and its crop is lost the same way; nothing is lost from the
recording, it only takes more disk. Coordinates: pixels, x right, y down, the crop's top-left
pixel.
"""

from __future__ import annotations

import math

import numpy as np

STEP = 4
FOLLOW_S = 10.0  # time constant with which the background follows the scene getting darker (brighter)


class CropFinder:
    """The fish's crop in each frame, or None when it is lost.

    Parameters
    ----------
    shape : (h, w)
        Frame shape.
    crop : (h, w)
        Crop size (at most the frame's).
    fps : float
        Frame rate, for the background's time constant.
    polarity : str
        ``dark`` (a dark fish on a bright tank: the background is the brightest value seen) or ``bright``.
    """

    def __init__(self, shape: tuple, crop: tuple, fps: float, polarity: str = "dark"):
        self.shape = (int(shape[0]), int(shape[1]))
        self.crop = (min(int(crop[0]), self.shape[0]), min(int(crop[1]), self.shape[1]))
        if not fps > 0:
            raise ValueError(f"fps: expected > 0, got {fps!r}")
        if polarity not in ("dark", "bright"):
            raise ValueError(f"polarity: expected dark or bright, got {polarity!r}")
        self.polarity = polarity
        self.alpha = 1.0 - math.exp(-1.0 / (fps * FOLLOW_S))
        self.reset()

    def reset(self) -> None:
        self.background = None
        self.threshold = None
        self.last = None  # the last crop found: (x, y)

    def find(self, pixels: np.ndarray):
        """The crop's top-left pixel (x, y) for this frame, or None when the fish is not in one crop."""
        import cv2

        small = pixels[::STEP, ::STEP].astype(np.float32)
        if self.background is None:
            self.background = small
            return None
        if self.threshold is None:  # the second frame: noise from its difference, contrast from the scene
            sigma = 1.4826 * float(np.median(cv2.absdiff(small, self.background))) / math.sqrt(2.0)
            lo, hi = np.percentile(self.background, [1, 99])
            self.threshold = max(8.0 * sigma, 0.08 * float(hi - lo), 1.0)
        bg = self.background
        if self.polarity == "dark":  # the brightest seen, following a darkening scene slowly
            cv2.max(bg, small, dst=bg)
            diff = cv2.subtract(bg, small)
        else:
            cv2.min(bg, small, dst=bg)
            diff = cv2.subtract(small, bg)
        cv2.accumulateWeighted(small, bg, self.alpha)
        mask = (diff > self.threshold).astype(np.uint8)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        rects = np.array([cv2.boundingRect(c) for c in contours]).reshape(-1, 4)  # x, y, w, h in small pixels
        rects = rects[rects[:, 2] * rects[:, 3] >= 4]
        if not len(rects):
            return None
        # the fish: the blob with the most contrast in it (a paler distractor or reflection loses)
        score = [float(diff[y:y + h, x:x + w].sum()) for x, y, w, h in rects]
        big = rects[int(np.argmax(score))]
        ch, cw = self.crop[0] / STEP, self.crop[1] / STEP
        cx, cy = big[0] + big[2] / 2, big[1] + big[3] / 2
        near = rects[(np.abs(rects[:, 0] + rects[:, 2] / 2 - cx) < cw / 2) & (np.abs(rects[:, 1] + rects[:, 3] / 2 - cy) < ch / 2)]
        x0, y0 = near[:, 0].min(), near[:, 1].min()  # the fish's pieces (fins apart from the body) together
        x1, y1 = (near[:, 0] + near[:, 2]).max(), (near[:, 1] + near[:, 3]).max()
        if x1 - x0 + 2 > cw or y1 - y0 + 2 > ch:
            return None
        ch, cw = self.crop
        x = int(np.clip((x0 + x1) * STEP // 2 - cw // 2, 0, self.shape[1] - cw))
        y = int(np.clip((y0 + y1) * STEP // 2 - ch // 2, 0, self.shape[0] - ch))
        self.last = (x, y)
        return self.last
