import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap
from shelfpick.perception.metrics3d import (
    box_iou,
    centroid_error_m,
    label_box_iou,
    mask_centroid_W,
    volume_iou,
    voxel_counts,
    voxelize_solid,
    voxels_in_oriented_box,
)
from shelfpick.perception.voxel_grid import VoxelGrid

# 10 x 10 x 10 voxels of 1 cm over [0, 0.1)^3: centers at 0.005 + 0.01 i.
X_WBox = np.eye(4)
X_WBox[:3, 3] = [0.05, 0.05, 0.05]
GRID = VoxelGrid(X_WBox, [0.1, 0.1, 0.1], 0.01)


def at(p, yaw=0.0):
    return RigidTransform(RotationMatrix.MakeZRotation(yaw), p)


def test_voxels_in_a_box_by_hand():
    # |c - 0.05| <= 0.02 holds for centers 0.035, 0.045, 0.055, 0.065: 4 per axis.
    inside = voxels_in_oriented_box(GRID, at([0.05, 0.05, 0.05]), [0.04, 0.04, 0.04])
    assert inside.sum() == 64
    assert inside[3:7, 3:7, 3:7].all()
    # A quarter turn of a 0.06 x 0.02 x 0.02 box swaps its x and y extents.
    turned = voxels_in_oriented_box(GRID, at([0.05, 0.05, 0.05], math.pi / 2), [0.06, 0.02, 0.02])
    assert turned.sum() == 6 * 2 * 2
    assert turned[4:6, 2:8, 4:6].all()


def test_box_iou_by_hand():
    truth_pose, truth_size = at([0.05, 0.05, 0.05]), [0.04, 0.04, 0.04]
    truth = voxels_in_oriented_box(GRID, truth_pose, truth_size)
    assert box_iou(GRID, truth, truth_pose, truth_size) == 1.0
    half = truth.copy()
    half[5:, :, :] = False
    assert box_iou(GRID, half, truth_pose, truth_size) == pytest.approx(0.5)
    shell = np.zeros_like(truth)
    shell[3:7, 3:7, 7] = True  # 16 voxels just above the truth
    shell[3:7, 3:7, 6] = True  # 16 voxels of its top layer
    counts = voxel_counts(GRID, shell, truth)
    assert (counts.true_positive, counts.false_positive, counts.false_negative) == (16, 16, 48)
    assert box_iou(GRID, shell, truth_pose, truth_size) == pytest.approx(16 / 80)
    assert np.isnan(voxel_counts(GRID, np.zeros_like(truth), np.zeros_like(truth)).iou)


def test_volume_iou_with_an_inside_test_and_a_grid():
    def in_sphere(points_W):
        return np.linalg.norm(points_W - 0.05, axis=1) <= 0.021

    solid = voxelize_solid(GRID, in_sphere)
    # Brute force over the center offsets 0.005, 0.015, ... from the sphere's center.
    offsets = np.abs(np.arange(10) * 0.01 + 0.005 - 0.05)
    expected = sum(
        1
        for a in offsets
        for b in offsets
        for c in offsets
        if math.sqrt(a * a + b * b + c * c) <= 0.021
    )
    assert solid.sum() == expected
    assert volume_iou(GRID, solid, in_sphere) == 1.0
    cube = voxels_in_oriented_box(GRID, at([0.05, 0.05, 0.05]), [0.04, 0.04, 0.04])
    assert volume_iou(GRID, cube, solid) == pytest.approx(
        np.sum(cube & solid) / np.sum(cube | solid)
    )


def test_label_box_iou_of_a_map():
    label_map = LabelOccupancyMap(X_WBox, [0.1, 0.1, 0.1], LabelMapConfig(voxel_size_m=0.01))
    truth = voxels_in_oriented_box(label_map, at([0.05, 0.05, 0.05]), [0.04, 0.04, 0.04])
    rows = np.zeros((64, 40), dtype=np.float32)
    rows[:, 5] = 1.0
    label_map.add_hit_log_odds(np.flatnonzero(truth.reshape(-1)), rows)
    assert label_box_iou(label_map, 5, at([0.05, 0.05, 0.05]), [0.04, 0.04, 0.04]) == 1.0
    assert label_box_iou(label_map, 6, at([0.05, 0.05, 0.05]), [0.04, 0.04, 0.04]) == 0.0


def test_centroid_error():
    assert centroid_error_m([0.0, 0.3, 0.4], [0.0, 0.0, 0.0]) == pytest.approx(0.5)
    assert math.isnan(centroid_error_m(None, [0.0, 0.0, 0.0]))
    cube = voxels_in_oriented_box(GRID, at([0.05, 0.05, 0.05]), [0.04, 0.04, 0.04])
    np.testing.assert_allclose(mask_centroid_W(GRID, cube), [0.05, 0.05, 0.05], atol=1e-7)
    assert mask_centroid_W(GRID, np.zeros_like(cube)) is None


def test_bad_masks_are_named():
    with pytest.raises(ValueError, match="predicted has shape"):
        box_iou(GRID, np.zeros((5, 5, 5), dtype=bool), at([0, 0, 0]), [0.1, 0.1, 0.1])
    with pytest.raises(ValueError, match="boolean"):
        box_iou(GRID, np.zeros((10, 10, 10)), at([0, 0, 0]), [0.1, 0.1, 0.1])
    with pytest.raises(ValueError, match="size_m"):
        voxels_in_oriented_box(GRID, at([0, 0, 0]), [0.1, -0.1, 0.1])
