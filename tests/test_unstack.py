"""Unstack planning (planning/unstack.py) on scripted maps: which item lies on the target, and
where in the bin it can be set down."""

import numpy as np
import pytest
from pydrake.math import RigidTransform

from shelfpick.planning.declutter import NO_LABEL
from shelfpick.planning.grasp_layout import TargetBox
from shelfpick.planning.unstack import (
    UnstackConfig,
    find_resting_item,
    set_down_offset_Box,
    target_solid_mask,
)
from shelfpick.planning.view_information import MapGrid

VOXEL_M = 0.01
SHAPE = (40, 30, 20)  # x: depth (open side at +x), y: width, z: up
SIZE_M = np.array(SHAPE) * VOXEL_M
TARGET = 3
ON_TOP = 7
BESIDE = 9
BACKGROUND = 0


def _grid(labels, observed=None) -> MapGrid:
    observed = np.ones(SHAPE, dtype=bool) if observed is None else observed
    return MapGrid(
        X_WBox=np.eye(4), size_m=SIZE_M, voxel_size_m=VOXEL_M,
        occupancy_log_odds=np.where(labels != NO_LABEL, 3.0, -2.0).reshape(-1),
        target_log_odds=np.where(labels == TARGET, 3.0, -2.0).reshape(-1),
        observed=observed.reshape(-1),
    )


def _scene():
    """A flat target on the floor at the front, an item beside it on the floor, the rest free."""
    labels = np.full(SHAPE, NO_LABEL, dtype=np.int16)
    labels[:, :, 0] = BACKGROUND  # the floor's surface layer
    labels[20:36, 8:22, 1:4] = TARGET
    labels[22:30, 24:29, 1:6] = BESIDE
    return labels


def _center_W(i, j, k):
    return (np.array([i, j, k]) + 0.5) * VOXEL_M - SIZE_M / 2


def test_an_item_lying_on_the_target_is_found_and_one_beside_it_is_not():
    labels = _scene()
    assert find_resting_item(_grid(labels), labels, TARGET, ignore_labels=(BACKGROUND,)) is None
    labels[24:30, 10:16, 4:8] = ON_TOP  # on the target's top layer (z = 3)
    item = find_resting_item(_grid(labels), labels, TARGET, ignore_labels=(BACKGROUND,))
    assert item is not None and item.label == ON_TOP
    assert item.contact_columns == 36
    assert item.record() == {"label": ON_TOP, "contact_columns": 36, "num_voxels": 144}
    np.testing.assert_allclose(item.points_W.min(axis=0), _center_W(24, 10, 4))


def test_an_item_far_above_the_target_or_a_few_stray_voxels_do_not_lie_on_it():
    labels = _scene()
    labels[24:30, 10:16, 12:16] = ON_TOP  # 8 voxels above the top: held by something else
    grid = _grid(labels)
    assert find_resting_item(grid, labels, TARGET, ignore_labels=(BACKGROUND,)) is None
    labels = _scene()
    labels[25:27, 11:13, 4] = ON_TOP  # four mislabelled voxels
    assert find_resting_item(_grid(labels), labels, TARGET, ignore_labels=(BACKGROUND,)) is None


def test_the_fitted_box_covers_the_targets_top_hidden_under_the_item():
    labels = _scene()
    # Only the target's front rim was seen: its top under the item on it was never observed.
    labels[20:36, 8:22, 1:4] = NO_LABEL
    labels[34:36, 8:22, 1:4] = TARGET
    labels[24:30, 10:16, 4:8] = ON_TOP
    grid = _grid(labels)
    assert find_resting_item(grid, labels, TARGET, ignore_labels=(BACKGROUND,)) is None
    # The fitted model: the target's true box (x 0.20-0.36, y 0.08-0.22, z 0.01-0.04).
    center_W = np.array([0.28, 0.15, 0.025]) - SIZE_M / 2
    box = TargetBox(RigidTransform(center_W), np.array([0.16, 0.14, 0.03]))
    solid = target_solid_mask(grid, labels, TARGET, box)
    assert solid[20:36, 8:22, 1:4].all() and np.count_nonzero(solid) == 16 * 14 * 3
    item = find_resting_item(grid, labels, TARGET, box, ignore_labels=(BACKGROUND,))
    assert item is not None and item.label == ON_TOP


def test_the_item_is_set_down_on_free_floor_off_the_target():
    labels = _scene()
    labels[24:30, 10:16, 4:8] = ON_TOP
    config = UnstackConfig(set_down_clearance_m=0.01, set_down_step_m=0.01)
    offset = set_down_offset_Box(_grid(labels), labels, ON_TOP, config=config,
                                 passable_labels=(BACKGROUND,))
    assert offset is not None
    # The nearest place whose footprint, grown by the 1-voxel clearance, clears the target
    # (y from 8) and stays inside the wall (y >= 0): 9 voxels across; behind the target
    # (x below 20) would be 11 voxels back.
    np.testing.assert_allclose(offset, [0.0, -0.09])
    moved = np.zeros(SHAPE, dtype=bool)
    moved[23:31, 0:8, :] = True
    assert not (moved & (labels == TARGET)).any()


def test_no_free_floor_leaves_the_item_where_it_is():
    labels = _scene()
    labels[24:30, 10:16, 4:8] = ON_TOP
    observed = np.zeros(SHAPE, dtype=bool)  # nothing around it was seen free
    observed[20:36, 8:22, :] = True
    assert set_down_offset_Box(_grid(labels, observed), labels, ON_TOP,
                               passable_labels=(BACKGROUND,)) is None
    with pytest.raises(ValueError, match="no voxel of the item's label 5"):
        set_down_offset_Box(_grid(labels), labels, 5)


@pytest.mark.parametrize("field, value", [("max_moves", -1), ("max_gap_m", 0.0),
                                          ("min_contact_columns", 1.5)])
def test_bad_config_names_the_field(field, value):
    config = UnstackConfig(**{field: value})
    with pytest.raises(ValueError, match=f"unstack.{field}"):
        config.validate("unstack")
