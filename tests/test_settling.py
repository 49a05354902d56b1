"""Dropped items settle inside their bins: the drop height of ``models/scene.py`` under physics."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from shelfpick.models.items import ITEM_BODY_NAME, add_item, item_half_extents_m
from shelfpick.models.scene import DROP_HEIGHT_M, sample_drop_poses
from shelfpick.models.shelf import add_shelf, bin_inner_box_W

# Scene 6 of `shelfpick scenes --seed 1`: the shelf displaced, an 18 g toothbrush alone in bin_K on
# its long edge. Dropped from 1.5 cm it bounced up at 1.3 m/s (faster than it landed) and left the
# shelf over bin_K's 3 cm lip; at the nominal shelf pose it stayed in but slid 9 cm.
X_WSHELF_SCENE_006 = RigidTransform(
    RollPitchYaw(0.0, 0.0, np.deg2rad(0.656)), np.array([-0.0398, 0.0017, 0.0])
)
TOOTHBRUSH = "oral_b_toothbrush_red"
R_BIN_TOOTHBRUSH = RotationMatrix.MakeZRotation(np.deg2rad(110.2)) @ RotationMatrix.MakeXRotation(
    np.pi / 2
)
P_BIN_TOOTHBRUSH_XY_M = (0.0388, -0.0191)


def test_sampled_items_start_the_drop_height_above_the_floor():
    box_W = bin_inner_box_W("bin_K", X_WSHELF_SCENE_006)
    (X_WItem,) = sample_drop_poses(np.random.default_rng(0), box_W, [TOOTHBRUSH])
    X_BinItem = box_W.X_ShelfBin.inverse() @ X_WItem
    half_aabb = np.abs(X_BinItem.rotation().matrix()) @ item_half_extents_m(TOOTHBRUSH)
    bottom_m = X_BinItem.translation()[2] - half_aabb[2]
    np.testing.assert_allclose(bottom_m, -box_W.half_size_m[2] + DROP_HEIGHT_M, atol=1e-9)


# The scenarios' plant (5 ms, "similar") and the earlier one (2 ms, "sap").
@pytest.mark.parametrize("time_step, approximation", [(0.005, "similar"), (0.002, "sap")])
def test_light_item_dropped_on_its_edge_stays_where_it_lands(time_step, approximation):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation=approximation),
        builder,
    )
    add_shelf(plant, X_WSHELF_SCENE_006)
    body = plant.GetBodyByName(ITEM_BODY_NAME, add_item(plant, TOOTHBRUSH))
    box_W = bin_inner_box_W("bin_K", X_WSHELF_SCENE_006)
    half_aabb = np.abs(R_BIN_TOOTHBRUSH.matrix()) @ item_half_extents_m(TOOTHBRUSH)
    p_BinItem = np.array(
        [*P_BIN_TOOTHBRUSH_XY_M, -box_W.half_size_m[2] + DROP_HEIGHT_M + half_aabb[2]]
    )
    X_WItem0 = box_W.X_ShelfBin @ RigidTransform(R_BIN_TOOTHBRUSH, p_BinItem)
    plant.SetDefaultFloatingBaseBodyPose(body, X_WItem0)
    plant.Finalize()
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.5)  # it lands at 20 ms; ejected, it was over the lip by 0.36 s
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    X_WItem = plant.EvalBodyPoseInWorld(plant_context, body)
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    corners_W = X_WItem.multiply((signs * item_half_extents_m(TOOTHBRUSH)).T).T
    assert box_W.contains(corners_W, margin_m=-0.002).all()
    slide_m = np.linalg.norm((X_WItem.translation() - X_WItem0.translation())[:2])
    assert slide_m < 0.005, slide_m
    V_WItem = plant.EvalBodySpatialVelocityInWorld(plant_context, body)
    assert np.linalg.norm(V_WItem.translational()) < 0.02, V_WItem
