"""Checkerboard localization on exact synthetic images (a supersampled ray-cast board plane)."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from shelfpick.models.shelf import CHECKERBOARD, STRIP_BOARDS
from shelfpick.perception.camera_model import CameraIntrinsics
from shelfpick.perception.checkerboard_detection import detect_corners, to_gray
from shelfpick.perception.checkerboard_localization import (
    RENDERED_PIXEL_OFFSET_PX,
    CheckerboardLocalizerConfig,
    board_points_Board,
    detect_boards,
    localize_shelf,
    pose_error,
    rendered_image_intrinsics,
)

INTRINSICS = CameraIntrinsics.from_fov_y(320, 240, np.deg2rad(45.0))
SUPERSAMPLE = 4


def _render_board(X_CBoard: RigidTransform, intrinsics=INTRINSICS, depth_bias_m=0.0):
    """Ray-casts the shelf's board (9 x 6 squares, black top-left, 3 cm white margin) on a gray
    background plane 1 cm behind it; returns (rgba uint8, depth float32)."""
    s = CHECKERBOARD.square_size_m
    cols, rows = CHECKERBOARD.squares
    n = SUPERSAMPLE
    u = (np.arange(intrinsics.width * n) + 0.5) / n - 0.5
    v = (np.arange(intrinsics.height * n) + 0.5) / n - 0.5
    uu, vv = np.meshgrid(u, v)
    rays_C = np.stack(
        [(uu - intrinsics.cx) / intrinsics.fx, (vv - intrinsics.cy) / intrinsics.fy,
         np.ones_like(uu)], axis=-1
    )
    R = X_CBoard.rotation().matrix()
    p = X_CBoard.translation()
    normal_C = R[:, 2]
    t = (normal_C @ p) / (rays_C @ normal_C)  # ray parameter = z-depth (unit-z rays)
    points_Board = (rays_C * t[..., None] - p) @ R
    x, y = points_Board[..., 0], points_Board[..., 1]
    i = np.floor(x / s) + 1
    j = np.floor(y / s) + 1
    on_squares = (i >= 0) & (i < cols) & (j >= 0) & (j < rows)
    margin = 0.03
    on_plate = (x > -s - margin) & (x < (cols - 1) * s + margin) & (y > -s - margin) & (
        y < (rows - 1) * s + margin
    )
    gray = np.where(on_plate, 255.0, 110.0)
    gray = np.where(on_squares & ((i + j) % 2 == 0), 5.0, gray)
    gray = gray.reshape(intrinsics.height, n, intrinsics.width, n).mean(axis=(1, 3))
    rgba = np.zeros((intrinsics.height, intrinsics.width, 4), dtype=np.uint8)
    rgba[..., :3] = np.round(gray)[..., None].astype(np.uint8)
    rgba[..., 3] = 255
    depth_center = t[n // 2 :: n, n // 2 :: n]
    depth = np.where(on_plate[n // 2 :: n, n // 2 :: n], depth_center, depth_center + 0.01)
    return rgba, (depth + depth_bias_m).astype(np.float32)


def _board_facing_camera(distance_m=0.9, yaw_deg=8.0, pitch_deg=-25.0, offset=(0.02, -0.03)):
    """X_CBoard: the board's center on the optical axis (plus offset), facing the camera."""
    cols, rows = CHECKERBOARD.inner_corners
    s = CHECKERBOARD.square_size_m
    R_CBoard = RotationMatrix(RollPitchYaw(np.deg2rad([pitch_deg, yaw_deg, 0.0])))
    p_BoardCenter = np.array([(cols - 1) * s / 2, (rows - 1) * s / 2, 0.0])
    p_CCenter = np.array([offset[0], offset[1], distance_m])
    return RigidTransform(R_CBoard, p_CCenter - R_CBoard.matrix() @ p_BoardCenter)


