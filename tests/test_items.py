"""Tests for models/items.py, models/scene.py and the generated item SDFs."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import Box, Cylinder, Role, SceneGraph, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from shelfpick.models.catalog import item_by_label, item_by_name, item_names, label_palette_rgb
from shelfpick.models.items import (
    ITEM_BODY_NAME,
    add_item,
    item_half_extents_m,
    item_spatial_inertia,
    item_url,
)
from shelfpick.models.scene import DROP_HEIGHT_M, add_bin_contents, sample_drop_poses
from shelfpick.models.shelf import add_shelf, bin_inner_box_W

X_WSHELF = RigidTransform([0.3, -0.1, 0.0])


def _shape_points_G(shape) -> np.ndarray:
    """Points whose bounding box is the shape's bounding box, in the geometry frame."""
    if isinstance(shape, Box):
        half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
        return signs * half
    if isinstance(shape, Cylinder):
        angles = np.linspace(0, 2 * np.pi, 72, endpoint=False)
        ring = np.stack([shape.radius() * np.cos(angles), shape.radius() * np.sin(angles)], axis=1)
        return np.concatenate(
            [
                np.column_stack([ring, np.full(72, z)])
                for z in (-shape.length() / 2, shape.length() / 2)
            ]
        )
    if isinstance(shape, Sphere):
        return np.concatenate([np.eye(3), -np.eye(3)]) * shape.radius()
    raise AssertionError(f"unexpected collision shape {shape}")


def _parse_all_items():
    plant = MultibodyPlant(time_step=1e-3)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    instances = {name: add_item(plant, name) for name in item_names()}
    plant.Finalize()
    return plant, scene_graph, instances


def test_item_url_and_unknown_item():
    assert item_url("rawlings_baseball") == "package://shelfpick/items/rawlings_baseball.sdf"
    with pytest.raises(KeyError, match="rawlings_basebal"):
        item_url("rawlings_basebal")
    np.testing.assert_allclose(item_half_extents_m("crayola_24_ct"), [0.05, 0.0375, 0.0175])


def test_every_item_parses_with_catalog_mass_inertia_and_geometry():
    plant, scene_graph, instances = _parse_all_items()
    inspector = scene_graph.model_inspector()
    assert len(instances) == 39
    for name, instance in instances.items():
        item = item_by_name(name)
        body = plant.GetBodyByName(ITEM_BODY_NAME, instance)
        assert body.is_floating_base_body()
        M = body.default_spatial_inertia()
        np.testing.assert_allclose(body.default_mass(), item.mass_kg, rtol=1e-6, err_msg=name)
        assert M.IsPhysicallyValid(), name
        I_com = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        assert np.all(np.linalg.eigvalsh(I_com) > 0), name
        # The center of mass is near the bounding-box center.
        assert np.all(np.abs(M.get_com()) < item_half_extents_m(name)), name
        collisions = plant.GetCollisionGeometriesForBody(body)
        assert len(collisions) >= 1, name
        frame_id = plant.GetBodyFrameIdOrThrow(body.index())
        assert len(inspector.GetGeometries(frame_id, Role.kPerception)) >= 1, name
        points_B = np.concatenate(
            [
                inspector.GetPoseInFrame(g).multiply(_shape_points_G(inspector.GetShape(g)).T).T
                for g in collisions
            ]
        )
        extent = points_B.max(axis=0) - points_B.min(axis=0)
        np.testing.assert_allclose(extent, item.dims_m, rtol=0.10, err_msg=name)
        # Bounding box centered on the body origin.
        np.testing.assert_allclose(
            (points_B.max(axis=0) + points_B.min(axis=0)) / 2, 0.0, atol=0.1 * max(item.dims_m)
        )


def test_inertia_of_a_plain_box_is_the_solid_box_formula():
    M = item_spatial_inertia("crayola_24_ct")  # 0.10 x 0.075 x 0.035 m, 0.130 kg
    I_BBo = M.CalcRotationalInertia().CopyToFullMatrix3()
    m, (x, y, z) = 0.130, (0.10, 0.075, 0.035)
    np.testing.assert_allclose(
        np.diag(I_BBo), m / 12 * np.array([y * y + z * z, x * x + z * z, x * x + y * y]), rtol=1e-9
    )


def test_duplicate_items_get_suffixed_instances():
    plant = MultibodyPlant(time_step=1e-3)
    first = add_item(plant, "rawlings_baseball")
    second = add_item(plant, "rawlings_baseball")
    named = add_item(plant, "rawlings_baseball", instance_name="ball_three")
    assert plant.GetModelInstanceName(first) == "rawlings_baseball"
    assert plant.GetModelInstanceName(second) == "rawlings_baseball_1"
    assert plant.GetModelInstanceName(named) == "ball_three"
    with pytest.raises(ValueError, match="ball_three"):
        add_item(plant, "rawlings_baseball", instance_name="ball_three")


