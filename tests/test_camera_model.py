import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraInfo

from shelfpick.perception.camera_model import (
    CameraIntrinsics,
    SceneBox,
    as_pose_matrix,
    depth_image_to_points_C,
    depth_image_to_points_W,
    label_image_to_probabilities,
    look_at,
    points_in_box_mask,
    project_points_W,
    register_frame,
    render_boxes,
)


def translation(p):
    X = np.eye(4)
    X[:3, 3] = p
    return X


# 3 columns, 2 rows; pixel (u, v) looks along ((u - 1) / 2, (v - 0.5) / 4, 1).
SMALL = CameraIntrinsics(width=3, height=2, fx=2.0, fy=4.0, cx=1.0, cy=0.5)


def test_intrinsics_validation_names_the_bad_field():
    with pytest.raises(ValueError, match="fx"):
        CameraIntrinsics(width=3, height=2, fx=0.0, fy=1.0, cx=1.0, cy=1.0)
    with pytest.raises(ValueError, match="width"):
        CameraIntrinsics(width=0, height=2, fx=1.0, fy=1.0, cx=1.0, cy=1.0)
    with pytest.raises(ValueError, match="cy"):
        CameraIntrinsics(width=3, height=2, fx=1.0, fy=1.0, cx=1.0, cy=math.nan)


def test_from_fov_y_matches_drake_camera_info():
    intrinsics = CameraIntrinsics.from_fov_y(640, 480, math.radians(45.0))
    info = CameraInfo(640, 480, math.radians(45.0))
    assert intrinsics.fx == pytest.approx(info.focal_x())
    assert intrinsics.fy == pytest.approx(info.focal_y())
    assert intrinsics.cx == pytest.approx(info.center_x())
    assert intrinsics.cy == pytest.approx(info.center_y())
    assert CameraIntrinsics.from_camera_info(intrinsics.to_camera_info()) == intrinsics


def test_back_projection_by_hand_and_invalid_depths_dropped():
    depth = np.array([[2.0, np.nan, 0.0], [np.inf, -1.0, 4.0]], dtype=np.float32)
    points_C, pixels = depth_image_to_points_C(depth, SMALL)
    np.testing.assert_array_equal(pixels, [0, 5])
    # Pixel (0, 0) at z = 2: x = (0 - 1) / 2 * 2 = -1, y = (0 - 0.5) / 4 * 2 = -0.25.
    # Pixel (2, 1) at z = 4: x = (2 - 1) / 2 * 4 = 2, y = (1 - 0.5) / 4 * 4 = 0.5.
    np.testing.assert_allclose(points_C, [[-1.0, -0.25, 2.0], [2.0, 0.5, 4.0]])
    assert points_C.dtype == np.float32
    # Out of range returns are no return too.
    _, pixels = depth_image_to_points_C(depth, SMALL, min_depth_m=2.0, max_depth_m=3.0)
    assert pixels.size == 0


def test_back_projection_to_world_applies_the_pose():
    depth = np.full((2, 3), np.nan, dtype=np.float32)
    depth[1, 2] = 4.0
    X_WC = RigidTransform(RotationMatrix.MakeZRotation(math.pi / 2), [1.0, 2.0, 3.0])
    points_W, _ = depth_image_to_points_W(depth, SMALL, X_WC)
    # p_C = (2, 0.5, 4); Rz(90) maps (x, y, z) to (-y, x, z).
    np.testing.assert_allclose(points_W, [[1.0 - 0.5, 2.0 + 2.0, 3.0 + 4.0]], atol=1e-6)