def test_exact_image_recovers_board_pose_submillimeter():
    X_CBoard = _board_facing_camera()
    rgba, depth = _render_board(X_CBoard)
    X_WC = RigidTransform(RollPitchYaw(0.1, -0.2, 2.0), [1.0, 0.3, 1.3])
    result = localize_shelf(rgba, depth, INTRINSICS, X_WC)
    assert result.visible, result.reason
    assert result.reason == "pnp+depth"
    translation_m, angle_deg = pose_error(result.X_CBoard, X_CBoard)
    assert translation_m < 1e-3 and angle_deg < 0.1, (translation_m, angle_deg)
    X_WShelf_true = X_WC @ X_CBoard @ CHECKERBOARD.X_ShelfBoard.inverse()
    translation_m, angle_deg = pose_error(result.X_WShelf, X_WShelf_true)
    assert translation_m < 2e-3 and angle_deg < 0.1, (translation_m, angle_deg)
    assert result.reprojection_error_px < 0.3
    assert result.depth_points > 1000


def test_corner_order_starts_at_the_black_top_left_square_even_upside_down():
    # Rolled 180 deg about the optical axis: OpenCV may list the corners from the other end.
    for roll_deg in (0.0, 180.0):
        X_CBoard = _board_facing_camera(pitch_deg=0.0, yaw_deg=5.0, offset=(0.0, 0.0))
        cols, rows = CHECKERBOARD.inner_corners
        s = CHECKERBOARD.square_size_m
        center = np.array([(cols - 1) * s / 2, (rows - 1) * s / 2, 0.0])
        R_roll = RotationMatrix.MakeZRotation(np.deg2rad(roll_deg))
        p_CCenter = X_CBoard @ center
        R = R_roll @ X_CBoard.rotation()
        X_CBoard = RigidTransform(R, p_CCenter - R.matrix() @ center)
        rgba, _ = _render_board(X_CBoard)
        corners = detect_corners(to_gray(rgba))
        assert corners is not None
        points_C = X_CBoard.multiply(board_points_Board().T)
        expected = (INTRINSICS.matrix() @ points_C)[:2] / points_C[2]
        np.testing.assert_allclose(corners, expected.T, atol=0.3)


def test_depth_refinement_moves_the_board_onto_the_measured_plane():
    # A depth image 2 cm farther than the color image says: PnP alone keeps the color pose,
    # the refinement follows the depth (the sensor's range is what it trusts along the ray).
    X_CBoard = _board_facing_camera()
    rgba, depth = _render_board(X_CBoard, depth_bias_m=0.02)
    refined = localize_shelf(rgba, depth, INTRINSICS, RigidTransform())
    pnp_only = localize_shelf(
        rgba, depth, INTRINSICS, RigidTransform(),
        CheckerboardLocalizerConfig(refine_with_depth=False),
    )
    assert pnp_only.reason.startswith("pnp only")
    assert pose_error(pnp_only.X_CBoard, X_CBoard)[0] < 1e-3
    # A bias of 2 cm in z moves the origin by 2 cm * |ray| / |ray . n|-ish along its ray.
    assert refined.depth_correction_m == pytest.approx(0.02, rel=0.15)
    z_refined = refined.X_CBoard.translation()[2]
    assert z_refined - X_CBoard.translation()[2] == pytest.approx(0.02, abs=0.004)


def test_board_off_frame_is_not_visible_with_reason():
    # Shifted so a third of the board leaves the image: no full grid, no pose.
    X_CBoard = _board_facing_camera(offset=(0.35, 0.0))
    rgba, depth = _render_board(X_CBoard)
    result = localize_shelf(rgba, depth, INTRINSICS, RigidTransform())
    assert not result.visible
    assert "not found" in result.reason
    assert result.X_WShelf is None
    blank = np.full((240, 320, 4), 200, dtype=np.uint8)
    assert not localize_shelf(blank, None, INTRINSICS, RigidTransform()).visible


def test_no_depth_gives_pnp_only():
    X_CBoard = _board_facing_camera()
    rgba, _ = _render_board(X_CBoard)
    result = localize_shelf(rgba, None, INTRINSICS, RigidTransform())
    assert result.visible and result.reason == "pnp only: no depth image"
    assert pose_error(result.X_CBoard, X_CBoard)[0] < 2e-3


