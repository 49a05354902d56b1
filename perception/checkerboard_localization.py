"""Shelf localization from the checkerboards on the shelf's front face: detect, PnP, refine.

The shelf carries several boards (``models/shelf.py`` ``CHECKERBOARDS``): the large one on the
base and small strip boards on the front strips between rows, each with a distinct inner-corner
count, all in one plane. Pipeline for one RGB-D frame (``localize_shelf``):

1. **Detect** every board (``detect_boards``): in the whole image, then in crops around the
   bright board plates (:mod:`shelfpick.perception.checkerboard_detection`); every kept
   detection names its board.
2. **PnP** on all identified corners at once (``solve_shelf_pose``): the boards are coplanar, so
   ``solvePnP`` (iterative, from an IPPE start) in a plane frame P at the found corners' centroid
   gives ``X_CP`` and so ``X_CShelf``. Its weakest direction is the distance along the line of
   sight.
3. **Depth refinement** (``refine_with_depth``): the depth pixels inside the found boards' corner
   polygons are back-projected and a plane is fitted to them (least squares after a
   median-distance outlier cut). Each corner's viewing ray is intersected with that plane and the
   pose is the rigid fit of the boards' corners to those points, so the image fixes where the
   corners are across the line of sight and the depth where they are along it.

Then ``X_WShelf = X_WC X_CShelf``. Everything here is plain numpy/OpenCV; the Drake System in
``systems/shelf_localizer.py`` is a thin adapter.

Pixel convention: pixel centers at integer coordinates (OpenCV's, and
``shelfpick.perception.camera_model``'s, ``cx = W / 2 - 0.5`` for a centered principal point).

(No ``from __future__ import annotations``: ``CheckerboardLocalizerConfig`` may be loaded with
``yaml_load_typed``, which needs the field types as real types.)
"""

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from shelfpick.models.shelf import CHECKERBOARD, CHECKERBOARDS, CheckerboardSpec
from shelfpick.perception.camera_model import CameraIntrinsics, check_depth_image, pixel_rays_C
from shelfpick.perception.checkerboard_detection import (
    BoardDetection,
    detect_corners,
    detect_in_plate_crops,
    to_gray,
)
from shelfpick.perception.input_checks import check_depth_range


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

    def validate(self, prefix: str = "CheckerboardLocalizerConfig") -> None:
        """Raises ValueError naming the first bad field (``{prefix}.field``) and its value."""
        if int(self.subpixel_window_px) != self.subpixel_window_px or self.subpixel_window_px < 1:
            raise ValueError(
                f"{prefix}.subpixel_window_px must be an integer >= 1, got "
                f"{self.subpixel_window_px!r}"
            )
        for field in ("max_reprojection_error_px", "plane_inlier_m"):
            value = getattr(self, field)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{prefix}.{field} must be finite and > 0, got {value!r}")
        if int(self.min_depth_points) != self.min_depth_points or self.min_depth_points < 3:
            raise ValueError(
                f"{prefix}.min_depth_points must be an integer >= 3, got "
                f"{self.min_depth_points!r}"
            )
        if not (np.isfinite(self.polygon_shrink_px) and self.polygon_shrink_px >= 0):
            raise ValueError(
                f"{prefix}.polygon_shrink_px must be finite and >= 0, got "
                f"{self.polygon_shrink_px!r}"
            )
        check_depth_range(prefix, self.min_depth_m, self.max_depth_m)
        if not (0 < self.plate_brightness_fraction <= 1):
            raise ValueError(
                f"{prefix}.plate_brightness_fraction must be in (0, 1], got "
                f"{self.plate_brightness_fraction!r}"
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
        found.update(detect_in_plate_crops(
            gray, missing, config.subpixel_window_px, config.plate_brightness_fraction
        ))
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
    mask = _board_depth_mask(X_CBoard @ X_BoardShelf, boards, intrinsics, config, gray)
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

    z_Board_C = X_CBoard.rotation().matrix()[:, 2]
    if normal @ z_Board_C < 0:
        normal = -normal
    points_used = int(np.count_nonzero(inliers))
    if corners_px is not None:
        return _fit_corners_on_plane(
            X_CBoard, X_BoardShelf, boards, corners_px, intrinsics, normal, centroid,
            points_used, rms,
        )
    return _turn_onto_plane(X_CBoard, normal, centroid, points_used, rms)


def _board_depth_mask(
    X_CShelf: RigidTransform,
    boards: Sequence[CheckerboardSpec],
    intrinsics: CameraIntrinsics,
    config: CheckerboardLocalizerConfig,
    gray: np.ndarray | None,
) -> np.ndarray:
    """(H, W) uint8, 1 on the pixels whose depth the plane is fitted to.

    The boards' inner-corner polygons, shrunk by ``polygon_shrink_px``, and with ``gray`` only
    their strictly dark pixels (the black squares' front face).
    """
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
    return mask


def _turn_onto_plane(
    X_CBoard: RigidTransform,
    normal: np.ndarray,
    centroid: np.ndarray,
    points_used: int,
    plane_rms_m: float,
) -> tuple[RigidTransform, int, float, float] | str:
    """The PnP pose turned by the smallest rotation onto the plane's normal, its origin slid
    along its viewing ray onto the plane."""
    R_CBoard = X_CBoard.rotation().matrix()
    z_Board_C = R_CBoard[:, 2]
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
    # n . (t p - c) = 0.
    denominator = normal @ p_CBoard
    if abs(denominator) < 1e-9:
        return "pnp only: board seen edge-on"
    scale = (normal @ centroid) / denominator
    p_refined = scale * p_CBoard
    return (
        RigidTransform(RotationMatrix(R_refined), p_refined),
        points_used,
        plane_rms_m,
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
    result = LocalizationResult(
        visible=True, reason="", corners_px=corners, reprojection_error_px=rms,
        boards_found=names,
    )
    X_CShelf = _refine_shelf_pose(
        result, X_CShelf, X_ShelfP, detections, depth, gray, intrinsics, config
    )
    result.X_CBoard = X_CShelf @ detections[0].board.X_ShelfBoard
    result.X_WShelf = X_WC @ X_CShelf
    result.X_CShelf = X_CShelf
    return result


def _refine_shelf_pose(
    result: LocalizationResult,
    X_CShelf: RigidTransform,
    X_ShelfP: RigidTransform,
    detections: Sequence[BoardDetection],
    depth: np.ndarray | None,
    gray: np.ndarray,
    intrinsics: CameraIntrinsics,
    config: CheckerboardLocalizerConfig,
) -> RigidTransform:
    """The PnP pose refined with depth when the config and the depth allow it; records what was
    done (``reason`` and the refinement's figures) in ``result``."""
    if depth is None:
        result.reason = "pnp only: no depth image"
        return X_CShelf
    if not config.refine_with_depth:
        result.reason = "pnp only: refine_with_depth is off"
        return X_CShelf
    refined = refine_with_depth(
        X_CShelf @ X_ShelfP, depth, intrinsics, config,
        [d.board for d in detections], X_ShelfP.inverse(), result.corners_px, gray,
    )
    if isinstance(refined, str):
        result.reason = refined
        return X_CShelf
    X_CP, result.depth_points, result.plane_rms_m, result.depth_correction_m = refined
    result.reason = "pnp+depth"
    return X_CP @ X_ShelfP.inverse()


def pose_error(X_estimated: RigidTransform, X_true: RigidTransform) -> tuple[float, float]:
    """``(translation error m, rotation error deg)`` between two poses."""
    translation = float(np.linalg.norm(X_estimated.translation() - X_true.translation()))
    R_error = X_true.rotation().inverse() @ X_estimated.rotation()
    angle = float(np.rad2deg(abs(R_error.ToAngleAxis().angle())))
    return translation, angle