def test_projection_inverts_back_projection():
    intrinsics = CameraIntrinsics.from_fov_y(8, 6, 1.0)
    depth = np.linspace(0.5, 2.0, 48, dtype=np.float32).reshape(6, 8)
    X_WC = look_at([0.1, -0.2, 0.3], [1.0, 0.5, 0.0])
    points_W, pixels = depth_image_to_points_W(depth, intrinsics, X_WC)
    pixels_uv, depth_m = project_points_W(points_W, intrinsics, X_WC)
    np.testing.assert_allclose(pixels_uv[:, 0], pixels % 8, atol=1e-4)
    np.testing.assert_allclose(pixels_uv[:, 1], pixels // 8, atol=1e-4)
    np.testing.assert_allclose(depth_m, depth.reshape(-1), rtol=1e-6)
    behind, _ = project_points_W([[-5.0, 0.0, 0.0]], intrinsics, look_at([0, 0, 0], [1, 0, 0]))
    assert np.all(np.isnan(behind))


def test_register_frame_carries_each_pixels_probabilities():
    depth = np.full((2, 3), np.nan, dtype=np.float32)
    depth[0, 1] = 1.0
    depth[1, 0] = 2.0
    probabilities = np.arange(2 * 3 * 4, dtype=np.float32).reshape(2, 3, 4)
    frame = register_frame(depth, probabilities, SMALL, np.eye(4))
    np.testing.assert_array_equal(frame.pixel_indices, [1, 3])
    np.testing.assert_array_equal(frame.probabilities, [probabilities[0, 1], probabilities[1, 0]])
    np.testing.assert_allclose(frame.points_W[1], [-1.0, 0.25, 2.0])


def test_bad_images_are_named():
    depth = np.ones((2, 3), dtype=np.float32)
    with pytest.raises(ValueError, match="depth image shape"):
        depth_image_to_points_C(np.ones((3, 3), dtype=np.float32), SMALL)
    with pytest.raises(ValueError, match="probability image size"):
        register_frame(depth, np.ones((3, 3, 4), dtype=np.float32), SMALL, np.eye(4))
    with pytest.raises(ValueError, match=r"\(H, W, N\)"):
        register_frame(depth, np.ones((2, 3), dtype=np.float32), SMALL, np.eye(4))


def test_pose_validation():
    X = np.eye(4)
    X[0, 3] = np.nan
    with pytest.raises(ValueError, match="X_WC must be finite"):
        as_pose_matrix(X, "X_WC")
    with pytest.raises(ValueError, match="4x4"):
        as_pose_matrix(np.eye(3), "X_WC")
    with pytest.raises(ValueError, match="rotation"):
        as_pose_matrix(np.diag([1.0, 1.0, -1.0, 1.0]), "X_WC")
    X_WC = RigidTransform(RotationMatrix.MakeXRotation(0.3), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(as_pose_matrix(X_WC), X_WC.GetAsMatrix4())


def test_points_in_box_mask_with_a_rotated_box():
    X_WBox = RigidTransform(RotationMatrix.MakeZRotation(math.pi / 2), [1.0, 0.0, 0.0])
    # The box's x (0.4 long) lies along world y after the rotation.
    points_W = [[1.0, 0.19, 0.0], [1.0, 0.21, 0.0], [1.09, 0.0, 0.0], [1.11, 0.0, 0.0]]
    np.testing.assert_array_equal(
        points_in_box_mask(points_W, X_WBox, [0.4, 0.2, 0.2]), [True, False, True, False]
    )


def test_look_at_points_z_at_the_target_with_y_down():
    X_WC = look_at([0.0, 0.0, 1.0], [2.0, 0.0, 1.0])
    np.testing.assert_allclose(X_WC[:3, 2], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(X_WC[:3, 1], [0.0, 0.0, -1.0])
    np.testing.assert_allclose(X_WC[:3, 0], [0.0, -1.0, 0.0])
    assert np.linalg.det(X_WC[:3, :3]) == pytest.approx(1.0)


def test_render_one_box_by_hand():
    intrinsics = CameraIntrinsics(width=5, height=5, fx=10.0, fy=10.0, cx=2.0, cy=2.0)
    # A 0.2 m cube whose near face is at z = 0.9 in front of the camera at the origin.
    box = SceneBox(X_WB=translation([0.0, 0.0, 1.0]), size_m=(0.2, 0.2, 0.2), label=7)
    frame = render_boxes([box], intrinsics, np.eye(4), num_labels=10)
    # Pixels within |u - 2| / 10 * 0.9 <= 0.1 see the face: u in 1..3, v in 1..3.
    expected_hit = np.zeros((5, 5), dtype=bool)
    expected_hit[1:4, 1:4] = True
    np.testing.assert_array_equal(np.isfinite(frame.depth), expected_hit)
    np.testing.assert_allclose(frame.depth[expected_hit], 0.9, rtol=1e-6)
    np.testing.assert_array_equal(frame.label_image, np.where(expected_hit, 7, 0))
    np.testing.assert_array_equal(frame.probabilities[2, 2], np.eye(10)[7])
    soft = render_boxes([box], intrinsics, np.eye(4), num_labels=10, true_label_probability=0.55)
    assert soft.probabilities[2, 2, 7] == pytest.approx(0.55)
    assert soft.probabilities[2, 2, 0] == pytest.approx(0.05)
    np.testing.assert_allclose(soft.probabilities.sum(axis=2), 1.0, rtol=1e-6)


def test_render_nearest_box_wins_and_camera_inside_is_an_error():
    intrinsics = CameraIntrinsics(width=3, height=3, fx=10.0, fy=10.0, cx=1.0, cy=1.0)
    far = SceneBox(translation([0.0, 0.0, 2.0]), (1.0, 1.0, 0.2), label=1)
    near = SceneBox(translation([0.0, 0.0, 1.0]), (0.01, 0.01, 0.2), label=2)
    frame = render_boxes([far, near], intrinsics, np.eye(4), num_labels=3)
    assert frame.label_image[1, 1] == 2
    assert frame.depth[1, 1] == pytest.approx(0.9)
    assert frame.label_image[0, 0] == 1
    assert frame.depth[0, 0] == pytest.approx(1.9)
    with pytest.raises(ValueError, match="inside boxes"):
        render_boxes([SceneBox(np.eye(4), (1.0, 1.0, 1.0), 1)], intrinsics, np.eye(4), 3)


def test_label_image_to_probabilities_rejects_bad_labels():
    with pytest.raises(ValueError, match="label image values"):
        label_image_to_probabilities(np.array([[5]]), num_labels=5)
