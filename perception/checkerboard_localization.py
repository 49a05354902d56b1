"""Shelf localization from the checkerboards on the shelf's front face: detect, PnP, refine.

The shelf carries several boards (``models/shelf.py`` ``CHECKERBOARDS``): the large one on the
base and small strip boards on the front strips between rows, each with a distinct inner-corner
count, all in one plane. Pipeline for one RGB-D frame (``localize_shelf``):

1. **Detect** every board (``detect_boards``). Each board's pattern is searched in the whole gray
   image (OpenCV ``findChessboardCorners``); the strip boards' 9 mm squares are too small for
   the detector's whole-image binarization among the bins' dark openings, so the boards not
   found there are searched again in crops around the bright board plates, where the adaptive
   threshold's window fits the board. Corners are refined to sub-pixel accuracy
   (``cornerSubPix``) and their order is fixed from the image itself: the square diagonally
   outside the first corner is black on every board and the one outside the last corner is
   white. A detection of a board whose plate extends at least a square beyond its squares along
   a row is kept only when the image is plate-bright there: a smaller pattern found inside a
   larger board (or a board cut by the image border) fails this check, so every kept detection
   names its board.
2. **PnP** on all identified corners at once (``solve_shelf_pose``): the boards are coplanar, so
   ``solvePnP`` (iterative, from an IPPE start) in a plane frame P at the found corners' centroid
   gives ``X_CP`` and so ``X_CShelf``. Its weakest direction is the distance along the line of
   sight.
3. **Depth refinement**: the depth pixels inside the found boards' corner polygons are
   back-projected and a plane is fitted to them (least squares after a median-distance outlier
   cut). The PnP pose is turned by the smallest rotation that aligns its plane normal with the
   measured one, and P's origin is slid along its viewing ray onto the plane, so its image
   position is kept and its depth comes from the sensor.

Then ``X_WShelf = X_WC X_CShelf``. Everything here is plain numpy/OpenCV; the Drake System in
``systems/shelf_localizer.py`` is a thin adapter.

Pixel convention: pixel centers at integer coordinates (OpenCV's, and
``shelfpick.perception.camera_model``'s, ``cx = W / 2 - 0.5`` for a centered principal point).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from shelfpick.models.shelf import CHECKERBOARD, CHECKERBOARDS, CheckerboardSpec
from shelfpick.perception.camera_model import CameraIntrinsics, check_depth_image, pixel_rays_C


@dataclasses.dataclass
class CheckerboardLocalizerConfig:
    """Settings of the checkerboard localization.

    Attributes:
        subpixel_window_px: Half size of ``cornerSubPix``'s search window; scaled down
            automatically when the board's squares are smaller than twice this.
        max_reprojection_error_px: A PnP whose RMS reprojection error exceeds this is rejected.
        refine_with_depth: Apply the depth-plane refinement.
        min_depth_points: Fewer valid depth pixels than this inside the board skip the
            refinement (the estimate is then PnP only; the status says so).
        plane_inlier_m: Depth points farther than this from the first plane fit are dropped
            before the second fit.
        polygon_shrink_px: The board polygon is shrunk by this many pixels before selecting
            depth pixels (keeps the board's edges and mixed pixels out).
        min_depth_m: Depth returns at or below this are ignored.
        max_depth_m: Depth returns beyond this are ignored.
        search_plate_crops: Search the boards not found in the whole image again in crops
            around the bright board plates (needed for the strip boards' small squares).
        whole_image_min_square_m: Boards with smaller squares are searched in the plate crops
            only: next to the bins' dark openings the whole-image search never finds the 9 mm
            strip boards at 640 x 480 and each try costs tens of milliseconds.
        plate_brightness_fraction: A pixel is plate-bright when its gray level is at least this
            fraction of the brightest one near it (the plates are the whitest surfaces).
    """

    subpixel_window_px: int = 5
    max_reprojection_error_px: float = 1.5
    refine_with_depth: bool = True
    min_depth_points: int = 50
    plane_inlier_m: float = 0.004
    polygon_shrink_px: float = 2.0
    min_depth_m: float = 0.1
    max_depth_m: float = 5.0
    search_plate_crops: bool = True
    plate_brightness_fraction: float = 0.96
    whole_image_min_square_m: float = 0.02

    def validate(self) -> None:
        """Raises ValueError naming the first bad field and value."""
        if int(self.subpixel_window_px) != self.subpixel_window_px or self.subpixel_window_px < 1:
            raise ValueError(
                f"CheckerboardLocalizerConfig.subpixel_window_px must be an integer >= 1, got "
                f"{self.subpixel_window_px}"
            )
        for field in ("max_reprojection_error_px", "plane_inlier_m"):
            value = getattr(self, field)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(
                    f"CheckerboardLocalizerConfig.{field} must be finite and > 0, got {value}"
                )
        if int(self.min_depth_points) != self.min_depth_points or self.min_depth_points < 3:
            raise ValueError(
                f"CheckerboardLocalizerConfig.min_depth_points must be an integer >= 3, got "
                f"{self.min_depth_points}"
            )
        if not (np.isfinite(self.polygon_shrink_px) and self.polygon_shrink_px >= 0):
            raise ValueError(
                f"CheckerboardLocalizerConfig.polygon_shrink_px must be finite and >= 0, got "
                f"{self.polygon_shrink_px}"
            )
        if not (0 <= self.min_depth_m < self.max_depth_m):
            raise ValueError(
                f"CheckerboardLocalizerConfig needs 0 <= min_depth_m < max_depth_m, got "
                f"{self.min_depth_m}, {self.max_depth_m}"
            )
        if not (0 < self.plate_brightness_fraction <= 1):
            raise ValueError(
                "CheckerboardLocalizerConfig.plate_brightness_fraction must be in (0, 1], got "
                f"{self.plate_brightness_fraction}"
            )


@dataclasses.dataclass
class LocalizationResult:
    """The outcome of one localization attempt.

    Attributes:
        visible: Whether at least one board was found and a pose estimated.
        reason: Why not, when not visible; what was done (``"pnp+depth"`` or
            ``"pnp only: ..."``) when visible.
        X_CBoard: The pose of the first found board (in ``CHECKERBOARDS`` order) in the camera
            frame, or None.
        X_WShelf: The shelf pose in world, or None.
        corners_px: (N, 2) sub-pixel corners of the found boards, board after board (each in
            OpenCV order), or None.
        boards_found: Names of the boards whose corners entered the PnP.
        X_CShelf: The shelf pose in the camera frame, or None.
        reprojection_error_px: RMS reprojection error of the PnP pose (NaN when none).
        depth_points: Depth points used in the plane fit (0 when not refined).
        plane_rms_m: RMS distance of those points to the fitted plane (NaN when not refined).
        depth_correction_m: How far the refinement moved the board origin (NaN when not
            refined).
    """

    visible: bool
    reason: str
    X_CBoard: RigidTransform | None = None
    X_WShelf: RigidTransform | None = None
    corners_px: np.ndarray | None = None
    reprojection_error_px: float = float("nan")
    depth_points: int = 0
    plane_rms_m: float = float("nan")
    depth_correction_m: float = float("nan")
    boards_found: tuple[str, ...] = ()
    X_CShelf: RigidTransform | None = None


# Drake's VTK renderer draws the ray of camera-model pixel (u, v) at image pixel (u - 0.5, v - 0.5)
# in the integer-pixel-center convention that CameraInfo's ``center_x = W / 2 - 0.5`` and OpenCV
# use: measured here as a -0.50 +- 0.05 px mean residual of detected against projected corners at
# 320x240, 321x241 and 640x480 (OpenCV itself is unbiased on a supersampled synthetic board).
RENDERED_PIXEL_OFFSET_PX = -0.5


def rendered_image_intrinsics(intrinsics: CameraIntrinsics) -> CameraIntrinsics:
    """The intrinsics that Drake's VTK color/depth images actually follow.

    Returns ``intrinsics`` with the principal point moved by :data:`RENDERED_PIXEL_OFFSET_PX`;
    pass the result to :func:`localize_shelf` for images rendered by ``RgbdSensor`` (a real
    sensor's calibrated intrinsics need no change).
    """
    return dataclasses.replace(
        intrinsics,
        cx=intrinsics.cx + RENDERED_PIXEL_OFFSET_PX,
        cy=intrinsics.cy + RENDERED_PIXEL_OFFSET_PX,
    )


def board_points_Board(board: CheckerboardSpec = CHECKERBOARD) -> np.ndarray:
    """(N, 3) float64 inner corners in the board frame, OpenCV order (rows of x, y down)."""
    return board.corners_Board()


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


def detect_boards(
    gray: np.ndarray,
    boards: Sequence[CheckerboardSpec] = CHECKERBOARDS,
    config: CheckerboardLocalizerConfig | None = None,
) -> list[BoardDetection]:
    """Finds and identifies every board of ``boards`` visible as a whole in ``gray``.

    Returns:
        The detections in the order of ``boards`` (each board at most once).
    """
    config = config if config is not None else CheckerboardLocalizerConfig()
    found: dict[str, np.ndarray] = {}
    for board in boards:
        if board.square_size_m < config.whole_image_min_square_m:
            continue
        corners = detect_corners(gray, board, config.subpixel_window_px)
        if corners is not None:
            found[board.name] = corners
    missing = [board for board in boards if board.name not in found]
    if config.search_plate_crops and missing:
        for x0, y0, crop in plate_crops(gray, config.plate_brightness_fraction):
            crop_aspect = crop.shape[1] / crop.shape[0]
            # The board whose plate is shaped most like the crop first (a wrong pattern costs
            # a failed search; one found inside a larger board fails the end check).
            for board in sorted(missing, key=lambda b: abs(np.log(crop_aspect / _plate_aspect(b)))):
                if board.name in found or not _aspect_fits(board, crop_aspect):
                    continue
                ok, corners = cv2.findChessboardCorners(crop, board.inner_corners,
                                                        flags=_FIND_FLAGS)
                if not ok or corners is None:
                    continue
                corners = corners.reshape(-1, 2) + np.array([x0, y0], dtype=np.float32)
                corners = _finish_corners(gray, corners, board, config.subpixel_window_px)
                if corners is not None:
                    found[board.name] = corners
                    break
    return [BoardDetection(board, found[board.name]) for board in boards if board.name in found]


def _plane_frame(detections: Sequence[BoardDetection]) -> RigidTransform:
    """``X_ShelfP``: the boards' common plane at the centroid of the found corners.

    All boards share one orientation (``models/shelf.py``), so P has the boards' axes.
    """
    points_Shelf = np.vstack([d.board.corners_Shelf() for d in detections])
    return RigidTransform(detections[0].board.X_ShelfBoard.rotation(), points_Shelf.mean(axis=0))


def solve_shelf_pose(
    detections: Sequence[BoardDetection], intrinsics: CameraIntrinsics
) -> tuple[RigidTransform, RigidTransform, float]:
    """PnP on the corners of every found board.

    Returns:
        ``(X_CShelf, X_ShelfP, rms reprojection error px)``, P the plane frame of
        :func:`_plane_frame`.

    Raises:
        ValueError: when ``detections`` is empty or the boards are not coplanar.
    """
    if not detections:
        raise ValueError("solve_shelf_pose needs at least one board detection")
    X_ShelfP = _plane_frame(detections)
    X_PShelf = X_ShelfP.inverse()
    object_points = np.vstack(
        [X_PShelf.multiply(d.board.corners_Shelf().T).T for d in detections]
    )
    if np.max(np.abs(object_points[:, 2])) > 1e-6:
        raise ValueError(
            "solve_shelf_pose: boards "
            f"{', '.join(d.board.name for d in detections)} are not coplanar"
        )
    object_points[:, 2] = 0.0
    image_points = np.vstack([d.corners_px for d in detections])
    K = intrinsics.matrix()
    distortion = np.zeros(5)
    ok, rvec, tvec = cv2.solvePnP(
        object_points, image_points, K, distortion, flags=cv2.SOLVEPNP_IPPE
    )
    if not ok:
        raise ValueError("solvePnP failed on the detected corners")
    ok, rvec, tvec = cv2.solvePnP(
        object_points, image_points, K, distortion, rvec, tvec, useExtrinsicGuess=True,
        flags=cv2.SOLVEPNP_ITERATIVE,
    )
    projected, _ = cv2.projectPoints(object_points, rvec, tvec, K, distortion)
    rms = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - image_points) ** 2, axis=1))))
    X_CP = RigidTransform(RotationMatrix(_orthonormalize(cv2.Rodrigues(rvec)[0])), tvec.reshape(3))
    return X_CP @ X_PShelf, X_ShelfP, rms


def solve_board_pose(
    corners_px: np.ndarray, intrinsics: CameraIntrinsics, board: CheckerboardSpec = CHECKERBOARD
) -> tuple[RigidTransform, float]:
    """PnP of one board: returns ``(X_CBoard, rms reprojection error px)``."""
    X_CShelf, _, rms = solve_shelf_pose([BoardDetection(board, corners_px)], intrinsics)
    return X_CShelf @ board.X_ShelfBoard, rms


def _orthonormalize(R: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(R)
    return u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt


def board_polygon_px(
    X_CBoard: RigidTransform, intrinsics: CameraIntrinsics, board: CheckerboardSpec = CHECKERBOARD
) -> np.ndarray:
    """(4, 2) pixels of the inner-corner rectangle's corners (the region depth is taken from)."""
    cols, rows = board.inner_corners
    s = board.square_size_m
    outline_Board = np.array(
        [[0, 0, 0], [(cols - 1) * s, 0, 0], [(cols - 1) * s, (rows - 1) * s, 0],
         [0, (rows - 1) * s, 0]], dtype=float
    )
    p_C = X_CBoard.multiply(outline_Board.T)
    uv = intrinsics.matrix() @ p_C
    return (uv[:2] / uv[2]).T


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares plane of (N, 3) points: ``(unit normal, centroid, rms distance)``."""
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    normal = vt[2]
    rms = float(np.sqrt(np.mean(((points - centroid) @ normal) ** 2)))
    return normal, centroid, rms


def refine_with_depth(
    X_CBoard: RigidTransform,
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    config: CheckerboardLocalizerConfig,
    board: CheckerboardSpec | Sequence[CheckerboardSpec] = CHECKERBOARD,
    X_BoardShelf: RigidTransform | None = None,
    corners_px: np.ndarray | None = None,
    gray: np.ndarray | None = None,
) -> tuple[RigidTransform, int, float, float] | str:
    """Corrects a PnP pose of a board plane with the depth plane inside the board(s).

    The plane is fitted to the depth pixels inside the boards' inner-corner polygons (only the
    black squares' pixels when ``gray`` is given: their front face is the corners' plane, while
    the white plate lies the squares' relief behind it, which would tilt a fit over few rows).
    With ``corners_px``, every corner's viewing ray is intersected with that plane and the pose
    is the rigid fit of the boards' corners to those points (the image fixes where the corners
    are across the line of sight, the depth where they are along it); without, the PnP pose is
    turned by the smallest rotation onto the plane's normal and slid along its origin's ray.

    Args:
        X_CBoard: The pose to refine of a frame in the boards' plane (z along its normal): one
            board's frame, or the plane frame P of several.
        depth: (H, W) float32 z-depth in meters.
        intrinsics: The depth (= color) camera's intrinsics.
        config: Settings.
        board: The board, or the boards, whose inner-corner polygons the depth is taken from.
        X_BoardShelf: The shelf in the refined frame (default: ``board``'s, for one board), to
            place the boards' polygons.
        corners_px: (N, 2) detected corners of ``board`` (board after board, OpenCV order).
        gray: (H, W) uint8 image registered to ``depth``.

    Returns:
        ``(X_CBoard refined, points used, plane rms m, origin shift m)``, or a string saying why
        the refinement was skipped.
    """
    boards = [board] if isinstance(board, CheckerboardSpec) else list(board)
    if X_BoardShelf is None:
        X_BoardShelf = boards[0].X_ShelfBoard.inverse()
    X_CShelf = X_CBoard @ X_BoardShelf
    mask = np.zeros((intrinsics.height, intrinsics.width), dtype=np.uint8)
    for one_board in boards:
        polygon = board_polygon_px(X_CShelf @ one_board.X_ShelfBoard, intrinsics, one_board)
        center = polygon.mean(axis=0)
        # Shrink toward the center by a fixed pixel margin (the polygon is convex).
        offsets = polygon - center
        lengths = np.linalg.norm(offsets, axis=1, keepdims=True)
        polygon = center + offsets * np.maximum(lengths - config.polygon_shrink_px, 0) / lengths
        # fillPoly takes integer vertices; 4 bits of sub-pixel precision.
        cv2.fillPoly(mask, [np.round(polygon * 16).astype(np.int32)], 1, shift=4)
    if gray is not None:
        inside = gray[mask > 0]
        if inside.size:
            black, white = np.percentile(inside, [5, 95])
            # Strictly dark: the squares' edges mix plate and square depths.
            mask &= (gray <= black + 0.25 * (white - black)).astype(np.uint8)
    with np.errstate(invalid="ignore"):
        valid = (
            (mask > 0) & np.isfinite(depth) & (depth > config.min_depth_m)
            & (depth <= config.max_depth_m)
        )
    pixel_indices = np.flatnonzero(valid)
    if pixel_indices.size < config.min_depth_points:
        return (
            f"pnp only: {pixel_indices.size} depth points inside the board(s), fewer than "
            f"min_depth_points={config.min_depth_points}"
        )
    rays = pixel_rays_C(intrinsics)[:, pixel_indices].astype(np.float64)
    points_C = (rays * depth.reshape(-1)[pixel_indices].astype(np.float64)).T
    normal, centroid, _ = fit_plane(points_C)
    distances = np.abs((points_C - centroid) @ normal)
    inliers = distances <= max(config.plane_inlier_m, 3.0 * np.median(distances))
    if np.count_nonzero(inliers) < config.min_depth_points:
        return f"pnp only: {np.count_nonzero(inliers)} plane inliers inside the board(s)"
    normal, centroid, rms = fit_plane(points_C[inliers])

    R_CBoard = X_CBoard.rotation().matrix()
    z_Board_C = R_CBoard[:, 2]
    if normal @ z_Board_C < 0:
        normal = -normal
    if corners_px is not None:
        return _fit_corners_on_plane(
            X_CBoard, X_BoardShelf, boards, corners_px, intrinsics, normal, centroid,
            int(np.count_nonzero(inliers)), rms,
        )
    # The smallest rotation taking the PnP normal onto the measured one.
    axis = np.cross(z_Board_C, normal)
    sin_angle = np.linalg.norm(axis)
    cos_angle = float(np.clip(z_Board_C @ normal, -1.0, 1.0))
    if sin_angle > 1e-12:
        angle = np.arctan2(sin_angle, cos_angle)
        R_correction = cv2.Rodrigues(axis / sin_angle * angle)[0]
    else:
        R_correction = np.eye(3)
    R_refined = _orthonormalize(R_correction @ R_CBoard)
    p_CBoard = X_CBoard.translation()
    # Slide the origin along its viewing ray onto the measured plane: n . (t p - c) = 0.
    denominator = normal @ p_CBoard
    if abs(denominator) < 1e-9:
        return "pnp only: board seen edge-on"
    scale = (normal @ centroid) / denominator
    p_refined = scale * p_CBoard
    return (
        RigidTransform(RotationMatrix(R_refined), p_refined),
        int(np.count_nonzero(inliers)),
        rms,
        float(np.linalg.norm(p_refined - p_CBoard)),
    )




def _fit_corners_on_plane(
    X_CBoard: RigidTransform,
    X_BoardShelf: RigidTransform,
    boards: Sequence[CheckerboardSpec],
    corners_px: np.ndarray,
    intrinsics: CameraIntrinsics,
    normal: np.ndarray,
    centroid: np.ndarray,
    points_used: int,
    plane_rms_m: float,
) -> tuple[RigidTransform, int, float, float] | str:
    """The rigid fit of the boards' corners to their rays' intersections with the plane."""
    corners_px = np.asarray(corners_px, dtype=float).reshape(-1, 2)
    pixels_h = np.vstack([corners_px.T, np.ones(len(corners_px))])
    rays_C = np.linalg.solve(intrinsics.matrix(), pixels_h)
    denominators = normal @ rays_C
    if np.min(np.abs(denominators)) < 1e-9:
        return "pnp only: board seen edge-on"
    measured_C = (rays_C * ((normal @ centroid) / denominators)).T
    model_Board = np.vstack([X_BoardShelf.multiply(b.corners_Shelf().T).T for b in boards])
    if len(model_Board) != len(measured_C):
        raise ValueError(
            f"refine_with_depth: {len(corners_px)} corners for boards with {len(model_Board)}"
        )
    # Kabsch: R, p minimizing sum |R m + p - c|^2.
    model_mean, measured_mean = model_Board.mean(axis=0), measured_C.mean(axis=0)
    H = (model_Board - model_mean).T @ (measured_C - measured_mean)
    u, _, vt = np.linalg.svd(H)
    R = vt.T @ np.diag([1.0, 1.0, np.linalg.det(vt.T @ u.T)]) @ u.T
    p = measured_mean - R @ model_mean
    X_refined = RigidTransform(RotationMatrix(_orthonormalize(R)), p)
    return (
        X_refined,
        points_used,
        plane_rms_m,
        float(np.linalg.norm(p - X_CBoard.translation())),
    )


def localize_shelf(
    color: np.ndarray,
    depth: np.ndarray | None,
    intrinsics: CameraIntrinsics,
    X_WC: RigidTransform,
    config: CheckerboardLocalizerConfig | None = None,
    boards: CheckerboardSpec | Sequence[CheckerboardSpec] = CHECKERBOARDS,
) -> LocalizationResult:
    """Estimates ``X_WShelf`` from one RGB-D frame of the shelf's checkerboards.

    Args:
        color: (H, W, 3|4) uint8 RGB(A) image (or (H, W) gray).
        depth: (H, W) float32 z-depth in meters registered to ``color`` (same intrinsics), or None
            to skip the refinement.
        intrinsics: The color camera's intrinsics (H, W must match the images).
        X_WC: The camera pose in world when ``color`` was taken.
        config: Settings (defaults when None).
        boards: The boards to look for (all of the shelf's by default), or one board.

    Returns:
        A :class:`LocalizationResult`; ``visible`` False with a reason when no board is found
        (e.g. all off-frame or cut by the image border) or the PnP fit is bad.

    Raises:
        ValueError: on images whose type or size is wrong.
    """
    config = config if config is not None else CheckerboardLocalizerConfig()
    config.validate()
    boards = (boards,) if isinstance(boards, CheckerboardSpec) else tuple(boards)
    gray = to_gray(color)
    if gray.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"color image size {gray.shape} does not match the intrinsics "
            f"{(intrinsics.height, intrinsics.width)}"
        )
    if depth is not None:
        depth = check_depth_image(np.squeeze(np.asarray(depth)), intrinsics)
    detections = detect_boards(gray, boards, config)
    if not detections:
        searched = ", ".join(
            f"{b.name} {b.inner_corners[0]}x{b.inner_corners[1]}" for b in boards
        )
        return LocalizationResult(
            False, f"checkerboards not found in the color image (inner corners: {searched})"
        )
    X_CShelf, X_ShelfP, rms = solve_shelf_pose(detections, intrinsics)
    corners = np.vstack([d.corners_px for d in detections])
    names = tuple(d.board.name for d in detections)
    if rms > config.max_reprojection_error_px:
        return LocalizationResult(
            False,
            f"PnP reprojection error {rms:.2f} px exceeds max_reprojection_error_px="
            f"{config.max_reprojection_error_px}",
            corners_px=corners,
            reprojection_error_px=rms,
            boards_found=names,
        )
    reason = "pnp only: refine_with_depth is off"
    depth_points, plane_rms, correction = 0, float("nan"), float("nan")
    if config.refine_with_depth and depth is not None:
        refined = refine_with_depth(
            X_CShelf @ X_ShelfP, depth, intrinsics, config,
            [d.board for d in detections], X_ShelfP.inverse(), corners, gray,
        )
        if isinstance(refined, str):
            reason = refined
        else:
            X_CP, depth_points, plane_rms, correction = refined
            X_CShelf = X_CP @ X_ShelfP.inverse()
            reason = "pnp+depth"
    elif depth is None:
        reason = "pnp only: no depth image"
    return LocalizationResult(
        visible=True,
        reason=reason,
        X_CBoard=X_CShelf @ detections[0].board.X_ShelfBoard,
        X_WShelf=X_WC @ X_CShelf,
        corners_px=corners,
        reprojection_error_px=rms,
        depth_points=depth_points,
        plane_rms_m=plane_rms,
        depth_correction_m=correction,
        boards_found=names,
        X_CShelf=X_CShelf,
    )


def pose_error(X_estimated: RigidTransform, X_true: RigidTransform) -> tuple[float, float]:
    """``(translation error m, rotation error deg)`` between two poses."""
    translation = float(np.linalg.norm(X_estimated.translation() - X_true.translation()))
    R_error = X_true.rotation().inverse() @ X_estimated.rotation()
    angle = float(np.rad2deg(abs(R_error.ToAngleAxis().angle())))
    return translation, angle
