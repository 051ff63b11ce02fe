"""A printed ChArUco board: drawing it, finding it in camera images, and calibrating the camera from it.

The board (OpenCV's ``cv2.aruco.CharucoBoard``) is a chessboard of ``squares`` (columns, rows) whose
white squares hold ArUco markers, so every inner corner is identified even when the board is partly
hidden. Board millimetres: origin at the board's outer top-left corner (as drawn), x along the columns,
y down the rows. Laid on the tank floor with its top-left corner at ``origin_mm`` of the tank, board
(u, v) mm is tank (u, v) + origin_mm: the board's axes are the tank's.

Image pixels: x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: the ArUco dictionary of every board this rig draws
DICTIONARY = cv2.aruco.DICT_5X5_100
#: marker side as a fraction of the square's
MARKER_FRACTION = 0.75
#: views of the board that a lens-distortion fit needs
MIN_LENS_VIEWS = 5


@dataclass(frozen=True)
class Board:
    """A ChArUco board: ``squares`` (columns, rows) of ``square_mm``, markers ``marker_mm``."""

    squares: tuple = (9, 6)
    square_mm: float = 25.4
    marker_mm: float = 25.4 * MARKER_FRACTION

    def __post_init__(self):
        cols, rows = self.squares
        if cols < 3 or rows < 3 or cols * rows // 2 > 100:
            raise ValueError(f"squares: expected 3x3 to 100 markers' worth, got {cols}x{rows}")
        if not (0 < self.marker_mm < self.square_mm):
            raise ValueError(f"marker_mm: expected between 0 and square_mm ({self.square_mm}), got {self.marker_mm}")

    @classmethod
    def at_dpi(cls, squares=(9, 6), square_mm: float = 25.4, dpi: float = 300.0) -> "Board":
        """The board as :func:`draw` prints it at ``dpi``: squares of a whole number of pixels, so the
        printed square is ``round(square_mm * dpi / 25.4)`` px, ``px * 25.4 / dpi`` mm."""
        px = square_px(square_mm, dpi)
        return cls(tuple(squares), px * 25.4 / dpi, marker_px(px) * 25.4 / dpi)

    @property
    def size_mm(self) -> tuple:
        return (self.squares[0] * self.square_mm, self.squares[1] * self.square_mm)

    def cv(self):
        dictionary = cv2.aruco.getPredefinedDictionary(DICTIONARY)
        return cv2.aruco.CharucoBoard(tuple(int(v) for v in self.squares), float(self.square_mm), float(self.marker_mm), dictionary)


def square_px(square_mm: float, dpi: float) -> int:
    return max(8, int(round(square_mm * dpi / 25.4)))


def marker_px(square: int) -> int:
    # the same parity as the square, so the marker sits centred on whole pixels
    m = int(round(square * MARKER_FRACTION))
    return m if (square - m) % 2 == 0 else m - 1


def draw(squares=(9, 6), square_mm: float = 25.4, dpi: float = 300.0) -> tuple[np.ndarray, Board]:
    """The board image at ``dpi`` (uint8, white margin of one square) and the :class:`Board` it shows.

    Board pixel (u, v) from the top-left of the board's first square is (u, v) * 25.4 / dpi mm.
    """
    sq = square_px(square_mm, dpi)
    board = Board.at_dpi(squares, square_mm, dpi)
    cols, rows = board.squares
    image = board.cv().generateImage((cols * sq, rows * sq), marginSize=0, borderBits=1)
    return cv2.copyMakeBorder(image, sq, sq, sq, sq, cv2.BORDER_CONSTANT, value=255), board


@dataclass
class View:
    """One image's board corners: image px (n, 2) and board mm (n, 2), with the corner ids (n,)."""

    px: np.ndarray
    mm: np.ndarray
    ids: np.ndarray
    image_size: tuple

    def __bool__(self):
        return len(self.ids) >= 4


def detect(image: np.ndarray, board: Board) -> View:
    """The board's inner corners found in a grey (or colour) image; falsy when fewer than 4 were found."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if grey.dtype != np.uint8:
        grey = cv2.normalize(grey, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    size = (grey.shape[1], grey.shape[0])
    detector = cv2.aruco.CharucoDetector(board.cv())
    corners, ids, _, _ = detector.detectBoard(grey)
    if corners is None or ids is None or len(ids) < 4:
        return View(np.empty((0, 2)), np.empty((0, 2)), np.empty(0, int), size)
    corners = cv2.cornerSubPix(grey, corners.astype(np.float32), (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4))
    obj = board.cv().getChessboardCorners()
    ids = ids.ravel().astype(int)
    return View(corners.reshape(-1, 2).astype(float), obj[ids, :2].astype(float), ids, size)


@dataclass
class LensFit:
    """The camera's lens from several views: camera matrix (3, 3), distortion (5,), RMS error (px)."""

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    rms_px: float


def fit_lens(views: list[View]) -> LensFit:
    """``cv2.calibrateCamera`` over ``views`` (at least :data:`MIN_LENS_VIEWS`, each with >= 6 corners)."""
    usable = [v for v in views if len(v.ids) >= 6]
    if len(usable) < MIN_LENS_VIEWS:
        raise ValueError(f"lens distortion needs {MIN_LENS_VIEWS} views of the board with 6 or more corners each, got {len(usable)}")
    obj = [np.c_[v.mm, np.zeros(len(v.mm))].astype(np.float32) for v in usable]
    img = [v.px.astype(np.float32).reshape(-1, 1, 2) for v in usable]
    rms, k, d, _, _ = cv2.calibrateCamera(obj, img, usable[0].image_size, None, None)
    return LensFit(k, d.ravel()[:5] if d.size >= 5 else np.r_[d.ravel(), np.zeros(5 - d.size)], float(rms))
