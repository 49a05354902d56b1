"""Tests for models/shelf.py and the generated models/shelf/shelf.sdf."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from shelfpick.models.shelf import (
    BIN_NAMES,
    CHECKERBOARD,
    CHECKERBOARDS,
    SHELF_BODY_NAME,
    STRIP_BOARDS,
    add_shelf,
    bin_inner_box,
    bin_inner_box_W,
    checkerboard_boxes,
    checkerboard_corners_Shelf,
    shelf_boxes,
)


def test_twelve_bins_named_a_to_l():
    assert len(BIN_NAMES) == 12
    assert BIN_NAMES[0] == "bin_A" and BIN_NAMES[-1] == "bin_L"


def test_inner_boxes_hand_checked():
    box_a = bin_inner_box("bin_A")
    np.testing.assert_allclose(box_a.size_m, [0.414, 0.272, 1.789 - 1.524], atol=1e-9)
    # Bin A is at -y (the left, seen from the front), centered at y = -0.2915.
    np.testing.assert_allclose(box_a.X_ShelfBin.translation(), [0.229, -0.2915, 1.6565], atol=1e-9)
    box_b = bin_inner_box("bin_B")
    np.testing.assert_allclose(box_b.size_m[1], 0.299)
    np.testing.assert_allclose(box_b.X_ShelfBin.translation()[1], 0.0)
    box_h = bin_inner_box("bin_H")
    np.testing.assert_allclose(box_h.size_m[2], 1.294 - 1.067, atol=1e-9)
    box_l = bin_inner_box("bin_L")
    np.testing.assert_allclose(box_l.size_m, [0.414, 0.272, 1.066 - 0.800], atol=1e-9)
    assert box_l.X_ShelfBin.translation()[1] > 0.29  # right column
    # Bins' front plane is the picking face at x = 0.436.
    np.testing.assert_allclose(box_l.X_ShelfBin.translation()[0] + box_l.size_m[0] / 2, 0.436)


def test_unknown_bin_is_named():
    with pytest.raises(KeyError, match="bin_M"):
        bin_inner_box("bin_M")


def test_world_box_composes_pose():
    X_WShelf = RigidTransform(RotationMatrix.MakeZRotation(np.pi / 2), [1.0, 2.0, 0.0])
    box_w = bin_inner_box_W("bin_E", X_WShelf)
    assert box_w.expressed_in == "world"
    p_ShelfE = bin_inner_box("bin_E").X_ShelfBin.translation()
    # Rotating +90 deg about z maps shelf (x, y) to world (-y, x).
    np.testing.assert_allclose(
        box_w.X_ShelfBin.translation(), [1.0 - p_ShelfE[1], 2.0 + p_ShelfE[0], p_ShelfE[2]]
    )
    assert box_w.contains(box_w.X_ShelfBin.translation())[0]


def _boxes_overlap(lower_a, upper_a, lower_b, upper_b, tol=1e-9):
    return bool(np.all(np.asarray(lower_a) < np.asarray(upper_b) - tol)) and bool(
        np.all(np.asarray(lower_b) < np.asarray(upper_a) - tol)
    )


def test_bin_interiors_free_of_shelf_collision_boxes():
    collision_boxes = [b for b in shelf_boxes() if b.collision]
    for name in BIN_NAMES:
        box = bin_inner_box(name)
        center = box.X_ShelfBin.translation()
        lower, upper = center - box.size_m / 2, center + box.size_m / 2
        for wall in collision_boxes:
            assert not _boxes_overlap(lower, upper, wall.lower_m, wall.upper_m), (name, wall.name)


def _shelf_plant():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    instance = add_shelf(plant, RigidTransform())
    plant.Finalize()
    return builder, plant, scene_graph, instance


def test_sdf_parses_and_query_confirms_free_bins():
    builder, plant, scene_graph, instance = _shelf_plant()
    assert plant.GetBodyByName(SHELF_BODY_NAME, instance).is_floating_base_body() is False
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    query_object = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(context)
    )
    inspector = query_object.inspector()
    assert len(plant.GetCollisionGeometriesForBody(plant.GetBodyByName(SHELF_BODY_NAME))) >= 20
    for name in ("bin_A", "bin_E", "bin_H", "bin_L"):
        box = bin_inner_box(name)
        center = box.X_ShelfBin.translation()
        distances = query_object.ComputeSignedDistanceToPoint(center)
        nearest = min(d.distance for d in distances)
        # The nearest walls are the side walls/dividers or the floor/ceiling, never the back.
        np.testing.assert_allclose(nearest, min(box.size_m[1:]) / 2, atol=1e-6)
        # Points just inside the box corners are outside every collision geometry.
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    corner = center + np.array([sx, sy, sz]) * (box.size_m / 2 - 1e-4)
                    assert all(
                        d.distance > 0 for d in query_object.ComputeSignedDistanceToPoint(corner)
                    ), (name, corner, [inspector.GetName(d.id_G) for d in distances])


def test_checkerboard_corners_on_front_plane_in_opencv_order():
    corners = checkerboard_corners_Shelf()
    cols, rows = CHECKERBOARD.inner_corners
    assert corners.shape == (cols * rows, 3)
    board_x = CHECKERBOARD.X_ShelfBoard.translation()[0]
    np.testing.assert_allclose(corners[:, 0], board_x)
    assert board_x > 0.446  # in front of the pod's front face
    # Row by row, left to right seen from the front (+y), rows downward (-z).
    np.testing.assert_allclose(np.diff(corners[:cols, 1]), CHECKERBOARD.square_size_m)
    np.testing.assert_allclose(corners[cols, 2], corners[0, 2] - CHECKERBOARD.square_size_m)
    # On the base below row J-L, centered in y.
    assert corners[:, 2].max() < 0.79 and corners[:, 2].min() > 0.05
    np.testing.assert_allclose(corners[:, 1].mean(), 0.0, atol=1e-9)


def _look_at(p_WEye, p_WTarget):
    z = np.asarray(p_WTarget, float) - p_WEye
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, -1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), p_WEye)


def test_rendered_checkerboard_found_where_the_corners_say():
    builder, plant, scene_graph, _ = _shelf_plant()
    scene_graph.AddRenderer("renderer", MakeRenderEngineVtk(RenderEngineVtkParams()))
    width, height, fov_y = 640, 480, np.pi / 4
    core = RenderCameraCore(
        "renderer", CameraInfo(width, height, fov_y), ClippingRange(0.05, 10.0), RigidTransform()
    )
    X_WC = _look_at(np.array([1.4, 0.15, 0.9]), np.array([0.45, 0.0, 0.52]))
    sensor = builder.AddSystem(
        RgbdSensor(
            scene_graph.world_frame_id(),
            X_WC,
            ColorRenderCamera(core, False),
            DepthRenderCamera(core, DepthRange(0.05, 10.0)),
        )
    )
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    rgba = sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(context)).data
    gray = cv2.cvtColor(np.ascontiguousarray(rgba[:, :, :3]), cv2.COLOR_RGB2GRAY)
    found, image_corners = cv2.findChessboardCorners(gray, CHECKERBOARD.inner_corners)
    assert found
    # Project the model's corners with the pinhole model.
    info = CameraInfo(width, height, fov_y)
    points_C = X_WC.inverse().multiply(checkerboard_corners_Shelf().T).T
    u = info.focal_x() * points_C[:, 0] / points_C[:, 2] + info.center_x()
    v = info.focal_y() * points_C[:, 1] / points_C[:, 2] + info.center_y()
    projected = np.stack([u, v], axis=1)
    errors = np.linalg.norm(image_corners.reshape(-1, 2) - projected, axis=1)
    assert errors.max() < 1.5, errors.max()


def test_strip_boards_flush_on_the_strips_distinct_and_coplanar():
    patterns = [board.inner_corners for board in CHECKERBOARDS]
    assert len(set(patterns)) == len(patterns)  # a detection names its board
    assert CHECKERBOARDS[0] is CHECKERBOARD
    face_x = CHECKERBOARD.X_ShelfBoard.translation()[0]
    for board in STRIP_BOARDS:
        cols, rows = board.inner_corners
        # No 180-degree symmetry (odd x even squares); too wide to fit inside the 8 x 5 board.
        assert (cols + 1 + rows + 1) % 2 == 1 and cols > CHECKERBOARD.inner_corners[0]
        np.testing.assert_allclose(board.corners_Shelf()[:, 0], face_x)
        # The row margins hold the end check: at least a square of plate beyond the squares.
        assert board.margin_m[0] >= board.square_size_m
    plates = {b.name: b for b in checkerboard_boxes() if b.name.endswith("_plate")}
    assert sorted(plates) == sorted(f"{board.name}_plate" for board in CHECKERBOARDS)
    strips = {b.name: b for b in shelf_boxes() if b.name.startswith("lip_")}
    for name, strip in (("strip_def", strips["lip_DEF"]), ("strip_ghi", strips["lip_GHI"])):
        for side in ("left", "right"):
            plate = plates[f"{name}_{side}_plate"]
            # Inside the strip's height: nothing narrows the bin openings above and below.
            assert plate.lower_m[2] >= strip.lower_m[2] - 1e-9
            assert plate.upper_m[2] <= strip.upper_m[2] + 1e-9
            # A 2 mm plate on the strip's front face, within the pod's width.
            np.testing.assert_allclose(plate.lower_m[0], strip.upper_m[0])
            assert plate.upper_m[0] - plate.lower_m[0] == pytest.approx(0.002)
            assert -0.44 < plate.lower_m[1] and plate.upper_m[1] < 0.44
    for plate in plates.values():
        for bin_name in BIN_NAMES:
            box = bin_inner_box(bin_name)
            center = box.X_ShelfBin.translation()
            assert not _boxes_overlap(
                center - box.size_m / 2, center + box.size_m / 2, plate.lower_m, plate.upper_m
            ), (plate.name, bin_name)
