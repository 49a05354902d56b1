import math

import numpy as np
import pytest

from shelfpick.perception.camera_model import CameraIntrinsics, SceneBox, look_at, render_boxes
from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap
from shelfpick.perception.map_integrator import integrate_frame
from shelfpick.perception.metrics3d import box_iou
from shelfpick.perception.solid_completion import (
    SolidCompletionConfig,
    complete_solid,
    interior_candidates,
)

SHAPE = (5, 5, 5)
TARGET = 2


def flat(i, j, k):
    return np.ravel_multi_index((i, j, k), SHAPE)


def hand_built_map():
    """A 5^3 grid of 1 cm voxels with counters set by hand around the shell voxel A."""
    label_map = LabelOccupancyMap(
        np.eye(4), [0.05, 0.05, 0.05], LabelMapConfig(voxel_size_m=0.01, num_labels=4)
    )
    rows = np.zeros((2, 4), dtype=np.float32)
    rows[0, TARGET] = 1.0  # A = (2, 2, 2): the target's shell.
    rows[1, 1] = 1.0  # E = (2, 1, 2): occupied by another label.
    label_map.add_hit_log_odds(np.array([flat(2, 2, 2), flat(2, 1, 2)]), rows)

    def evidence(voxel, shadow, blocked, miss=0):
        label_map.shadow_count[voxel, TARGET] = shadow
        label_map.blocked_count[voxel] = blocked
        label_map.miss_count[voxel] = miss

    evidence(flat(3, 2, 2), 3, 3)  # B: shadowed by the target in every blocked view.
    evidence(flat(1, 2, 2), 2, 3)  # C: one blocked view saw something else in front.
    evidence(flat(2, 3, 2), 3, 3, miss=1)  # D: carved once.
    evidence(flat(2, 1, 2), 3, 3)  # E: another label's voxel.
    evidence(flat(2, 2, 3), 1, 1)  # G: too few views.
    evidence(flat(0, 0, 0), 3, 3)  # F: like B, but away from the shell.
    return label_map


def filled_set(mask):
    return {tuple(int(x) for x in ijk) for ijk in np.argwhere(mask)}


def test_completion_rules_by_hand():
    label_map = hand_built_map()
    assert filled_set(complete_solid(label_map, TARGET)) == {(3, 2, 2)}
    candidates = interior_candidates(label_map, TARGET).reshape(SHAPE)
    assert filled_set(candidates) == {(3, 2, 2), (0, 0, 0)}
    loose = SolidCompletionConfig(min_shadow_fraction=0.5, max_miss_count=1, min_shadow_views=1)
    assert filled_set(complete_solid(label_map, TARGET, loose)) == {
        (3, 2, 2),
        (1, 2, 2),
        (2, 3, 2),
        (2, 2, 3),
    }
    everything = SolidCompletionConfig(keep_connected_to_surface=False, include_surface=True)
    assert filled_set(complete_solid(label_map, TARGET, everything)) == {
        (2, 2, 2),
        (3, 2, 2),
        (0, 0, 0),
    }


def test_completion_of_an_unseen_label_is_empty_and_bad_config_is_named():
    label_map = hand_built_map()
    assert not complete_solid(label_map, 3).any()
    with pytest.raises(ValueError, match="min_shadow_fraction"):
        complete_solid(label_map, TARGET, SolidCompletionConfig(min_shadow_fraction=1.5))
    with pytest.raises(ValueError, match="label must be"):
        complete_solid(label_map, 7)


def pose(p, yaw=0.0):
    X = np.eye(4)
    X[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
    X[:3, 3] = p
    return X


def test_multi_view_box_iou_grows_and_completion_reaches_0_7():
    # A bin 0.45 deep (x), 0.30 wide and high, its opening at x = 0, with a 12 x 9 x 8 cm box
    # (label 5) standing on the floor, turned 23 degrees.
    X_WBin = pose([0.225, 0.0, 0.15])
    bin_size = [0.45, 0.30, 0.30]
    walls = [
        SceneBox(pose([0.225, 0.0, -0.01]), (0.45, 0.30, 0.02), 0),
        SceneBox(pose([0.46, 0.0, 0.15]), (0.02, 0.30, 0.30), 0),
        SceneBox(pose([0.225, 0.16, 0.15]), (0.45, 0.02, 0.30), 0),
        SceneBox(pose([0.225, -0.16, 0.15]), (0.45, 0.02, 0.30), 0),
        SceneBox(pose([0.225, 0.0, 0.31]), (0.45, 0.30, 0.02), 0),
    ]
    X_WTarget = pose([0.22, 0.02, 0.04], 0.4)
    target_size = (0.12, 0.09, 0.08)
    scene = walls + [SceneBox(X_WTarget, target_size, 5)]
    intrinsics = CameraIntrinsics.from_fov_y(320, 240, math.radians(45.0))
    # Low front, high left, high right, top: all through the bin's opening.
    viewpoints = [[-0.30, 0.0, 0.12], [-0.25, 0.20, 0.28], [-0.25, -0.20, 0.28], [-0.20, 0.0, 0.40]]
    label_map = LabelOccupancyMap(
        X_WBin, bin_size, LabelMapConfig(voxel_size_m=0.005, shadow_thickness_m=0.12)
    )
    surface_iou, solid_iou = [], []
    for p_WCamera in viewpoints:
        X_WC = look_at(p_WCamera, X_WTarget[:3, 3])
        frame = render_boxes(scene, intrinsics, X_WC, true_label_probability=0.9)
        integrate_frame(label_map, frame.depth, frame.probabilities, intrinsics, X_WC)
        surface_iou.append(box_iou(label_map, label_map.occupied_mask(5), X_WTarget, target_size))
        solid_iou.append(box_iou(label_map, complete_solid(label_map, 5), X_WTarget, target_size))
    # Measured: surface 0.045, 0.055, 0.086, 0.087 (the paper: about 0.05 then 0.11); solid 0.0
    # (the fill needs 2 views), then 0.73, 0.86, 0.86.
    assert all(b >= a for a, b in zip(surface_iou, surface_iou[1:], strict=False))
    assert surface_iou[-1] > surface_iou[0] + 0.02
    assert surface_iou[-1] < 0.2
    assert solid_iou[-1] >= 0.7
    assert solid_iou[-1] > 4 * surface_iou[-1]
