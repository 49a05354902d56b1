"""Declutter planning (planning/declutter.py) on scripted maps: which item hides the unseen part of
the bin, and where it can be set down."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from shelfpick.planning.declutter import (
    NO_LABEL,
    find_occluder,
    item_mask,
    offset_grasp,
    set_down_shift,
    width_axis_W,
)
from shelfpick.planning.grasp import GraspDecision
from shelfpick.planning.view_information import MapGrid

VOXEL_M = 0.01
SHAPE = (40, 30, 20)  # x: depth (open side at +x), y: width, z: up
SIZE_M = np.array(SHAPE) * VOXEL_M
BOX = 7
OTHER = 9
CAMERA_W = np.array([1.0, 0.0, 0.1])  # in front of the open side, a little above


def _scene(observed_everywhere: bool = False):
    """A box item standing at the front left, the space behind it unobserved, the rest free."""
    labels = np.full(SHAPE, NO_LABEL, dtype=np.int16)
    labels[25:33, 3:13, 0:10] = BOX
    observed = np.ones(SHAPE, dtype=bool)
    if not observed_everywhere:
        observed[0:25, 3:13, 0:9] = False  # its shadow
        observed[26:32, 4:12, 0:9] = False  # its inside
    grid = MapGrid(
        X_WBox=np.eye(4), size_m=SIZE_M, voxel_size_m=VOXEL_M,
        occupancy_log_odds=np.where(labels != NO_LABEL, 3.0, -2.0).reshape(-1),
        target_log_odds=np.full(labels.size, -2.0), observed=observed.reshape(-1),
    )
    return grid, labels


def test_the_item_in_front_of_the_unobserved_space_is_the_occluder():
    grid, labels = _scene()
    labels[5:8, 20:25, 0:5] = OTHER  # an item behind, in the open
    occluder = find_occluder(grid, labels.reshape(-1), CAMERA_W)
    assert occluder is not None and occluder.label == BOX
    assert occluder.hidden_voxels > 0
    np.testing.assert_allclose(np.unique(occluder.points_W[:, 1].round(3)),
                               (np.arange(3, 13) + 0.5) * VOXEL_M - SIZE_M[1] / 2)
    assert occluder.record()["num_voxels"] == len(occluder.points_W)


def test_nothing_unobserved_or_nothing_in_front_finds_no_occluder():
    grid, labels = _scene(observed_everywhere=True)
    assert find_occluder(grid, labels.reshape(-1), CAMERA_W) is None
    grid, labels = _scene()
    # The occluder's label ignored (say, it is the background): nothing movable hides anything.
    assert find_occluder(grid, labels.reshape(-1), CAMERA_W, ignore_labels=(BOX,)) is None


def test_a_speck_of_the_label_elsewhere_is_not_part_of_the_item():
    _, labels = _scene()
    labels[0, 28, 15] = BOX
    mask = item_mask(labels, BOX)
    assert not mask[0, 28, 15] and mask[25:33, 3:13, 0:10].all()


def test_the_item_is_set_down_beside_where_it_stood_on_free_floor():
    grid, labels = _scene()
    shift_m = set_down_shift(grid, labels.reshape(-1), BOX, clearance_m=0.02, step_m=0.01)
    # At least 3/4 of its 0.10 m width, the smallest shift that fits (to the right: the left has
    # no room).
    assert shift_m == pytest.approx(0.08)
    # Room for fingers too wide for the bin: nowhere.
    assert set_down_shift(grid, labels.reshape(-1), BOX, clearance_m=0.12) is None


def test_an_item_or_unobserved_space_beside_it_blocks_the_set_down():
    grid, labels = _scene()
    labels[25:33, 13:30, 0:3] = OTHER
    assert set_down_shift(grid, labels.reshape(-1), BOX, clearance_m=0.02) is None
    with pytest.raises(ValueError, match="no voxel of the occluder's label 5"):
        set_down_shift(grid, labels.reshape(-1), 5)


def test_the_set_down_grasp_moves_every_point_of_the_way_in_and_keeps_its_orientation():
    grid, _ = _scene()
    grasp = GraspDecision(
        arm="left", X_WToolGrasp=RigidTransform(RollPitchYaw(0.1, 0.2, 0.3), [0.1, 0.2, 0.3]),
        p_WToolAbove=np.array([0.1, 0.2, 0.35]), p_WToolPregrasp=np.array([0.5, 0.2, 0.35]),
        finger_open_m=0.08, finger_closed_m=0.02, item_width_m=0.1, item_height_m=0.1,
        lift_m=0.05, pitch_rad=0.0, tool_above_item_bottom_m=0.05,
    )
    offset_W = 0.05 * width_axis_W(grid)
    moved = offset_grasp(grasp, offset_W)
    np.testing.assert_allclose(moved.X_WToolGrasp.translation(), [0.1, 0.25, 0.3])
    np.testing.assert_allclose(moved.p_WToolAbove, [0.1, 0.25, 0.35])
    np.testing.assert_allclose(moved.p_WToolPregrasp, [0.5, 0.25, 0.35])
    assert moved.p_WToolEntry is None
    np.testing.assert_array_equal(moved.X_WToolGrasp.rotation().matrix(),
                                  grasp.X_WToolGrasp.rotation().matrix())
