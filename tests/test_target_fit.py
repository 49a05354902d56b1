"""Tests for perception/target_fit.py: a neighbour the segmenter called the target is set aside.

The evidence is test_model_fit's synthetic label-map view; a "mislabelled" neighbour's voxels are
moved from the other items' evidence to the target's, as an FCN that confuses two items does.
"""

import math

import numpy as np
import pytest
from test_model_fit import (
    BIN_BOX,
    HOOKS,
    VOXEL_M,
    X_WBIN,
    assert_accurate,
    dims_of,
    item,
    synthesize,
)

from shelfpick.perception.model_fit import fit_model, pose_error
from shelfpick.perception.target_fit import blob_indices, fit_target

CRAYONS = ("box", (0.10, 0.075, 0.035))


def _slab(x0: float, nx: int) -> np.ndarray:
    """Voxel centers of a 1-voxel-thick slab ``nx`` voxels long from ``x0``, 4 x 4 across."""
    i, j, k = np.meshgrid(np.arange(nx), np.arange(4), np.arange(4), indexing="ij")
    return np.stack([x0 + i.ravel() * VOXEL_M, j.ravel() * VOXEL_M, k.ravel() * VOXEL_M], 1)


def test_blobs_join_across_a_gap_of_two_voxels_and_part_across_three():
    near = np.concatenate([_slab(0.0, 10), _slab(0.0 + 12 * VOXEL_M, 5)])  # 2 empty voxels
    assert [len(b) for b in blob_indices(near, VOXEL_M)] == [15 * 16]
    far = np.concatenate([_slab(0.0, 5), _slab(0.0 + 13 * VOXEL_M, 10)])  # 3 empty voxels
    blobs = blob_indices(far, VOXEL_M)
    assert [len(b) for b in blobs] == [10 * 16, 5 * 16]  # the largest first
    assert np.all(far[blobs[1]][:, 0] < 5 * VOXEL_M)
    assert blob_indices(np.zeros((0, 3)), VOXEL_M) == []


def _mislabelled_scene():
    """The crayons (the target) and, 6 cm away, a blister pack the segmenter calls the
    crayons: ``(target_W, free_W, other_W, X_WTarget, neighbour voxels moved)``."""
    target, neighbour = item(*CRAYONS, (-0.03, -0.09), yaw_deg=10.0), item(*HOOKS, (0.0, 0.06))
    target_W, free_W, other_W = synthesize([target, neighbour])
    return (np.concatenate([target_W, other_W]), free_W, np.zeros((0, 3)),
            X_WBIN.GetAsMatrix4() @ target[1], len(other_W))


def test_a_neighbour_called_the_target_is_set_aside_and_the_target_fitted_alone():
    target_W, free_W, other_W, X_WTarget, moved = _mislabelled_scene()
    whole = fit_model(*CRAYONS, target_W, free_W, other_W, VOXEL_M, BIN_BOX)
    assert not whole.ok and whole.reason.startswith("the best model explains"), whole.reason
    dut = fit_target(*CRAYONS, target_W, free_W, other_W, VOXEL_M, BIN_BOX)
    assert dut.num_blobs == 2
    assert dut.set_aside_voxels == moved == len(dut.set_aside_points_W)
    assert not dut.fit.contains_W(dut.set_aside_points_W, margin_m=VOXEL_M).any()
    assert dut.fit.num_target_voxels == len(target_W) - moved
    errors = pose_error(dut.fit, X_WTarget, *CRAYONS)
    assert_accurate(dut.fit, errors, (target_W, free_W, other_W))


def test_a_fit_that_explains_enough_is_kept_as_it_is():
    target = item(*CRAYONS, (-0.03, -0.09), yaw_deg=10.0)
    evidence = synthesize([target, item(*HOOKS, (0.0, 0.06))])
    whole = fit_model(*CRAYONS, *evidence, VOXEL_M, BIN_BOX)
    dut = fit_target(*CRAYONS, *evidence, VOXEL_M, BIN_BOX)
    assert whole.ok and dut.set_aside_voxels == 0 and dut.num_blobs == 1
    np.testing.assert_allclose(dut.fit.X_WModel, whole.X_WModel)
    assert dims_of(dut.fit.primitive) == CRAYONS[1]


def test_no_blob_that_fits_keeps_the_refused_fit():
    # A model far too small for either blob: each blob's fit explains too little as well.
    target_W, free_W, other_W, _, _ = _mislabelled_scene()
    tiny = ("box", (0.03, 0.03, 0.03))
    dut = fit_target(*tiny, target_W, free_W, other_W, VOXEL_M, BIN_BOX)
    assert not dut.fit.ok and dut.fit.reason.startswith("the best model explains")
    assert dut.set_aside_voxels == 0 and dut.num_blobs == 2
    assert dut.fit.num_target_voxels == len(target_W)


def test_bad_points_raise_naming_the_array():
    target_W, free_W, other_W, _, _ = _mislabelled_scene()
    with pytest.raises(ValueError, match="target_points_W must be an \\(N, 3\\)"):
        fit_target(*CRAYONS, target_W[:300, :2], free_W, other_W, VOXEL_M, BIN_BOX)


def test_bad_max_blobs_raise_naming_the_value():
    target_W, free_W, other_W, _, _ = _mislabelled_scene()
    for bad in (0, 1.5, math.nan):
        with pytest.raises(ValueError, match=f"max_blobs must be an integer >= 1, got {bad}"):
            fit_target(*CRAYONS, target_W, free_W, other_W, VOXEL_M, BIN_BOX, max_blobs=bad)
