"""The target segment: plain code (``perception.target_segment``) and its System alone."""

import numpy as np

from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap
from shelfpick.perception.target_segment import (
    TargetSegmentConfig,
    target_segment,
    target_segment_mask,
)
from shelfpick.systems.target_segment import TargetSegmentSystem

TARGET, OTHER = 2, 3


def map_with(hits: dict[int, list[tuple[int, int, int]]]) -> LabelOccupancyMap:
    """A 20 x 20 x 20 map of 1 cm voxels with the given voxels hit by the given labels."""
    X_WBox = np.eye(4)
    X_WBox[:3, 3] = 0.1
    label_map = LabelOccupancyMap(
        X_WBox, [0.2, 0.2, 0.2], LabelMapConfig(voxel_size_m=0.01, num_labels=4)
    )
    for label, cells in hits.items():
        flat = np.ravel_multi_index(np.array(cells).T, label_map.grid.shape)
        delta = np.full((len(cells), label_map.num_channels), -2.0, np.float32)
        delta[:, label_map.channel_of(label)] = 2.0
        label_map.add_hit_log_odds(flat, delta)
    return label_map


def test_segment_fills_the_shells_box_down_to_the_floor_except_free_space_and_other_items():
    # The target's seen top: z = 5 over x 2..5, y 3..6 (16 voxels), and a stray voxel far away
    # (more than two voxels from it, and smaller than a tenth of it).
    top = [(x, y, 5) for x in range(2, 6) for y in range(3, 7)]
    # Another item's voxel at (2, 3, 2): the target cannot be at or under it in that column.
    label_map = map_with({TARGET: [*top, (18, 18, 0)], OTHER: [(2, 3, 2)]})
    # One column seen through (carved free) under the top: (5, 6, 0..4).
    carved = np.zeros(label_map.grid.shape, bool)
    carved[5, 6, :5] = True
    label_map.miss_count[:] = carved.reshape(-1)

    shell = target_segment_mask(label_map, TARGET, solid_completion=False)
    assert shell.sum() == 16 and not shell[18, 18, 0]  # the speck is dropped

    solid = target_segment_mask(label_map, TARGET, solid_completion=True)
    # 4 x 4 columns x 6 layers = 96, minus the 5 carved voxels, minus (2, 3, 0..2) under the other
    # item's voxel: 96 - 5 - 3 = 88.
    assert solid.sum() == 88
    assert not solid[5, 6, 0] and solid[5, 6, 5]
    assert not solid[2, 3, 2] and not solid[2, 3, 0] and solid[2, 3, 3]
    assert not solid[:, :, 6:].any() and not solid[18, 18, 0]


def test_background_voxels_on_the_targets_top_do_not_cut_its_columns():
    # The target's top at z = 5 over x 2..5, y 3..6, but two of its voxels segmented as
    # background (label 0): the columns under them are still the target's (nothing lies under
    # the bin's background), while the same voxels labelled as another item cut their columns.
    top = [(x, y, 5) for x in range(2, 6) for y in range(3, 7)]
    mislabelled = [(3, 4, 5), (4, 5, 5)]
    target_top = [cell for cell in top if cell not in mislabelled]
    with_background = map_with({TARGET: target_top, 0: mislabelled})
    solid = target_segment_mask(with_background, TARGET, solid_completion=True)
    assert solid.sum() == 96
    assert solid[3, 4, :6].all() and solid[4, 5, :6].all()
    with_item = map_with({TARGET: target_top, OTHER: mislabelled})
    assert target_segment_mask(with_item, TARGET, solid_completion=True).sum() == 96 - 12


def test_empty_map_gives_an_empty_segment():
    label_map = map_with({OTHER: [(1, 1, 1)]})
    assert not target_segment_mask(label_map, TARGET, solid_completion=True).any()


def test_segment_points_and_centroid_are_the_masks_voxel_centers():
    label_map = map_with({TARGET: [(x, 4, 5) for x in range(2, 6)]})
    segment = target_segment(label_map, TARGET, TargetSegmentConfig(solid_completion=False))
    expected = label_map.grid.centers_W(np.flatnonzero(segment.mask.reshape(-1)))
    np.testing.assert_allclose(segment.points_W, expected)
    np.testing.assert_allclose(segment.centroid_W, expected.mean(axis=0), atol=1e-7)
    assert target_segment(None, TARGET, TargetSegmentConfig()).empty


def test_system_outputs_the_segment_of_its_map_input():
    label_map = map_with({TARGET: [(x, y, 5) for x in range(2, 6) for y in range(3, 7)]})
    dut = TargetSegmentSystem(TARGET, TargetSegmentConfig(solid_completion=True))
    context = dut.CreateDefaultContext()
    dut.GetInputPort("map").FixValue(context, None)  # before the first fused frame
    assert np.all(np.isnan(dut.GetOutputPort("centroid_W").Eval(context)))
    assert dut.GetOutputPort("target_mask").Eval(context) is None
    dut.GetInputPort("map").FixValue(context, label_map)
    mask = dut.GetOutputPort("target_mask").Eval(context)
    np.testing.assert_array_equal(mask, target_segment_mask(label_map, TARGET, True))
    points = dut.GetOutputPort("target_points_W").Eval(context)
    assert points.shape == (int(mask.sum()), 3) and points.dtype == np.float32
    np.testing.assert_allclose(
        dut.GetOutputPort("centroid_W").Eval(context), points.mean(axis=0), atol=1e-6
    )
