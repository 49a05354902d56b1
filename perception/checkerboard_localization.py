"""Shelf localization from the checkerboard on the shelf's base: detect, PnP, refine with depth.

Pipeline for one RGB-D frame (``localize_shelf``):

1. **Detect** the board's inner corners in the gray image (OpenCV ``findChessboardCorners``) and
   refine them to sub-pixel accuracy (``cornerSubPix``). The board has 9 x 6 squares (odd x even),
   so it has no 180-degree symmetry, but OpenCV may still list the corners from either end; the
   order is fixed from the image itself: the square diagonally outside the first corner is black
   on this board (``models/shelf.py``) and the one outside the last corner is white.
2. **PnP**: ``solvePnP`` (iterative, from an IPPE start) of the board's corners against their
   pixels gives ``X_CBoard``. Its weakest direction is the distance along the line of sight.
3. **Depth refinement**: the depth pixels inside the board's corner polygon are back-projected and
   a plane is fitted to them (least squares after a median-distance outlier cut). The PnP pose is
   turned by the smallest rotation that aligns its board normal with the plane's normal, and slid
   along the viewing ray through its origin onto the plane, so its image position is kept and its
   depth comes from the sensor.

Then ``X_WShelf = X_WC X_CBoard X_BoardShelf``. Everything here is plain numpy/OpenCV; the Drake
System in ``systems/shelf_localizer.py`` is a thin adapter.

Pixel convention: pixel centers at integer coordinates (OpenCV's, and
``shelfpick.perception.camera_model``'s, ``cx = W / 2 - 0.5`` for a centered principal point).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from shelfpick.models.shelf import CHECKERBOARD, CheckerboardSpec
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
    """

    subpixel_window_px: int = 5
    max_reprojection_error_px: float = 1.5
    refine_with_depth: bool = True
    min_depth_points: int = 50
    plane_inlier_m: float = 0.004
    polygon_shrink_px: float = 2.0
    min_depth_m: float = 0.1
    max_depth_m: float = 5.0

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


