"""Tests for models/render_labels.py: rendered label images carry catalog ids."""

from __future__ import annotations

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
    RenderLabel,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from shelfpick.models.catalog import item_by_name
from shelfpick.models.items import ITEM_BODY_NAME, add_item, item_half_extents_m
from shelfpick.models.render_labels import (
    ROBOT_RENDER_LABEL,
    SHELF_RENDER_LABEL,
    assign_render_labels,
    catalog_label_image,
)
from shelfpick.models.shelf import add_shelf, bin_inner_box_W

X_WSHELF = RigidTransform(RotationMatrix.MakeZRotation(0.2), [0.1, 0.3, 0.0])


def test_catalog_label_image_keeps_only_item_ids():
    raw = np.array(
        [[0, 1, 39, 40], [100, 101, int(RenderLabel.kEmpty), int(RenderLabel.kDontCare)]],
        dtype=np.int16,
    )
    np.testing.assert_array_equal(
        catalog_label_image(raw[:, :, None]), [[0, 1, 39, 0], [0, 0, 0, 0]]
    )
    assert catalog_label_image(raw).dtype == np.uint8
    with pytest.raises(ValueError, match="shape"):
        catalog_label_image(np.zeros((2, 2, 3), dtype=np.int16))
    with pytest.raises(ValueError, match="dtype"):
        catalog_label_image(np.zeros((2, 2), dtype=np.float32))


def _look_at(p_WEye, p_WTarget):
    z = np.asarray(p_WTarget, float) - p_WEye
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, -1.0], z)
    x /= np.linalg.norm(x)
    return RigidTransform(RotationMatrix(np.column_stack([x, np.cross(z, x), z])), p_WEye)


def test_rendered_bin_shows_the_item_id_and_nothing_else():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    shelf = add_shelf(plant, X_WSHELF)
    target = "kleenex_tissue_box"
    item = add_item(plant, target)
    # A second model stands in for the robot: its pixels must read as background.
    stand_in_robot = add_item(plant, "rawlings_baseball", instance_name="robot_stand_in")
    box_W = bin_inner_box_W("bin_H", X_WSHELF)
    p_WBin = box_W.X_ShelfBin.translation()
    floor_z = p_WBin[2] - box_W.size_m[2] / 2
    R_WBin = box_W.X_ShelfBin.rotation()
    X_WItem = RigidTransform(
        R_WBin, p_WBin + [0, 0, floor_z + item_half_extents_m(target)[2] - p_WBin[2]]
    )
    plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName(ITEM_BODY_NAME, item), X_WItem)
    # The stand-in floats in front of the bin's lower right corner, inside the view.
    p_WFront = p_WBin + R_WBin @ np.array([0.30, -0.12, -0.05])
    plant.SetDefaultFloatingBaseBodyPose(
        plant.GetBodyByName(ITEM_BODY_NAME, stand_in_robot), RigidTransform(p_WFront)
    )
    assign_render_labels(
        plant,
        scene_graph,
        {item: item_by_name(target).label},
        robot_instances=[stand_in_robot],
        shelf_instances=[shelf],
    )
    plant.Finalize()
    scene_graph.AddRenderer("renderer", MakeRenderEngineVtk(RenderEngineVtkParams()))
    # 0.7 m in front of the bin's front plane, looking at the bin center.
    p_WEye = p_WBin + R_WBin @ np.array([box_W.size_m[0] / 2 + 0.7, 0.0, 0.05])
    core = RenderCameraCore(
        "renderer", CameraInfo(320, 240, np.pi / 4), ClippingRange(0.05, 5.0), RigidTransform()
    )
    sensor = builder.AddSystem(
        RgbdSensor(
            scene_graph.world_frame_id(),
            _look_at(p_WEye, p_WBin),
            ColorRenderCamera(core, False),
            DepthRenderCamera(core, DepthRange(0.05, 5.0)),
        )
    )
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    sensor_context = sensor.GetMyContextFromRoot(context)
    raw = sensor.label_image_output_port().Eval(sensor_context).data
    depth = sensor.depth_image_32F_output_port().Eval(sensor_context).data
    labels = catalog_label_image(raw)
    target_id = item_by_name(target).label
    assert np.count_nonzero(labels == target_id) > 500
    assert set(np.unique(labels)) == {0, target_id}
    raw_ids = set(np.unique(raw))
    assert int(SHELF_RENDER_LABEL) in raw_ids and int(ROBOT_RENDER_LABEL) in raw_ids
    # Robot and shelf pixels all read as background.
    is_robot_or_shelf = np.isin(raw[:, :, 0], [int(ROBOT_RENDER_LABEL), int(SHELF_RENDER_LABEL)])
    assert np.all(labels[is_robot_or_shelf] == 0)
    # The item is about 0.7-1.0 m away.
    item_depths = depth[:, :, 0][labels == target_id]
    assert 0.6 < np.median(item_depths) < 1.1
