"""Finding the shelf's checkerboards in a color image: corners, their order, their board.

Each board's pattern is searched in the whole gray image (OpenCV ``findChessboardCorners``); the
strip boards' 9 mm squares are too small for the detector's whole-image binarization among the
bins' dark openings, so the boards not found there are searched again in crops around the bright
board plates (:func:`detect_in_plate_crops`), where the adaptive threshold's window fits the
board. Corners are refined to sub-pixel accuracy (``cornerSubPix``) and their order is fixed from
the image itself: the square diagonally outside the first corner is black on every board and the
one outside the last corner is white. A detection of a board whose plate extends at least a
square beyond its squares along a row is kept only when the image is plate-bright there
(:func:`board_ends_on_plate`): a smaller pattern found inside a larger board (or a board cut by
the image border) fails this check, so every kept detection names its board.

:func:`shelfpick.perception.checkerboard_localization.detect_boards` combines the two searches
as its config says.
"""

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np

from shelfpick.models.shelf import CHECKERBOARD, CheckerboardSpec


def to_gray(color: np.ndarray) -> np.ndarray:
    """(H, W) uint8 gray image of an (H, W, 3|4) uint8 RGB(A) or (H, W) uint8 image."""
    color = np.asarray(color)
    if color.dtype != np.uint8:
        raise ValueError(f"color image must be uint8, got dtype {color.dtype}")
    if color.ndim == 2:
        return color
    if color.ndim != 3 or color.shape[2] not in (3, 4):
        raise ValueError(f"color image must be (H, W), (H, W, 3) or (H, W, 4), got {color.shape}")
    return cv2.cvtColor(np.ascontiguousarray(color[:, :, :3]), cv2.COLOR_RGB2GRAY)


_FIND_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE


def detect_corners(
    gray: np.ndarray,
    board: CheckerboardSpec = CHECKERBOARD,
    subpixel_window_px: int = 5,
) -> np.ndarray | None:
    """Finds ``board``'s inner corners in the whole image; (N, 2) float64 pixels or None.

    The order is made unambiguous (first corner at the board's black top-left square) by
    comparing the brightness of the squares diagonally outside the first and the last corner;
    a detection that fails :func:`board_ends_on_plate` is dropped.
    """
    # The fast check skips the costly search in images without this pattern's squares.
    found, corners = cv2.findChessboardCorners(
        gray, board.inner_corners, flags=_FIND_FLAGS | cv2.CALIB_CB_FAST_CHECK
    )
    if not found or corners is None:
        return None
    return _finish_corners(gray, corners.reshape(-1, 2), board, subpixel_window_px)


def _finish_corners(
    gray: np.ndarray, corners: np.ndarray, board: CheckerboardSpec, subpixel_window_px: int
) -> np.ndarray | None:
    """Sub-pixel refinement, corner order and the end check of one raw detection."""
    corners = np.asarray(corners, dtype=np.float32).reshape(-1, 2)
    cols, rows = board.inner_corners
    grid = corners.reshape(rows, cols, 2)
    # Keep the sub-pixel window inside one square: it must not reach the next corner.
    spacing_px = min(
        np.min(np.linalg.norm(np.diff(grid, axis=1), axis=2)),
        np.min(np.linalg.norm(np.diff(grid, axis=0), axis=2)),
    )
    window = int(max(1, min(subpixel_window_px, np.floor(spacing_px / 2 - 1))))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    refined = cv2.cornerSubPix(
        gray, corners.reshape(-1, 1, 2), (window, window), (-1, -1), criteria
    ).reshape(-1, 2)
    corners = refined.astype(np.float64)
    if _outside_square_brightness(gray, corners, cols, first=True) > _outside_square_brightness(
        gray, corners, cols, first=False
    ):
        corners = corners[::-1].copy()
    if not board_ends_on_plate(gray, corners, board):
        return None
    return corners


def _outside_square_brightness(gray, corners, cols: int, first: bool) -> float:
    """Mean gray level around the center of the square diagonally outside an end corner."""
    if first:
        corner, along_row, along_column = corners[0], corners[1], corners[cols]
    else:
        corner, along_row, along_column = corners[-1], corners[-2], corners[-1 - cols]
    center = corner - 0.5 * (along_row - corner) - 0.5 * (along_column - corner)
    half = max(1, int(0.15 * min(np.linalg.norm(along_row - corner),
                                 np.linalg.norm(along_column - corner))))
    u, v = int(round(center[0])), int(round(center[1]))
    height, width = gray.shape
    rows = slice(max(0, v - half), min(height, v + half + 1))
    columns = slice(max(0, u - half), min(width, u + half + 1))
    patch = gray[rows, columns]
    if patch.size == 0:
        return float("nan")
    return float(patch.mean())


def _patch_mean(gray: np.ndarray, center: np.ndarray, half: int) -> float:
    u, v = int(round(center[0])), int(round(center[1]))
    height, width = gray.shape
    if not (half <= u < width - half and half <= v < height - half):
        return float("nan")
    return float(gray[v - half : v + half + 1, u - half : u + half + 1].mean())