def _item_corners_W(name: str, X_WItem: RigidTransform) -> np.ndarray:
    half = item_half_extents_m(name)
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    return X_WItem.multiply((signs * half).T).T


def test_sample_drop_poses_inside_bin_and_apart():
    rng = np.random.default_rng(7)
    box_W = bin_inner_box_W("bin_H", X_WSHELF)
    names = [
        "kleenex_tissue_box",
        "rawlings_baseball",
        "crayola_24_ct",
        "creativity_chenille_stems",
        "dove_beauty_bar",
        "rawlings_baseball",
    ]
    poses = sample_drop_poses(rng, box_W, names)
    assert len(poses) == len(names)
    floor_z = box_W.X_ShelfBin.translation()[2] - box_W.size_m[2] / 2
    for name, X_WItem in zip(names, poses, strict=True):
        corners_W = _item_corners_W(name, X_WItem)
        assert box_W.contains(corners_W).all(), name
        assert corners_W[:, 2].min() >= floor_z + DROP_HEIGHT_M - 1e-9  # a little above the floor
    with pytest.raises(ValueError, match="does not fit"):
        sample_drop_poses(rng, box_W, ["kleenex_paper_towels"] * 12)


def test_stacked_drop_poses_rest_on_a_flat_top_under_their_center():
    box_W = bin_inner_box_W("bin_H", X_WSHELF)
    names = [
        "kleenex_tissue_box",
        "up_glucose_bottle",
        "cherokee_easy_tee_shirt",
        "rawlings_baseball",
        "elmers_washable_no_run_school_glue",
        "crayola_24_ct",
        "dove_beauty_bar",
    ]
    num_stacked = 0
    for seed in range(8):
        poses = sample_drop_poses(np.random.default_rng(seed), box_W, names)
        boxes = []  # (catalog name, AABB lower corner, upper corner) in the bin frame
        for name, X_WItem in zip(names, poses, strict=True):
            X_BinItem = box_W.X_ShelfBin.inverse() @ X_WItem
            half = np.abs(X_BinItem.rotation().matrix()) @ item_half_extents_m(name)
            boxes.append((name, X_BinItem.translation() - half, X_BinItem.translation() + half))
        for name, lower, upper in boxes:
            if lower[2] < -box_W.half_size_m[2] + DROP_HEIGHT_M + 1e-6:
                continue  # on the floor
            num_stacked += 1
            center = (lower + upper) / 2
            supports = [
                other
                for other, other_lower, other_upper in boxes
                if abs(other_upper[2] + DROP_HEIGHT_M - lower[2]) < 1e-9
                and np.all(other_lower[:2] <= center[:2])
                and np.all(center[:2] <= other_upper[:2])
            ]
            assert supports, (seed, name)
            assert all(item_by_name(other).shape in ("box", "slab") for other in supports)
    assert num_stacked > 0  # the bin is crowded enough to stack


def test_dropped_items_come_to_rest_inside_the_bin():
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=2e-3)
    add_shelf(plant, X_WSHELF)
    # No ball here: on the flat floor a bumped sphere keeps rolling (there is no rolling friction).
    names = [
        "folgers_classic_roast_coffee",
        "cherokee_easy_tee_shirt",
        "crayola_24_ct",
        "fitness_gear_3lb_dumbbell",
        "rolodex_jumbo_pencil_cup",
    ]
    instances = add_bin_contents(plant, "bin_H", X_WSHELF, names, np.random.default_rng(3))
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(1.0)
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    box_W = bin_inner_box_W("bin_H", X_WSHELF)
    floor_z = box_W.X_ShelfBin.translation()[2] - box_W.size_m[2] / 2
    for name, instance in zip(names, instances, strict=True):
        body = plant.GetBodyByName(ITEM_BODY_NAME, instance)
        X_WB = plant.EvalBodyPoseInWorld(plant_context, body)
        V_WB = plant.EvalBodySpatialVelocityInWorld(plant_context, body)
        assert box_W.contains(X_WB.translation())[0], name
        assert X_WB.translation()[2] > floor_z, name
        assert np.linalg.norm(V_WB.translational()) < 0.02, (name, V_WB)


def test_label_palette_is_the_catalog_colors_and_distinct():
    palette = label_palette_rgb(40)
    assert palette.shape == (40, 3) and palette.dtype == np.uint8
    np.testing.assert_array_equal(palette[0], [128, 128, 128])
    for label in (1, 17, 39):
        expected = np.round(np.array(item_by_label(label).colors[0]) * 255).astype(np.uint8)
        np.testing.assert_array_equal(palette[label], expected)
    assert len({tuple(color) for color in palette}) == 40
    # Labels beyond the catalog get a fixed hue cycle.
    np.testing.assert_array_equal(label_palette_rgb(42)[:40], palette)
    assert len({tuple(color) for color in label_palette_rgb(42)}) == 42
