"""Tests of the pick runner's pieces that run without a simulation: the target segment."""

import numpy as np
import pytest

from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap
from shelfpick.scenarios.pick_runner import resolve_segmenter, target_segment_mask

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

    shell = target_segment_mask(label_map, TARGET, complete=False)
    assert shell.sum() == 16 and not shell[18, 18, 0]  # the speck is dropped

    solid = target_segment_mask(label_map, TARGET, complete=True)
    # 4 x 4 columns x 6 layers = 96, minus the 5 carved voxels, minus (2, 3, 0..2) under the other
    # item's voxel: 96 - 5 - 3 = 88.
    assert solid.sum() == 88
    assert not solid[5, 6, 0] and solid[5, 6, 5]
    assert not solid[2, 3, 2] and not solid[2, 3, 0] and solid[2, 3, 3]
    assert not solid[:, :, 6:].any() and not solid[18, 18, 0]


def test_empty_map_gives_an_empty_segment():
    label_map = map_with({OTHER: [(1, 1, 1)]})
    assert not target_segment_mask(label_map, TARGET, complete=True).any()


def test_segmenter_choice_is_checked():
    assert resolve_segmenter("oracle", None) == "oracle"
    with pytest.raises(ValueError, match="'cnn'"):
        resolve_segmenter("cnn", None)


def test_missing_fcn_checkpoint_is_an_error_not_an_oracle_fallback(tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        resolve_segmenter("fcn", missing)


def test_run_arguments_parse_with_their_defaults():
    import argparse

    from shelfpick.scenarios.pick_runner import add_pick_arguments

    parser = argparse.ArgumentParser()
    add_pick_arguments(parser)
    args = parser.parse_args(["scenarios/paper_dumbbell.yaml", "--segmenter", "oracle"])
    assert args.scenario == "scenarios/paper_dumbbell.yaml"
    assert args.segmenter == "oracle" and args.out is None and not args.no_meshcat
    assert args.max_sim_time == 120.0
    with pytest.raises(SystemExit):
        parser.parse_args(["--segmenter", "cnn"])