@dataclasses.dataclass
class LocalizationResult:
    """The outcome of one localization attempt.

    Attributes:
        visible: Whether the board was found and a pose estimated.
        reason: Why not, when not visible; what was done (``"pnp+depth"`` or
            ``"pnp only: ..."``) when visible.
        X_CBoard: The board pose in the camera frame, or None.
        X_WShelf: The shelf pose in world, or None.
        corners_px: (N, 2) sub-pixel corners in OpenCV order, or None.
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
    cols, rows = board.inner_corners
    s = board.square_size_m
    jj, ii = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    return np.stack([ii.ravel() * s, jj.ravel() * s, np.zeros(cols * rows)], axis=1)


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


def detect_corners(
    gray: np.ndarray,
    board: CheckerboardSpec = CHECKERBOARD,
    subpixel_window_px: int = 5,
) -> np.ndarray | None:
    """Finds the board's inner corners; returns (N, 2) float64 pixels in OpenCV order or None.

    The order is made unambiguous (first corner at the board's black top-left square) by
    comparing the brightness of the squares diagonally outside the first and the last corner.
    """
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board.inner_corners, flags=flags)
    if not found or corners is None:
        return None
    corners = corners.reshape(-1, 2).astype(np.float32)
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


def solve_board_pose(
    corners_px: np.ndarray, intrinsics: CameraIntrinsics, board: CheckerboardSpec = CHECKERBOARD
) -> tuple[RigidTransform, float]:
    """PnP of the board: returns ``(X_CBoard, rms reprojection error px)``."""
    object_points = board_points_Board(board)
    K = intrinsics.matrix()
    distortion = np.zeros(5)
    ok, rvec, tvec = cv2.solvePnP(
        object_points, corners_px, K, distortion, flags=cv2.SOLVEPNP_IPPE
    )
    if not ok:
        raise ValueError("solvePnP failed on the detected corners")
    ok, rvec, tvec = cv2.solvePnP(
        object_points, corners_px, K, distortion, rvec, tvec, useExtrinsicGuess=True,
        flags=cv2.SOLVEPNP_ITERATIVE,
    )
    projected, _ = cv2.projectPoints(object_points, rvec, tvec, K, distortion)
    rms = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - corners_px) ** 2, axis=1))))
    R_CBoard = cv2.Rodrigues(rvec)[0]
    return RigidTransform(RotationMatrix(_orthonormalize(R_CBoard)), tvec.reshape(3)), rms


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
    board: CheckerboardSpec = CHECKERBOARD,
) -> tuple[RigidTransform, int, float, float] | str:
    """Corrects a PnP board pose with the depth plane inside the board.

    Returns:
        ``(X_CBoard refined, points used, plane rms m, origin shift m)``, or a string saying why
        the refinement was skipped.
    """
    polygon = board_polygon_px(X_CBoard, intrinsics, board)
    center = polygon.mean(axis=0)
    # Shrink toward the center by a fixed pixel margin (the polygon is convex).
    offsets = polygon - center
    lengths = np.linalg.norm(offsets, axis=1, keepdims=True)
    polygon = center + offsets * np.maximum(lengths - config.polygon_shrink_px, 0) / lengths
    mask = np.zeros((intrinsics.height, intrinsics.width), dtype=np.uint8)
    # fillPoly takes integer vertices; 4 bits of sub-pixel precision.
    cv2.fillPoly(mask, [np.round(polygon * 16).astype(np.int32)], 1, shift=4)
    with np.errstate(invalid="ignore"):
        valid = (
            (mask > 0) & np.isfinite(depth) & (depth > config.min_depth_m)
            & (depth <= config.max_depth_m)
        )
    pixel_indices = np.flatnonzero(valid)
    if pixel_indices.size < config.min_depth_points:
        return (
            f"pnp only: {pixel_indices.size} depth points inside the board, fewer than "
            f"min_depth_points={config.min_depth_points}"
        )
    rays = pixel_rays_C(intrinsics)[:, pixel_indices].astype(np.float64)
    points_C = (rays * depth.reshape(-1)[pixel_indices].astype(np.float64)).T
    normal, centroid, _ = fit_plane(points_C)
    distances = np.abs((points_C - centroid) @ normal)
    inliers = distances <= max(config.plane_inlier_m, 3.0 * np.median(distances))
    if np.count_nonzero(inliers) < config.min_depth_points:
        return f"pnp only: {np.count_nonzero(inliers)} plane inliers inside the board"
    normal, centroid, rms = fit_plane(points_C[inliers])

    R_CBoard = X_CBoard.rotation().matrix()
    z_Board_C = R_CBoard[:, 2]
    if normal @ z_Board_C < 0:
        normal = -normal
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
    # The corners lie on the squares' front face; the depth samples both the squares and the
    # white plate between them, on average half the squares' relief behind it (sub-mm).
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


def localize_shelf(
    color: np.ndarray,
    depth: np.ndarray | None,
    intrinsics: CameraIntrinsics,
    X_WC: RigidTransform,
    config: CheckerboardLocalizerConfig | None = None,
    board: CheckerboardSpec = CHECKERBOARD,
) -> LocalizationResult:
    """Estimates ``X_WShelf`` from one RGB-D frame of the shelf's checkerboard.

    Args:
        color: (H, W, 3|4) uint8 RGB(A) image (or (H, W) gray).
        depth: (H, W) float32 z-depth in meters registered to ``color`` (same intrinsics), or None
            to skip the refinement.
        intrinsics: The color camera's intrinsics (H, W must match the images).
        X_WC: The camera pose in world when ``color`` was taken.
        config: Settings (defaults when None).
        board: The checkerboard (the shelf's by default).

    Returns:
        A :class:`LocalizationResult`; ``visible`` False with a reason when the board is not
        found (e.g. off-frame or cut by the image border) or the PnP fit is bad.

    Raises:
        ValueError: on images whose type or size is wrong.
    """
    config = config if config is not None else CheckerboardLocalizerConfig()
    config.validate()
    gray = to_gray(color)
    if gray.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"color image size {gray.shape} does not match the intrinsics "
            f"{(intrinsics.height, intrinsics.width)}"
        )
    if depth is not None:
        depth = check_depth_image(np.squeeze(np.asarray(depth)), intrinsics)
    corners = detect_corners(gray, board, config.subpixel_window_px)
    if corners is None:
        cols, rows = board.inner_corners
        return LocalizationResult(
            False, f"checkerboard ({cols}x{rows} inner corners) not found in the color image"
        )
    X_CBoard, rms = solve_board_pose(corners, intrinsics, board)
    if rms > config.max_reprojection_error_px:
        return LocalizationResult(
            False,
            f"PnP reprojection error {rms:.2f} px exceeds max_reprojection_error_px="
            f"{config.max_reprojection_error_px}",
            corners_px=corners,
            reprojection_error_px=rms,
        )
    reason = "pnp only: refine_with_depth is off"
    depth_points, plane_rms, correction = 0, float("nan"), float("nan")
    if config.refine_with_depth and depth is not None:
        refined = refine_with_depth(X_CBoard, depth, intrinsics, config, board)
        if isinstance(refined, str):
            reason = refined
        else:
            X_CBoard, depth_points, plane_rms, correction = refined
            reason = "pnp+depth"
    elif depth is None:
        reason = "pnp only: no depth image"
    X_WShelf = X_WC @ X_CBoard @ board.X_ShelfBoard.inverse()
    return LocalizationResult(
        visible=True,
        reason=reason,
        X_CBoard=X_CBoard,
        X_WShelf=X_WShelf,
        corners_px=corners,
        reprojection_error_px=rms,
        depth_points=depth_points,
        plane_rms_m=plane_rms,
        depth_correction_m=correction,
    )


def pose_error(X_estimated: RigidTransform, X_true: RigidTransform) -> tuple[float, float]:
    """``(translation error m, rotation error deg)`` between two poses."""
    translation = float(np.linalg.norm(X_estimated.translation() - X_true.translation()))
    R_error = X_true.rotation().inverse() @ X_estimated.rotation()
    angle = float(np.rad2deg(abs(R_error.ToAngleAxis().angle())))
    return translation, angle