def test_bad_inputs_name_the_problem():
    rgba = np.zeros((240, 320, 4), dtype=np.uint8)
    with pytest.raises(ValueError, match="uint8"):
        localize_shelf(rgba.astype(np.float32), None, INTRINSICS, RigidTransform())
    with pytest.raises(ValueError, match="does not match the intrinsics"):
        localize_shelf(rgba[:100], None, INTRINSICS, RigidTransform())
    with pytest.raises(ValueError, match="max_reprojection_error_px"):
        localize_shelf(
            rgba, None, INTRINSICS, RigidTransform(),
            CheckerboardLocalizerConfig(max_reprojection_error_px=-1.0),
        )


@pytest.mark.parametrize(
    "field, value",
    [("subpixel_window_px", 0), ("plane_inlier_m", 0.0), ("min_depth_points", 2),
     ("polygon_shrink_px", -1.0), ("min_depth_m", -0.1), ("max_depth_m", 0.05),
     ("plate_brightness_fraction", 1.5)],
)
def test_bad_config_fields_are_named_with_their_value(field, value):
    with pytest.raises(ValueError, match=rf"^CheckerboardLocalizerConfig\.{field} must .*, got "):
        CheckerboardLocalizerConfig(**{field: value}).validate()
    with pytest.raises(ValueError, match=rf"^Scenario\.localizer\.{field} must"):
        CheckerboardLocalizerConfig(**{field: value}).validate(prefix="Scenario.localizer")


def test_rendered_image_intrinsics_shift_the_principal_point_only():
    shifted = rendered_image_intrinsics(INTRINSICS)
    assert shifted.cx == INTRINSICS.cx + RENDERED_PIXEL_OFFSET_PX
    assert shifted.cy == INTRINSICS.cy + RENDERED_PIXEL_OFFSET_PX
    assert (shifted.fx, shifted.fy, shifted.width) == (INTRINSICS.fx, INTRINSICS.fy, 320)


def _strip_board_image(board, square_px=10, origin=(150, 200)):
    """A fronto-parallel gray image of a strip board: plate margins as in the model."""
    cols, rows = board.squares
    px_per_m = square_px / board.square_size_m
    margin_row = int(round(board.margin_m[0] * px_per_m))
    margin_column = max(2, int(round(board.margin_m[1] * px_per_m)))
    gray = np.full((480, 640), 60, dtype=np.uint8)
    x0, y0 = origin
    gray[y0 - margin_column : y0 + rows * square_px + margin_column,
         x0 - margin_row : x0 + cols * square_px + margin_row] = 250
    for j in range(rows):
        for i in range(cols):
            if (i + j) % 2 == 0:
                gray[y0 + j * square_px : y0 + (j + 1) * square_px,
                     x0 + i * square_px : x0 + (i + 1) * square_px] = 10
    return gray


def test_strip_board_is_identified_by_its_corner_count_not_a_smaller_pattern_inside():
    small, large = STRIP_BOARDS[3], STRIP_BOARDS[1]  # 10x3 and 14x3 inner corners
    assert small.inner_corners == (10, 3) and large.inner_corners == (14, 3)
    gray = _strip_board_image(large)
    detections = detect_boards(gray, (small, large))
    assert [d.board.name for d in detections] == [large.name]
    corners = detections[0].corners_px
    assert corners.shape == (42, 2)
    # First corner at the black top-left square: one square right and down of the board's corner.
    np.testing.assert_allclose(corners[0], [150 + 10 - 0.5, 200 + 10 - 0.5], atol=0.6)
    # Searched alone, the smaller pattern found inside the larger board is rejected.
    assert detect_boards(gray, (small,)) == []
    # The small board on its own is found.
    assert [d.board.name for d in detect_boards(_strip_board_image(small), (small, large))] == [
        small.name
    ]
