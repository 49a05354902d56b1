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


def test_background_voxels_on_the_targets_top_do_not_cut_its_columns():
    # The target's top at z = 5 over x 2..5, y 3..6, but two of its voxels segmented as
    # background (label 0): the columns under them are still the target's (nothing lies under
    # the bin's background), while the same voxels labelled as another item cut their columns.
    top = [(x, y, 5) for x in range(2, 6) for y in range(3, 7)]
    mislabelled = [(3, 4, 5), (4, 5, 5)]
    target_top = [cell for cell in top if cell not in mislabelled]
    with_background = map_with({TARGET: target_top, 0: mislabelled})
    solid = target_segment_mask(with_background, TARGET, complete=True)
    assert solid.sum() == 96
    assert solid[3, 4, :6].all() and solid[4, 5, :6].all()
    with_item = map_with({TARGET: target_top, OTHER: mislabelled})
    assert target_segment_mask(with_item, TARGET, complete=True).sum() == 96 - 12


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


def test_sensor_faults_sit_between_the_camera_and_perception_only_when_on():
    from pathlib import Path

    from shelfpick.scenarios.pick_runner import build_pick_diagram
    from shelfpick.scenarios.schema import load_scenario

    scenario = load_scenario(Path(__file__).parents[1] / "scenarios" / "paper_dumbbell.yaml")
    scenario.camera.width, scenario.camera.height = 32, 24
    clean = build_pick_diagram(scenario, segmenter="oracle")
    assert clean.sensor_faults is None
    assert not clean.diagram.HasSubsystemNamed("sensor_faults")
    scenario.faults.depth_noise_k_per_m = 0.0016
    scenario.faults.extra_rgb_depth_lag_frames = 2
    faulty = build_pick_diagram(scenario, segmenter="oracle")
    assert faulty.diagram.GetSubsystemByName("sensor_faults") is faulty.sensor_faults
    timing = faulty.diagram.GetSubsystemByName("rgbd_timing")
    assert timing.config.lag_frames == 3  # the sensor's one frame + two
    # Perception reads the faulty frames: the timing model's inputs come from the fault system.
    connections = faulty.diagram.connection_map()
    sources = {
        connections[(timing, timing.GetInputPort(name).get_index())]
        for name in ("color_image", "depth_image", "X_WC")
    }
    assert {system.get_name() for system, _ in sources} == {"sensor_faults"}
