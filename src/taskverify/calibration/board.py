"""The checkerboard: its geometry, its picture, and its inner corners found in an image.

A board of ``cols x rows`` *inner* corners (OpenCV's ``patternSize``) has
``(cols + 1) x (rows + 1)`` squares of side ``square`` metres. Its frame (docs/own-cameras.md
shows a picture):

* origin: the inner corner next to a black corner square, chosen so that the axes below
  both run into the board;
* x: along the first row of ``cols`` corners;
* y: across the rows; z: out of the printed face (x, y, z right-handed);
* inner corner ``(i, j)`` at ``(i * square, j * square, 0)``.

OpenCV's ``findChessboardCorners`` may return the corners starting from any end of the
board; :func:`find_corners` puts them into this one order from what the image shows (the
colour of the corner square, and which side of the board faces the camera), so that every
camera names the same corner first. That needs a board whose 180-degree turn is told apart
by its colours: ``cols + rows`` odd (one count odd, one even, e.g. 9 x 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from taskverify.errors import InputError

MAX_CORNERS = 40  # per side; more is not a board that fits a camera's view


@dataclass(frozen=True)
class Board:
    """A checkerboard: ``cols x rows`` inner corners, squares of ``square`` metres."""

    cols: int
    rows: int
    square: float

    def __post_init__(self) -> None:
        for name in ("cols", "rows"):
            v = getattr(self, name)
            if not 2 <= v <= MAX_CORNERS:
                raise InputError("--board", f"{name} must be in [2, {MAX_CORNERS}], got {v}")
        if (self.cols + self.rows) % 2 == 0:
            raise InputError(
                "--board",
                f"{self.cols}x{self.rows} inner corners looks the same turned half-way round; "
                "use one odd and one even count (e.g. 9x6) so that every camera finds the "
                "same corner first",
            )
        if not 1e-3 <= self.square <= 1.0:
            raise InputError("--square", f"must be in [0.001, 1] metres, got {self.square}")

    @classmethod
    def parse(cls, text: str, square: float) -> Board:
        """``"9x6"`` -> ``Board(9, 6, square)``; InputError naming ``--board``."""
        cols, sep, rows = text.lower().partition("x")
        if not sep or not cols.isdigit() or not rows.isdigit():
            raise InputError("--board", f"expected COLSxROWS inner corners, e.g. 9x6, got {text!r}")
        return cls(int(cols), int(rows), float(square))

    @property
    def object_points(self) -> np.ndarray:
        """Inner corners in the board frame, shape (rows * cols, 3), row by row, metres."""
        j, i = np.mgrid[0 : self.rows, 0 : self.cols]
        pts = np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], axis=1)
        return pts * self.square

    @property
    def outline(self) -> np.ndarray:
        """The board's outer corners (squares only, no margin) in its frame, (4, 3) metres."""
        s = self.square
        x0, y0, x1, y1 = -s, -s, self.cols * s, self.rows * s
        return np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float)

    def image(self, px_per_square: int = 64, margin: int = 1) -> np.ndarray:
        """The printed board as seen from the front: RGB uint8, ``(rows + 1 + 2 margin)``
        squares high and ``(cols + 1 + 2 margin)`` wide of ``px_per_square`` pixels, with a
        white margin of ``margin`` squares. Image columns run along board x, image rows
        along -y: the bottom-left square (board coordinates ``(-s, -s)`` to ``(0, 0)``)
        is black."""
        p = int(px_per_square)
        # square (a, b) spans x in [(a - 1) s, a s], y in [(b - 1) s, b s]; black: a + b even
        white = (np.add.outer(np.arange(self.rows + 1), np.arange(self.cols + 1)) % 2).astype(bool)
        img = np.where(white[::-1], 255, 0).astype(np.uint8)
        img = np.pad(img, margin, constant_values=255)
        img = np.repeat(np.repeat(img, p, axis=0), p, axis=1)
        return np.repeat(img[..., None], 3, axis=2)


def _subpix_window(grid: np.ndarray) -> int:
    """Half-size of cornerSubPix's window: a third of the nearest corner spacing, so the
    window never reaches the next corner."""
    d = min(
        np.linalg.norm(np.diff(grid, axis=1), axis=-1).min(),
        np.linalg.norm(np.diff(grid, axis=0), axis=-1).min(),
    )
    return int(np.clip(d / 3.0, 2, 11))


def _canonical(grid: np.ndarray, gray: np.ndarray) -> np.ndarray | None:
    """``grid`` (rows, cols, 2) in the board frame's order, or None when no ordering both
    faces the camera and starts next to a black corner square."""
    import cv2

    rows, cols = grid.shape[:2]
    j, i = np.mgrid[0:rows, 0:cols]
    ij = np.stack([i.ravel(), j.ravel()], axis=1).astype(np.float64)
    for flip_i in (False, True):
        for flip_j in (False, True):
            g = grid[:: -1 if flip_j else 1, :: -1 if flip_i else 1]
            a, b = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
            if a[0] * b[1] - a[1] * b[0] >= 0:  # seen from behind: x, y clockwise on screen
                continue
            H, _ = cv2.findHomography(ij, g.reshape(-1, 2).astype(np.float64))
            if H is None:
                continue
            # the corner square (outside corner 0) against its neighbour along -y
            probe = cv2.perspectiveTransform(np.array([[[-0.5, -0.5], [0.5, -0.5]]]), H)[0]
            r = max(1, int(0.15 * np.linalg.norm(a)))
            vals = []
            for x, y in probe:
                x, y = int(round(x)), int(round(y))
                patch = gray[max(0, y - r) : y + r + 1, max(0, x - r) : x + r + 1]
                vals.append(float(patch.mean()) if patch.size else np.nan)
            if vals[0] < vals[1]:
                return g
    return None


def find_corners(image: np.ndarray, board: Board) -> np.ndarray | None:
    """The board's inner corners in ``image``, in the board frame's order.

    Parameters
    ----------
    image : array, (H, W, 3) or (H, W) uint8
    board : Board

    Returns
    -------
    array, shape (rows * cols, 2), float64 pixels (row by row, as
    :attr:`Board.object_points`), or None where the whole board is not found or its
    orientation cannot be told.
    """
    import cv2

    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, (board.cols, board.rows), flags=flags)
    if not found:
        return None
    grid = corners.reshape(board.rows, board.cols, 2).astype(np.float64)
    w = _subpix_window(grid)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    refined = cv2.cornerSubPix(gray, corners.astype(np.float32), (w, w), (-1, -1), criteria)
    grid = refined.reshape(board.rows, board.cols, 2).astype(np.float64)
    g = _canonical(grid, gray)
    return None if g is None else np.ascontiguousarray(g.reshape(-1, 2))
