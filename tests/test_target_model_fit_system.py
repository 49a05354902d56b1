"""TargetModelFitSystem alone: the fit of its map input, once per map, and None without one."""

import dataclasses

import numpy as np
from test_model_fit import (
    BIN_BOX,
    BIN_SIZE_M,
    COFFEE,
    HOOKS,
    VOXEL_M,
    X_WBIN,
    ELEVATED_CAMERA_Bin,
    item,
    synthesize_codes,
)

from shelfpick.models.catalog import item_by_name
from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap
from shelfpick.perception.model_fit import fit_model_to_map
from shelfpick.systems.target_model_fit import TargetModelFitSystem

TARGET, OTHER = 2, 3


def coffee_map() -> LabelOccupancyMap:
    target = item(*COFFEE, (0.0, 0.04), yaw_deg=35.0)
    neighbour = item(*HOOKS, (0.0, 0.04 - 0.052 - 0.0525))
    target_codes, free_codes, other_codes = synthesize_codes([target, neighbour],
                                                             ELEVATED_CAMERA_Bin)
    label_map = LabelOccupancyMap(X_WBIN, BIN_SIZE_M, LabelMapConfig(VOXEL_M, num_labels=4))
    for codes, label in ((target_codes, TARGET), (other_codes, OTHER)):
        delta = np.full((codes.size, label_map.num_channels), -2.0, np.float32)
        delta[:, label] = 2.0
        label_map.add_hit_log_odds(codes, delta)
    label_map.add_miss(free_codes)
    label_map.miss_count[free_codes] = 1
    return label_map


def test_the_system_outputs_the_fit_of_its_map_and_the_other_items_voxels():
    catalog_item = dataclasses.replace(item_by_name("folgers_classic_roast_coffee"), label=TARGET)
    dut = TargetModelFitSystem(catalog_item)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("map").FixValue(context, None)
    dut.GetInputPort("target_bin_box_W").FixValue(context, BIN_BOX)
    assert dut.GetOutputPort("target_fit").Eval(context) is None
    assert dut.GetOutputPort("obstacle_points_W").Eval(context).shape == (0, 3)

    label_map = coffee_map()
    dut.GetInputPort("map").FixValue(context, label_map)
    fit = dut.GetOutputPort("target_fit").Eval(context)
    expected = fit_model_to_map(label_map, catalog_item, BIN_BOX)
    assert fit.ok
    np.testing.assert_allclose(fit.X_WModel, expected.X_WModel)
    obstacles_W = dut.GetOutputPort("obstacle_points_W").Eval(context)
    assert len(obstacles_W) > 0
    # Every obstacle is a voxel of the other item.
    voxels, inside = label_map.grid.points_to_voxels(obstacles_W)
    assert inside.all()
    assert np.all(label_map.label_flat()[voxels] == OTHER)
    # The cache: the same map gives the same object, without fitting again.
    assert dut.GetOutputPort("target_fit").Eval(context) is fit


def test_target_voxels_the_fit_set_aside_are_obstacles():
    # The segmenter called the blister pack the crayons too: the fit keeps the crayons' blob,
    # and the pack's voxels, labelled the target, are in the grasp's way as another item's.
    catalog_item = dataclasses.replace(item_by_name("crayola_24_ct"), label=TARGET)
    target = item(catalog_item.shape, catalog_item.dims_m, (-0.03, -0.09), yaw_deg=10.0)
    neighbour = item(*HOOKS, (0.0, 0.06))
    target_codes, free_codes, other_codes = synthesize_codes([target, neighbour])
    label_map = LabelOccupancyMap(X_WBIN, BIN_SIZE_M, LabelMapConfig(VOXEL_M, num_labels=4))
    codes = np.concatenate([target_codes, other_codes])
    delta = np.full((codes.size, label_map.num_channels), -2.0, np.float32)
    delta[:, TARGET] = 2.0
    label_map.add_hit_log_odds(codes, delta)
    label_map.add_miss(free_codes)
    label_map.miss_count[free_codes] = 1
    dut = TargetModelFitSystem(catalog_item)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("map").FixValue(context, label_map)
    dut.GetInputPort("target_bin_box_W").FixValue(context, BIN_BOX)
    assert not fit_model_to_map(label_map, catalog_item, BIN_BOX).ok
    fit = dut.GetOutputPort("target_fit").Eval(context)
    assert fit.ok and fit.num_target_voxels == target_codes.size
    obstacles_W = dut.GetOutputPort("obstacle_points_W").Eval(context)
    voxels, inside = label_map.grid.points_to_voxels(obstacles_W)
    assert inside.all()
    np.testing.assert_array_equal(np.sort(voxels), np.sort(other_codes))


def test_no_bin_box_yet_means_no_fit():
    dut = TargetModelFitSystem(item_by_name("folgers_classic_roast_coffee"))
    context = dut.CreateDefaultContext()
    dut.GetInputPort("map").FixValue(context, coffee_map())
    dut.GetInputPort("target_bin_box_W").FixValue(context, None)
    assert dut.GetOutputPort("target_fit").Eval(context) is None