def board_ends_on_plate(gray: np.ndarray, corners: np.ndarray, board: CheckerboardSpec) -> bool:
    """Whether the image is plate-bright beyond both ends of every row of squares.

    Checked only for boards whose plate margin along a row is at least one square (the strip
    boards); there the middle of the first square-sized cell beyond the board's edge lies on the
    plate. A smaller pattern found inside a larger board sees squares there instead (half of
    them black), and a board cut by the image border has no pixels there: both fail.

    Args:
        gray: (H, W) uint8 image.
        corners: (N, 2) corners of ``board`` in OpenCV order.
        board: The board they belong to.
    """
    if board.margin_m[0] < board.square_size_m:
        return True
    cols, rows = board.inner_corners
    grid = np.asarray(corners, dtype=float).reshape(rows, cols, 2)
    # Black and white levels from the board's own squares (the ones straddling each row's end).
    levels = []
    for end_column, inward in ((0, 1), (cols - 1, -1)):
        column = grid[:, end_column]
        step_along_row = column - grid[:, end_column + inward]  # one square, outward
        step_down = np.diff(column, axis=0)
        # Square-row centers on the end column: between corner rows, and half a row outside.
        centers = np.vstack([
            column[0] - 0.5 * step_down[0],
            (column[:-1] + column[1:]) / 2,
            column[-1] + 0.5 * step_down[-1],
        ])
        steps = np.vstack([step_along_row[0], (step_along_row[:-1] + step_along_row[1:]) / 2,
                           step_along_row[-1]])
        half = max(1, int(0.15 * min(np.min(np.linalg.norm(steps, axis=1)),
                                     np.min(np.linalg.norm(step_down, axis=1)))))
        pairs = list(zip(centers, steps, strict=True))
        inside = [_patch_mean(gray, center + 0.5 * step, half) for center, step in pairs]
        outside = [_patch_mean(gray, center + 1.5 * step, half) for center, step in pairs]
        levels.append((inside, outside))
    inside_all = np.array([value for inside, _ in levels for value in inside])
    outside_all = np.array([value for _, outside in levels for value in outside])
    if not (np.all(np.isfinite(inside_all)) and np.all(np.isfinite(outside_all))):
        return False
    # The border squares alternate black and white down a column.
    threshold = (inside_all.min() + inside_all.max()) / 2
    return bool(np.all(outside_all > threshold))


def plate_crops(
    gray: np.ndarray, brightness_fraction: float = 0.96
) -> list[tuple[int, int, np.ndarray]]:
    """Crops around locally brightest blobs (board plate candidates).

    A pixel is plate-bright when it is at least ``brightness_fraction`` of the brightest pixel
    within an eighth of the image width: the white plates outshine the painted trim around them
    whatever the lighting of that part of the image.

    Returns:
        A list of ``(x0, y0, crop)``: the crop's offset in the image and the crop itself.
    """
    height, width = gray.shape
    window = max(3, (width // 8) | 1)
    local_max = cv2.dilate(gray, np.ones((window, window), np.uint8))
    bright = (gray.astype(np.float32) >= brightness_fraction * local_max) & (gray >= 64)
    # Close over the black squares so a plate is one blob.
    bright = cv2.morphologyEx(bright.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((7, 7), np.uint8))
    count, _, stats, _ = cv2.connectedComponentsWithStats(bright, connectivity=8)
    crops = []
    for x, y, w, h, area in stats[1:count]:
        # A board needs a few pixels per square; long trim strips and big surfaces are no plates.
        if w < 20 or h < 12 or area < 150 or w > 8 * h or h > 8 * w or area > 0.1 * gray.size:
            continue
        # A board's black squares cover about 40 % of its plate's box; plain bright surfaces
        # have none (this skips most candidates before any costly pattern search).
        box = gray[y : y + h, x : x + w].astype(np.float32)
        dark_fraction = np.mean(box < 0.5 * local_max[y : y + h, x : x + w])
        if not 0.15 <= dark_fraction <= 0.65:
            continue
        pad = max(4, int(min(w, h)) // 4)
        x0, y0 = max(0, x - pad), max(0, y - pad)
        x1, y1 = min(width, x + w + pad), min(height, y + h + pad)
        crops.append((int(x0), int(y0), gray[y0:y1, x0:x1]))
    return crops


@dataclasses.dataclass(frozen=True)
class BoardDetection:
    """One identified board in an image.

    Attributes:
        board: The board.
        corners_px: (N, 2) sub-pixel corners in OpenCV order.
    """

    board: CheckerboardSpec
    corners_px: np.ndarray


def _plate_aspect(board: CheckerboardSpec) -> float:
    width_m, height_m = board.board_size_m
    return (width_m + 2 * board.margin_m[0]) / (height_m + 2 * board.margin_m[1])


def _aspect_fits(board: CheckerboardSpec, crop_aspect: float) -> bool:
    """Whether a crop's width / height could hold the board's plate (foreshortened <= 2x)."""
    return 0.5 * _plate_aspect(board) <= crop_aspect <= 2.0 * _plate_aspect(board)


def detect_in_plate_crops(
    gray: np.ndarray,
    boards: Sequence[CheckerboardSpec],
    subpixel_window_px: int = 5,
    brightness_fraction: float = 0.96,
) -> dict[str, np.ndarray]:
    """Searches ``boards`` in the crops of :func:`plate_crops`; each board found at most once.

    Returns:
        The (N, 2) corners of each board found, by board name.
    """
    found: dict[str, np.ndarray] = {}
    for x0, y0, crop in plate_crops(gray, brightness_fraction):
        crop_aspect = crop.shape[1] / crop.shape[0]
        # The board whose plate is shaped most like the crop first (a wrong pattern costs
        # a failed search; one found inside a larger board fails the end check).
        for board in sorted(boards, key=lambda b: abs(np.log(crop_aspect / _plate_aspect(b)))):
            if board.name in found or not _aspect_fits(board, crop_aspect):
                continue
            ok, corners = cv2.findChessboardCorners(crop, board.inner_corners, flags=_FIND_FLAGS)
            if not ok or corners is None:
                continue
            corners = corners.reshape(-1, 2) + np.array([x0, y0], dtype=np.float32)
            corners = _finish_corners(gray, corners, board, subpixel_window_px)
            if corners is not None:
                found[board.name] = corners
                break
    return found
